"""The artifact store: the only code that touches artifact bytes (chunk tracks, products, study files).

One API over two backends, chosen by URL (``TUMBLEWEED_ARTIFACTS_URL``):

- ``file:///abs/path`` (the default, from ``artifacts_dir``): a local directory. Zero-config for
  ``tumbleweed serve`` and a one-host compose; every process must see the same directory.
- ``s3://bucket/prefix``: S3-compatible object storage (AWS, MinIO, Ceph, moto), so API and workers
  share no disk and may run on any host. Endpoint and credentials come from the standard AWS
  settings (``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_REGION``,
  ``AWS_ALLOW_HTTP`` for a plain-http lab endpoint).

S3 goes through **obstore** (Rust ``object_store`` bindings, maintained by Development Seed) rather
than fsspec/s3fs: a synchronous API that fits Celery's prefork workers without an event loop,
whole-object puts (an object is visible complete or not at all, which S3 guarantees for a single
PUT), range reads and presigned URLs in one small wheel, and no aiobotocore pin on botocore that
fights every other AWS package in the environment.

Keys are built here from run and study ids only (32 hex digits) and fixed file names: nothing a
client sends ever becomes part of a key. Writes are atomic on both backends (a temporary file
renamed into place; one PUT), so a reader never sees a half-written chunk or product.

Transient failures (endpoint down, network cut) are retried with backoff for ``retry_s``; past that
:class:`StoreUnavailable` is raised, whose message names the store, so a run fails with an error an
operator can act on instead of a traceback.
"""

from __future__ import annotations

import contextlib
import datetime
import logging
import os
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar
from urllib.parse import unquote, urlparse

__all__ = ["ArtifactStore", "StoreUnavailable", "open_store", "run_key", "study_key", "store_error_count"]

log = logging.getLogger(__name__)

T = TypeVar("T")

_ID = re.compile(r"[0-9a-f]{32}")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}")


class StoreUnavailable(RuntimeError):
    """The artifact store did not answer within the retry window (the message names the store)."""


def _check_id(kind: str, value: str) -> str:
    if not _ID.fullmatch(value or ""):
        raise ValueError(f"{kind} id must be 32 hex digits, got {value!r}")
    return value


def _check_name(part: str) -> str:
    if not _NAME.fullmatch(part or ""):
        raise ValueError(f"artifact name {part!r} is not a plain file name")
    return part


def run_key(run_id: str, *parts: str) -> str:
    """``runs/<run id>[/<part>...]``: the only way run keys are made."""
    return "/".join(("runs", _check_id("run", run_id), *(_check_name(p) for p in parts)))


def study_key(study_id: str, *parts: str) -> str:
    """``studies/<study id>[/<part>...]``."""
    return "/".join(("studies", _check_id("study", study_id), *(_check_name(p) for p in parts)))


# store errors seen by this process (the /metrics counter is cluster-wide, in Redis: service.observe)
_errors = {"n": 0}
_errors_lock = threading.Lock()
_on_error: list[Callable[[str], None]] = []


def store_error_count() -> int:
    return _errors["n"]


def _note_error(op: str) -> None:
    with _errors_lock:
        _errors["n"] += 1
    for cb in list(_on_error):
        with contextlib.suppress(Exception):
            cb(op)


