"""The on-disk climate cache (sim_core.environment.cache): a cached grid is the built grid array for
array, with the same checksum (provenance, data_version); a corrupt, truncated, foreign or stale
file is rebuilt, never trusted; an unwritable directory only costs the build."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core.environment import build, cache
from sim_core.environment.climate import reference_climate
from sim_core.environment.grid import KERNEL_CHANNELS, ClimateGrid
from sim_core.environment.terrain import builtin_terrain
from sim_core.params import SimulationParams

FIELDS = ("ls_deg", "ut_h", "lat_deg", "lon_deg", "wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k",
          "dust_opacity", "wind_sd_east_ms", "wind_sd_north_ms", "surface_sw_flux_wm2")


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("TUMBLEWEED_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("TUMBLEWEED_ENV_CACHE", raising=False)
    return tmp_path / "climate"


def _same(a: ClimateGrid, b: ClimateGrid) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f
    for f in ("name", "source", "scale_height_m", "wind_factor"):
        assert getattr(a, f) == getattr(b, f), f
    fa, ga = a.kernel_arrays()
    fb, gb = b.kernel_arrays()
    assert np.array_equal(fa, fb) and np.array_equal(ga, gb)
    assert a.checksum() == b.checksum()


def _small(calls: list):
    def make():
        calls.append(1)
        return reference_climate(None, resolution_deg=30.0, n_ut=4)
    return make


def test_cached_grid_equals_the_built_one(cache_dir):
    calls = []
    built = _small(calls)()
    first = cache.cached_climate(_small(calls), case="small")
    again = cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 2  # the direct build and the first cached_climate; the second was read
    _same(first, built)
    _same(again, built)
    # laid out like a packed built grid: the kernel's channels are read-only views of the packed
    # fields (stored once, in the file too), the fields and the other arrays writable
    for g in (built, again):
        fields = g.kernel_arrays()[0]
        assert fields.flags.writeable  # one numba signature for built and cached grids
        for name in KERNEL_CHANNELS:
            a = getattr(g, name)
            assert np.shares_memory(a, fields) and not a.flags.writeable, name
        assert g.temperature_k.flags.writeable and not np.shares_memory(g.temperature_k, fields)
    (path,) = cache_dir.glob("climate-*.bin")
    channel = built.wind_east_ms.nbytes
    assert path.stat().st_size < fields.nbytes + 3 * channel  # temperature, opacity, axes: no second copy


def test_packed_grid_holds_the_kernel_channels_once():
    """Packing swaps each channel the fields hold bit for bit for a view of them (same values,
    the original freed); a channel the packing changed (ln rho0 clipped at zero density) keeps its
    own array, and a write to a view is refused instead of bypassing the checksum."""
    g = reference_climate(None, resolution_deg=30.0, n_ut=4)
    ln = g.ln_density0.copy()
    ln[0, 0, 0, 0] = -np.inf  # zero density: the kernel's copy is floored
    g = g.replace(ln_density0=ln)
    before = {n: getattr(g, n).copy() for n in KERNEL_CHANNELS}
    originals = {n: getattr(g, n) for n in KERNEL_CHANNELS}
    checksum = g.checksum()
    fields = g.kernel_arrays()[0]
    for c, name in enumerate(KERNEL_CHANNELS):
        a = getattr(g, name)
        assert a.shape == before[name].shape and a.dtype == np.float32
        assert np.array_equal(a, before[name]), name
        if name == "ln_density0":
            assert a is originals[name] and a[0, 0, 0, 0] == -np.inf  # kept: the packed value differs
            assert fields[0, 0, 0, 0, c] == np.float32(-1.0e4)
        else:
            assert a is not originals[name] and np.shares_memory(a, fields), name
            with pytest.raises(ValueError, match="read-only"):
                a[0, 0, 0, 0] = 1.0
    fresh = reference_climate(None, resolution_deg=30.0, n_ut=4).replace(ln_density0=ln)
    assert fresh.checksum() == checksum  # the swap changed no number the kernel sees
    _same(fresh, g)


def test_default_environment_checksum_and_data_version_unchanged(cache_dir, monkeypatch):
    env = SimulationParams().environment
    for f in (build._reference, build._reference_at):
        f.cache_clear()
    monkeypatch.setenv("TUMBLEWEED_ENV_CACHE", "0")
    terrain, uncached = build.build_environment(env, 2.5)
    want = uncached.checksum()
    monkeypatch.delenv("TUMBLEWEED_ENV_CACHE")
    for _ in range(2):  # written, then read back
        for f in (build._reference, build._reference_at):
            f.cache_clear()
        t2, cached = build.build_environment(env, 2.5)
        assert cached.checksum() == want and t2.sha256 == terrain.sha256
        _same(cached, uncached)
    assert len(list(cache_dir.glob("climate-*.bin"))) == 1
    for f in (build._reference, build._reference_at):
        f.cache_clear()


@pytest.mark.parametrize("damage", ["flip_data", "flip_header", "truncate", "garbage", "empty", "extra"])
def test_corrupt_file_is_rebuilt_not_trusted(cache_dir, damage):
    calls = []
    good = cache.cached_climate(_small(calls), case="small")
    (path,) = cache_dir.glob("climate-*.bin")
    raw = bytearray(path.read_bytes())
    if damage == "flip_data":
        raw[-100] ^= 0x01
    elif damage == "flip_header":
        i = raw.index(b'"sha256"') + 12
        raw[i] = ord("0") if raw[i] != ord("0") else ord("1")
    elif damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "garbage":
        raw = bytearray(b"\x00" * len(raw))
    elif damage == "empty":
        raw = bytearray()
    elif damage == "extra":
        raw += b"\x00" * 64
    path.write_bytes(bytes(raw))
    again = cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 2  # rebuilt
    _same(again, good)
    # and the rebuilt file is good again
    third = cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 2
    _same(third, good)


def test_stale_file_other_inputs_or_code_is_not_used(cache_dir, monkeypatch):
    calls = []
    cache.cached_climate(_small(calls), case="small")
    cache.cached_climate(_small(calls), case="other")  # other inputs: another key
    assert len(calls) == 2
    monkeypatch.setattr(cache, "_CODE_VERSION", "0" * 64)  # a code change
    cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 3
    # a file renamed onto another key's name is refused: the key is inside the file too
    files = sorted(cache_dir.glob("climate-*.bin"), key=lambda p: p.stat().st_mtime)
    monkeypatch.setattr(cache, "_CODE_VERSION", None)
    files[0].replace(cache._path(cache.climate_key(case="third")))
    cache.cached_climate(_small(calls), case="third")
    assert len(calls) == 4


def test_disabled_and_unwritable(cache_dir, monkeypatch, tmp_path):
    calls = []
    monkeypatch.setenv("TUMBLEWEED_ENV_CACHE", "0")
    cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 1 and not cache_dir.exists()
    monkeypatch.delenv("TUMBLEWEED_ENV_CACHE")
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("TUMBLEWEED_CACHE_DIR", str(blocker))
    with pytest.warns(UserWarning, match="not writable"):
        g = cache.cached_climate(_small(calls), case="small")
    assert len(calls) == 2 and isinstance(g, ClimateGrid)


def test_terrain_checksum_keys_the_reference(cache_dir):
    t = builtin_terrain()
    assert t.sha256  # the built-in terrain is identified by its data file
