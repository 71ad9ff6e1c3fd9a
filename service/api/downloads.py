"""Downloads from the artifact store: streamed (HTTP range requests included) or redirected.

The API, the dashboard and the study routes all answer a download here, after their own
authorisation check: the bytes come from :mod:`service.artifacts` in blocks (a netCDF is never
held whole), a ``Range: bytes=a-b`` request gets 206 with ``Content-Range`` (netCDF readers and
download managers read parts), and with ``artifacts_presign_s`` > 0 an object store answers with
a 307 to a presigned URL valid that long, so large files do not pass through the API at all.
"""

from __future__ import annotations

import re
from fastapi import Request
from fastapi.responses import RedirectResponse, Response, StreamingResponse

from ..artifacts import ArtifactStore, StoreUnavailable
from .problems import ProblemException

__all__ = ["artifact_response"]

_RANGE = re.compile(r"bytes=(\d*)-(\d*)")


def _unavailable(exc: Exception) -> ProblemException:
    return ProblemException(503, str(exc), kind="store-unavailable", title="Artifact store unavailable",
                            headers={"Retry-After": "10"})


def _byte_range(header: str | None, size: int) -> tuple[int, int] | None:
    """``[start, end)`` of a single-range ``Range`` header; None for no/unsupported header (whole file).

    Raises the 416 problem for a range that lies outside the file."""
    if not header:
        return None
    m = _RANGE.fullmatch(header.strip())
    if m is None or (not m.group(1) and not m.group(2)):
        return None  # multiple ranges or another unit: RFC 9110 lets us send the whole file
    if not m.group(1):  # suffix: the last N bytes
        n = int(m.group(2))
        if n == 0:
            raise ProblemException(416, "range of zero bytes", kind="range-not-satisfiable",
                                   title="Range Not Satisfiable", headers={"Content-Range": f"bytes */{size}"})
        return max(0, size - n), size
    start = int(m.group(1))
    end = min(size, int(m.group(2)) + 1) if m.group(2) else size
    if start >= size or end <= start:
        raise ProblemException(416, f"range {header!r} lies outside the file of {size} bytes",
                               kind="range-not-satisfiable", title="Range Not Satisfiable",
                               headers={"Content-Range": f"bytes */{size}"})
    return start, end


def artifact_response(request: Request, store: ArtifactStore, key: str, media_type: str, filename: str, *,
                      inline: bool = False, presign_s: float = 0.0, missing: str = "the file is no longer stored"
                      ) -> Response:
    """The download of ``key`` (already authorised by the caller)."""
    try:
        size = store.size(key)
    except StoreUnavailable as exc:
        raise _unavailable(exc) from None
    if size is None:
        raise ProblemException(404, missing, kind="artifact-missing", title="Not found")
    if presign_s > 0:
        url = store.presign(key, presign_s)
        if url:
            return RedirectResponse(url, status_code=307, headers={"Cache-Control": "no-store"})
    rng = _byte_range(request.headers.get("range"), size)
    start, end = rng if rng else (0, size)
    disposition = "inline" if inline else "attachment"
    headers = {"Accept-Ranges": "bytes", "Content-Length": str(end - start),
               "Content-Disposition": f'{disposition}; filename="{filename}"'}  # ids and fixed names: ASCII
    if rng:
        headers["Content-Range"] = f"bytes {start}-{end - 1}/{size}"
    try:  # the first block before the status line: a store down now is a 503, not a cut-off 200
        blocks = store.iter_bytes(key, start, end)
        first = next(blocks, b"")
    except StoreUnavailable as exc:
        raise _unavailable(exc) from None
    except FileNotFoundError:
        raise ProblemException(404, missing, kind="artifact-missing", title="Not found") from None

    def body():
        yield first
        yield from blocks

    if request.method == "HEAD":
        return Response(status_code=206 if rng else 200, headers=headers, media_type=media_type)
    return StreamingResponse(body(), status_code=206 if rng else 200, media_type=media_type, headers=headers)