class ArtifactStore:
    """Backend-independent part: retries, key listing helpers. Subclasses move the bytes."""

    url: str
    retry_s: float

    # -- backend primitives (no retries) ---------------------------------------------------
    def _put(self, key: str, data: bytes) -> None: raise NotImplementedError
    def _get(self, key: str, start: int | None, end: int | None) -> bytes: raise NotImplementedError
    def _size(self, key: str) -> int | None: raise NotImplementedError
    def _list(self, prefix: str) -> dict[str, int]: raise NotImplementedError
    def _delete(self, keys: list[str]) -> None: raise NotImplementedError
    def _transient(self, exc: BaseException) -> bool: raise NotImplementedError

    def presign(self, key: str, expires_s: float) -> str | None:
        """A short-lived GET URL (object stores), or None (local directory: stream through the API)."""
        return None

    # -- retries ------------------------------------------------------------------------------
    def _retrying(self, op: str, fn: Callable[[], T]) -> T:
        t0, wait = time.monotonic(), 0.2
        while True:
            try:
                return fn()
            except Exception as exc:  # noqa: BLE001 - classified below
                if not self._transient(exc):
                    raise
                _note_error(op)
                left = self.retry_s - (time.monotonic() - t0)
                if left <= 0:
                    raise StoreUnavailable(f"artifact store {self.url} unavailable for {self.retry_s:g} s "
                                           f"({op}): {type(exc).__name__}: {_short(exc)}") from None
                log.warning("artifact store %s: %s failed (%s); retrying", self.url, op, type(exc).__name__)
                time.sleep(min(wait, left))
                wait = min(2 * wait, 5.0)

    # -- public API ---------------------------------------------------------------------------
    def put(self, key: str, data: bytes) -> None:
        """Write one object whole (readers see the old state or all of ``data``)."""
        self._retrying(f"write {key}", lambda: self._put(key, bytes(data)))

    def put_dir(self, prefix: str, local_dir: str | os.PathLike) -> list[str]:
        """Upload every plain file of ``local_dir`` (products written by sim_core) under ``prefix``."""
        names = sorted(p.name for p in Path(local_dir).iterdir() if p.is_file() and not p.name.startswith("."))
        for name in names:
            self.put(f"{prefix}/{_check_name(name)}", (Path(local_dir) / name).read_bytes())
        return names

    def get(self, key: str, start: int | None = None, end: int | None = None) -> bytes:
        """The object's bytes (``[start, end)`` when given). FileNotFoundError when it does not exist."""
        return self._retrying(f"read {key}", lambda: self._get(key, start, end))

    def size(self, key: str) -> int | None:
        """Size [byte], or None when the object does not exist."""
        return self._retrying(f"stat {key}", lambda: self._size(key))

    def iter_bytes(self, key: str, start: int = 0, end: int | None = None, block: int = 1 << 20) -> Iterator[bytes]:
        """Stream ``[start, end)`` of an object in blocks (a download never holds a whole netCDF)."""
        if end is None:
            end = self.size(key)
            if end is None:
                raise FileNotFoundError(key)
        pos = start
        while pos < end:
            n = min(block, end - pos)
            yield self.get(key, pos, pos + n)
            pos += n

    def list(self, prefix: str) -> dict[str, int]:
        """Objects under ``prefix/``: key relative to the prefix -> size [byte]."""
        return self._retrying(f"list {prefix}", lambda: self._list(prefix.rstrip("/")))

    def delete_prefix(self, prefix: str) -> int:
        """Delete every object under ``prefix/``; returns how many."""
        prefix = prefix.rstrip("/")
        keys = [f"{prefix}/{k}" for k in self.list(prefix)]
        if keys:
            self._retrying(f"delete {prefix}", lambda: self._delete(keys))
        return len(keys)

    def usage(self, prefix: str = "runs") -> dict[str, int]:
        """Bytes per first-level entry under ``prefix`` (per run id for ``runs``)."""
        out: dict[str, int] = {}
        for k, n in self.list(prefix).items():
            top = k.split("/", 1)[0]
            out[top] = out.get(top, 0) + n
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.url!r})"


def _short(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ""


class LocalStore(ArtifactStore):
    """A directory; files written to a temporary name and renamed (atomic on one filesystem)."""

    def __init__(self, root: str | os.PathLike, retry_s: float = 30.0):
        self.root = Path(root).resolve()
        self.url = self.root.as_uri()
        self.retry_s = retry_s
        umask = os.umask(0)
        os.umask(umask)
        self._mode = 0o666 & ~umask  # what open() would give: products readable as usual

    def _path(self, key: str) -> Path:
        return self.root / key

    def _put(self, key: str, data: bytes) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, self._mode)
            os.replace(tmp, path)  # a redelivered chunk writes identical bytes: replacing is harmless
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise

    def _get(self, key, start, end) -> bytes:
        with open(self._path(key), "rb") as fh:
            if start is None:
                return fh.read()
            fh.seek(start)
            return fh.read(max(0, (end if end is not None else 1 << 62) - start))

    def _size(self, key) -> int | None:
        p = self._path(key)
        return p.stat().st_size if p.is_file() else None

    def _list(self, prefix) -> dict[str, int]:
        d = self._path(prefix)
        if not d.is_dir():
            return {}
        return {p.relative_to(d).as_posix(): p.stat().st_size for p in sorted(d.rglob("*"))
                if p.is_file() and not p.name.startswith(".")}

    def _delete(self, keys) -> None:
        tops = {self._path(k) for k in keys}
        for p in tops:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        # the emptied run/study directories go too
        for d in sorted({p.parent for p in tops}, key=lambda x: len(x.parts), reverse=True):
            while d != self.root and d.is_dir():
                try:
                    d.rmdir()
                except OSError:
                    break
                d = d.parent

    def delete_prefix(self, prefix: str) -> int:
        n = super().delete_prefix(prefix)
        shutil.rmtree(self._path(prefix.rstrip("/")), ignore_errors=True)  # stray temporary files
        return n

    def _transient(self, exc) -> bool:
        return False  # a local disk error is not an outage to wait out

    def local_path(self, key: str) -> Path:
        return self._path(key)


class S3Store(ArtifactStore):
    """S3-compatible object storage through obstore (see the module docstring for why)."""

    def __init__(self, url: str, retry_s: float = 120.0, timeout_s: float = 30.0):
        from obstore.store import S3Store as _S3

        u = urlparse(url)
        if not u.netloc:
            raise ValueError(f"artifacts URL {url!r} names no bucket (s3://bucket/prefix)")
        self.url, self.retry_s = url.rstrip("/"), retry_s
        self.bucket, self.prefix = u.netloc, unquote(u.path).strip("/")
        endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
        opts = {"timeout": f"{timeout_s:g}s", "connect_timeout": "2s"}
        if endpoint and endpoint.startswith("http://"):
            opts["allow_http"] = "true"  # a lab endpoint (MinIO, moto); AWS itself is https
        # obstore's own retries are short: ours (above) span the outage and count store errors
        retry = {"max_retries": 1, "retry_timeout": datetime.timedelta(seconds=min(2.0, retry_s)),
                 "backoff": {"init_backoff": datetime.timedelta(milliseconds=100),
                             "max_backoff": datetime.timedelta(seconds=1), "base": 2}}
        kw = {"endpoint": endpoint} if endpoint else {}
        self._s = _S3(self.bucket, prefix=self.prefix or None, client_options=opts, retry_config=retry, **kw)
        self.endpoint = endpoint

    def __repr__(self) -> str:
        return f"S3Store({self.url!r}, endpoint={self.endpoint!r})"

    def _put(self, key, data) -> None:
        import obstore

        obstore.put(self._s, key, data)  # a single PUT: the object appears whole or not at all

    def _get(self, key, start, end) -> bytes:
        import obstore

        if start is None:
            return bytes(obstore.get(self._s, key).bytes())
        if end is not None and end <= start:
            return b""
        return bytes(obstore.get_range(self._s, key, start=start, end=end))

    def _size(self, key) -> int | None:
        import obstore

        try:
            return int(obstore.head(self._s, key)["size"])
        except FileNotFoundError:
            return None

    def _list(self, prefix) -> dict[str, int]:
        import obstore

        out: dict[str, int] = {}
        for batch in obstore.list(self._s, prefix + "/"):
            for m in batch:
                out[m["path"][len(prefix) + 1:]] = int(m["size"])
        return out

    def _delete(self, keys) -> None:
        import obstore

        for i in range(0, len(keys), 1000):
            obstore.delete(self._s, keys[i:i + 1000])

    def _transient(self, exc) -> bool:
        # NotFound (FileNotFoundError), AlreadyExists, bad credentials, bad bucket: not an outage
        from obstore.exceptions import GenericError

        if isinstance(exc, (FileNotFoundError, PermissionError, ValueError)):
            return False
        return isinstance(exc, (GenericError, OSError, TimeoutError, ConnectionError))

    def presign(self, key: str, expires_s: float) -> str | None:
        import obstore

        return obstore.sign(self._s, "GET", key, datetime.timedelta(seconds=expires_s))


_cache: dict[tuple, ArtifactStore] = {}
_cache_lock = threading.Lock()


def open_store(url: str, retry_s: float = 120.0) -> ArtifactStore:
    """The store for ``url`` (``file://`` or ``s3://``), one per process and URL."""
    key = (url, retry_s, os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL"))
    with _cache_lock:
        s = _cache.get(key)
        if s is None:
            u = urlparse(url)
            if u.scheme == "file":
                if u.netloc not in ("", "localhost"):
                    raise ValueError(f"artifacts URL {url!r}: file URLs name a local path (file:///path)")
                s = LocalStore(unquote(u.path), retry_s=retry_s)
            elif u.scheme == "s3":
                s = S3Store(url, retry_s=retry_s)
            else:
                raise ValueError(f"artifacts URL {url!r}: the scheme must be file:// or s3://")
            _cache[key] = s
        return s
