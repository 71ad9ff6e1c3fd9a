"""Solar power budget after Appelbaum & Flood (NASA TM-102299 1989, TM-103623 "Update 1990").

Irradiance (W m^-2) at areocentric longitude Ls, latitude phi, Mars solar time T (Mars hours,
1/24 sol, the papers' convention), dust optical depth tau and albedo al (every function here takes
them in that one order: ls_deg, lat_deg, solar_time_h or cos z, tau, albedo):

* top of atmosphere, normal to the sun: G_ob = 590 (1 + e cos(Ls - 248 deg))^2 / (1 - e^2)^2,
  e = 0.093377 (590 = 1371 / 1.5236915^2): 494 (aphelion) to 718 W m^-2 (perihelion);
* declination sin(delta) = sin(24.936 deg) sin(Ls); hour angle omega = 15 T - 180 deg;
  cos z = sin phi sin delta + cos phi cos delta cos omega;
* global on a horizontal surface G_h = G_ob cos z f(z, tau, al) / (1 - al), with f Pollack's
  normalised net flux function in its published polynomial form (Update 1990, Table IV):
  f / (1 - al) = sum_{i,j<=5, k<=1} p_ijk tau^i (z/100)^j al^k (mean error ~0.7 %, up to ~7 % at
  z >= 80 deg and tau > 5; tau is clipped to [0, 6], the fitted range);
* beam normal G_b = G_ob exp(-tau / cos z) (Beer's law), diffuse G_dh = G_h - G_b cos z (>= 0).

Cells (``orientation``): ``horizontal``: G_h. ``sphere``: cells of total area A covering a
sphere uniformly; the sphere's projected area is A/4 in every direction, so beam gives
A G_b / 4; an isotropic sky (radiance G_dh / pi over the upper hemisphere) gives A G_dh / 2 and
isotropic ground reflection (radiance al G_h / pi below) A al G_h / 2. ``tumbling_flat``: a flat
panel of area A in uniformly random orientation receives on average <max(0, cos theta)> = 1/4
of each direction's flux, hence exactly the same mean as ``sphere``. Shadowing by the rover
itself and the ground contact are neglected.

Electrical power P = eta * loss_factor * (1 - d)^n * A * G_eff with n the sols since the start.
Self-propulsion energy reported by the kernel (``SwarmResult.propulsion_energy_j``) is charged
as a constant extra load, spread evenly over the rover's life.

Budget along each track (samples every output step; rectangle rule, each alive sample stands
for one step): per rover and *local* sol (local true solar midnight to midnight at the rover,
longitude unwrapped along the track) the energy generated, the load energy (load_day_w while
the sun is up, load_night_w otherwise) and the margin; per night (local noon to noon) the
battery energy needed to get through it, the maximum drawdown of the cumulative energy
balance. Only complete local sols / nights (>= 98 % of a sol of alive samples) enter the
statistics. Energies are in Wh of real time (1 h = 3600 s).

The functions above are numpy, for any shapes; the budget along the tracks is one compiled pass
per block of rovers (:func:`_budget_rows`) that performs the same floating-point operations in
the same order as those numpy forms (libm's sin, cos, acos and exp, as numpy's here), so its
numbers are theirs bit for bit; tests/test_metrics_power.py holds the numpy form as the oracle.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .. import marstime
from ..constants import SOL_S
# the climate sampler lives with the climate; re-exported here for existing callers
from ..environment.sampling import interpolate_climate
from ._tracks import hold_position, local_time_unwrapped_h, np_maximum, np_mod
from .config import PowerConfig
from .coverage import _summary, track_arrays
from .reachability import wilson_interval

__all__ = ["ECCENTRICITY", "OBLIQUITY_DEG", "LS_PERIHELION_DEG", "NET_FLUX_COEFFS",
           "toa_flux", "declination_deg", "cos_zenith", "net_flux", "global_horizontal",
           "beam_normal", "irradiance_components", "cell_irradiance", "daily_insolation_h",
           "interpolate_climate", "power_metrics", "power_partial", "merge_power", "power_summary"]

#: Mars orbital eccentricity used by Appelbaum & Flood [-].
ECCENTRICITY = 0.093377
#: Obliquity used by Appelbaum & Flood [deg].
OBLIQUITY_DEG = 24.936
#: Ls of perihelion in the G_ob formula [deg].
LS_PERIHELION_DEG = 248.0
#: Mean TOA flux at Mars, 1371 / 1.5236915^2 [W m^-2].
G_MEAN = 590.0

#: Pollack normalised net flux polynomial coefficients p[k][j][i] (k: albedo power 0/1,
#: j: (z/100) power 0..5, i: tau power 0..5), Appelbaum & Flood, Update 1990, Table IV.
NET_FLUX_COEFFS = np.array([
    [[1.0028, -0.228681, 0.019613, 0.000231, -0.00013, 0.000003],
     [-0.450073, 1.335955, -1.131691, 0.402126, -0.063967, 0.003758],
     [5.566705, -16.912405, 13.739701, -4.756079, 0.74374, -0.043159],
     [-22.471579, 64.909973, -52.50947, 17.997548, -2.786548, 0.16034],
     [36.334497, -101.800319, 79.895539, -26.762885, 4.074117, -0.231476],
     [-20.42049, 53.207148, -39.949537, 12.977108, -1.931169, 0.107837]],
    [[0.009814, 0.226139, -0.117733, 0.030579, -0.00409, 0.000218],
     [-0.156701, 0.396821, -0.313648, 0.099227, -0.013508, 0.000651],
     [1.361122, -3.758111, 3.007907, -0.987457, 0.141693, -0.00732],
     [-4.365924, 12.53925, -10.394165, 3.486452, -0.513123, 0.027401],
     [5.991693, -17.498138, 14.29137, -4.765323, 0.703675, -0.03796],
     [-2.915099, 8.275686, -6.593125, 2.173999, -0.320308, 0.017335]],
])
#: Optical-depth range of the polynomial fit.
TAU_MAX = 6.0
_C0, _C1 = (np.ascontiguousarray(c) for c in NET_FLUX_COEFFS)


def toa_flux(ls_deg) -> np.ndarray:
    """Beam irradiance at the top of the atmosphere, normal to the sun [W m^-2]."""
    e = ECCENTRICITY
    ls = np.radians(np.asarray(ls_deg, dtype=float) - LS_PERIHELION_DEG)
    return G_MEAN * (1.0 + e * np.cos(ls)) ** 2 / (1.0 - e * e) ** 2


def declination_deg(ls_deg) -> np.ndarray:
    """Solar declination [deg]."""
    return np.degrees(np.arcsin(math.sin(math.radians(OBLIQUITY_DEG)) * np.sin(np.radians(np.asarray(ls_deg, float)))))


def cos_zenith(ls_deg, lat_deg, solar_time_h) -> np.ndarray:
    """cos z at Ls [deg], latitude [deg] and local solar time [Mars h] (negative: sun down)."""
    phi = np.radians(np.asarray(lat_deg, float))
    d = np.radians(declination_deg(ls_deg))
    om = np.radians(15.0 * np.asarray(solar_time_h, float) - 180.0)
    return np.sin(phi) * np.sin(d) + np.cos(phi) * np.cos(d) * np.cos(om)


def net_flux(z_deg, tau, albedo) -> np.ndarray:
    """Pollack's normalised net flux function f(z, tau, al) (polynomial of Table IV, >= 0)."""
    return _net_flux(np.asarray(z_deg, float), np.asarray(tau, float), np.asarray(albedo, float))


@nb.njit(cache=True, inline="always")
def _net_flux_scalar(z_deg, tau, albedo):
    # sum_ji C[j, i] (z/100)^j tau^i by Horner in both variables; compiled: it is the costliest
    # part of the budget, evaluated at every daylit track sample
    if tau != tau:
        return np.nan
    z = z_deg / 100.0
    t = min(max(tau, 0.0), TAU_MAX)
    p0 = 0.0
    p1 = 0.0
    for j in range(5, -1, -1):
        r0 = _C0[j, 5]
        r1 = _C1[j, 5]
        for i in range(4, -1, -1):
            r0 = r0 * t + _C0[j, i]
            r1 = r1 * t + _C1[j, i]
        p0 = p0 * z + r0
        p1 = p1 * z + r1
    return max((p0 + albedo * p1) * (1.0 - albedo), 0.0)


@nb.vectorize(["float64(float64, float64, float64)"], cache=True)
def _net_flux(z_deg, tau, albedo):
    return _net_flux_scalar(z_deg, tau, albedo)


def irradiance_components(ls_deg, cosz, tau, albedo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G_h, G_b normal, G_dh) [W m^-2] for cos z (zero where the sun is down)."""
    cosz = np.asarray(cosz, float)
    shape = np.broadcast_shapes(cosz.shape, np.shape(ls_deg), np.shape(tau), np.shape(albedo))
    up = np.broadcast_to(cosz > 0, shape)
    gh, gb, gdh = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    # only the daylit samples (about half of a track) go through the net-flux polynomial
    c, ls, tu, al = (np.broadcast_to(np.asarray(x, float), shape)[up] for x in (cosz, ls_deg, tau, albedo))
    z = np.degrees(np.arccos(np.clip(c, -1, 1)))
    gob = toa_flux(ls)
    gh_up = gob * c * net_flux(z, tu, al) / (1.0 - al)
    gb_up = gob * np.exp(-np.clip(tu, 0, None) / c)
    gh[up], gb[up], gdh[up] = gh_up, gb_up, np.maximum(gh_up - gb_up * c, 0.0)
    return gh, gb, gdh


def global_horizontal(ls_deg, lat_deg, solar_time_h, tau, albedo) -> np.ndarray:
    """G_h [W m^-2] at Ls, latitude, Mars solar time, tau, albedo."""
    return irradiance_components(ls_deg, cos_zenith(ls_deg, lat_deg, solar_time_h), tau, albedo)[0]


def beam_normal(ls_deg, cosz, tau) -> np.ndarray:
    """G_b = G_ob exp(-tau / cos z) [W m^-2] (0 when the sun is down)."""
    cosz = np.asarray(cosz, float)
    return np.where(cosz > 0, toa_flux(ls_deg) * np.exp(-np.asarray(tau, float) / np.where(cosz > 0, cosz, 1.0)), 0.0)


def cell_irradiance(gh, gb, gdh, albedo, orientation: str) -> np.ndarray:
    """Irradiance per unit cell area for the orientation model [W m^-2] (module docstring)."""
    if orientation == "horizontal":
        return np.asarray(gh, float)
    if orientation in ("sphere", "tumbling_flat"):
        return 0.25 * np.asarray(gb) + 0.5 * np.asarray(gdh) + 0.5 * np.asarray(albedo) * np.asarray(gh)
    raise ValueError(f"unknown orientation {orientation!r}")


def daily_insolation_h(ls_deg: float, lat_deg: float, tau: float, albedo: float, n: int = 4801) -> float:
    """Daily global insolation on a horizontal surface, H_h = integral of G_h over the sol in
    Mars hours [Wh m^-2 per sol, Appelbaum & Flood convention]; multiply by 88775.244/86400
    for real watt-hours."""
    T = np.linspace(0.0, 24.0, n)
    g = global_horizontal(ls_deg, lat_deg, T, tau, albedo)
    return float(np.trapezoid(g, T) if hasattr(np, "trapezoid") else np.trapz(g, T))


def _ut_unwrapped_h(days: np.ndarray) -> np.ndarray:
    """True solar time at 0 E as a continuous count of Mars hours (add east longitude / 15 for a
    track's local time): a function of time alone, computed once per run, not per block."""
    return 24.0 * np.asarray(marstime.mars_sol_date(days)) + np.asarray(marstime.equation_of_time_h(days))


def _tau_description(cfg: PowerConfig, climate) -> str:
    if cfg.tau_source == "climate" and climate is not None:
        return f"climate: {getattr(climate, 'name', '')}"
    return "fixed" if cfg.tau_source == "fixed" else "fixed (no climate given)"


#: Keys of a power partial that hold one value per rover (ordered like ``rover_index``).
_POWER_PER_ROVER = ("rover_index", "tau_sum", "tau_cnt", "peak_w")


def power_partial(result, cfg: PowerConfig | None = None, climate=None, chunk: int = 64) -> dict:
    """The rover-local part of the power budget of the rovers of ``result`` (a run or one chunk
    of it): per rover-sol energies, per-night battery needs and per-rover dust-opacity sums, all
    keyed by the global rover index. Every number depends on one rover's track only, so
    :func:`merge_power` of the partials of disjoint rover sets equals the partial of their union
    exactly; :func:`power_summary` turns it into the budget. Rovers are processed in blocks of
    ``chunk`` to bound memory (five (chunk, samples) float arrays; the numbers do not depend on
    it)."""
    cfg = cfg if cfg is not None else result.params.metrics.power
    t, lat, lon, alive = track_arrays(result)
    n, m = lat.shape
    if m < 2:
        raise ValueError("power budget needs at least two track samples")
    t0 = float(result.provenance.get("start_j2000_tt_days", 0.0))
    days = t0 + t / 86400.0
    ls = np.asarray(marstime.mars_ls_deg(days))
    ut = np.asarray(marstime.true_solar_time_prime_meridian_h(days))
    ut_unw = _ut_unwrapped_h(days)
    use_climate = cfg.tau_source == "climate" and climate is not None
    prop = np.asarray(getattr(result, "propulsion_energy_j", np.zeros(n)), float).reshape(-1)
    prop = prop if prop.size == n else np.zeros(n)
    rover_index = np.asarray(result.rover_index, dtype=np.int64)
    parts = []
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(n, s0 + chunk))
        d = _budget_chunk(lat[sl], lon[sl], alive[sl], prop[sl], t, ut_unw, ls, ut, cfg,
                          climate if use_climate else None)
        d["rs_rover"] = rover_index[sl][d["rs_rover"]]
        d["b_rover"] = rover_index[sl][d["b_rover"]]
        parts.append(d)
    out = {k: np.concatenate([d[k] for d in parts]) for k in parts[0]}
    out["rover_index"] = rover_index
    return merge_power([out])  # sorted by rover, as the summary expects


def merge_power(parts: list[dict]) -> dict:
    """Exact union of power partials of disjoint rover sets (any order)."""
    if not parts:
        raise ValueError("merge_power needs at least one partial")
    idx = np.concatenate([p["rover_index"] for p in parts])
    if np.unique(idx).size != idx.size:
        raise ValueError("power partials share rovers")
    order = np.argsort(idx, kind="stable")
    out = {k: np.concatenate([p[k] for p in parts])[order] for k in _POWER_PER_ROVER}
    # entries of a rover stay in sol order: a stable sort by rover reproduces the unsplit order
    for keys, rover in ((("rs_gen", "rs_load", "rs_rover", "rs_sol"), "rs_rover"), (("battery", "b_rover"), "b_rover")):
        cat = {k: np.concatenate([p[k] for p in parts]) for k in keys}
        o = np.argsort(cat[rover], kind="stable")
        out.update({k: v[o] for k, v in cat.items()})
    return out


def power_metrics(result, cfg: PowerConfig | None = None, climate=None, chunk: int = 64) -> dict:
    """Power budget of every rover along its track (module docstring); ``climate`` supplies the
    dust opacity (else ``cfg.tau_fixed``)."""
    cfg = cfg if cfg is not None else result.params.metrics.power
    return power_summary(power_partial(result, cfg, climate, chunk), cfg, _tau_description(cfg, climate))


def power_summary(part: dict, cfg: PowerConfig, tau_source: str) -> dict:
    """The power budget (module docstring) from a (merged) :func:`power_partial`;
    ``tau_source`` describes where the dust opacity came from."""
    n = int(part["rover_index"].size)
    pos = {k: np.searchsorted(part["rover_index"], part[k]) for k in ("rs_rover", "b_rover")}
    rs_gen, rs_load, rs_rover, rs_sol = part["rs_gen"], part["rs_load"], pos["rs_rover"], part["rs_sol"]
    rs_margin = rs_gen - rs_load
    battery, b_rover = part["battery"], pos["b_rover"]
    tau_sum = float(part["tau_sum"].sum())
    tau_cnt = int(part["tau_cnt"].sum())
    peak_w = float(part["peak_w"].max()) if n else -math.inf
    neg = int(np.sum(rs_margin < 0))
    nrs = int(rs_margin.size)
    lo, hi = wilson_interval(neg, nrs)
    per_rover_energy = np.bincount(rs_rover, weights=rs_gen, minlength=n)
    per_rover_sols = np.bincount(rs_rover, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_rover_mean = np.where(per_rover_sols > 0, per_rover_energy / per_rover_sols, np.nan)
    per_rover_batt = np.full(n, np.nan)
    if battery.size:
        tmp = np.full(n, -np.inf)
        np.maximum.at(tmp, b_rover, battery)
        per_rover_batt = np.where(np.isfinite(tmp), tmp, np.nan)
    per_rover_min_margin = np.full(n, np.nan)
    if nrs:
        tmp = np.full(n, np.inf)
        np.minimum.at(tmp, rs_rover, rs_margin)
        per_rover_min_margin = np.where(np.isfinite(tmp), tmp, np.nan)
    # margin per sol index (for plots)
    ns_used = int(rs_sol.max()) + 1 if nrs else 0
    by_sol = {"sol": list(range(ns_used))}
    if nrs:
        cnt = np.bincount(rs_sol, minlength=ns_used)
        mean = np.bincount(rs_sol, weights=rs_margin, minlength=ns_used) / np.maximum(cnt, 1)
        mn = np.full(ns_used, np.inf)
        mx = np.full(ns_used, -np.inf)
        np.minimum.at(mn, rs_sol, rs_margin)
        np.maximum.at(mx, rs_sol, rs_margin)
        by_sol.update({"n": cnt.tolist(), "mean_margin_wh": np.where(cnt > 0, mean, np.nan).tolist(),
                       "min_margin_wh": np.where(cnt > 0, mn, np.nan).tolist(),
                       "max_margin_wh": np.where(cnt > 0, mx, np.nan).tolist()})
    return {
        "definition": "Appelbaum & Flood G_h with Pollack's net-flux polynomial; per rover and complete local sol "
                      "(midnight to midnight LTST): energy generated, load energy and margin [Wh]; battery per "
                      "night = maximum drawdown of the energy balance from local noon to noon [Wh]",
        "orientation": cfg.orientation, "tau_source": tau_source,
        "tau_mean": tau_sum / tau_cnt if tau_cnt else float("nan"),
        "peak_power_w": peak_w if tau_cnt else float("nan"),
        "rover_sols": nrs,
        "energy_generated_wh_per_sol": _summary(rs_gen),
        "load_wh_per_sol": _summary(rs_load),
        "margin_wh_per_sol": _summary(rs_margin),
        "negative_margin_fraction": neg / nrs if nrs else float("nan"),
        "negative_margin_ci95_low": lo, "negative_margin_ci95_high": hi, "negative_margin_count": neg,
        # sol-averaged power margin [W] = margin per sol / sol length in hours
        "margin_w": _summary(rs_margin / (SOL_S / 3600.0)),
        "battery_needed_wh": _summary(per_rover_batt[np.isfinite(per_rover_batt)]),  # worst night per rover
        "battery_needed_wh_per_night": {**_summary(battery),
                                         "p95": float(np.quantile(battery, 0.95)) if battery.size else float("nan")},
        "per_rover": {"mean_energy_wh_per_sol": per_rover_mean.tolist(),
                      "min_margin_wh": per_rover_min_margin.tolist(),
                      "battery_needed_wh": per_rover_batt.tolist(),
                      "complete_sols": per_rover_sols.tolist()},
        "by_sol": by_sol,
    }


def _budget_chunk(lat, lon, alive, prop_j, t, ut_unw, ls, ut, cfg: PowerConfig, climate) -> dict:
    """Per rover-sol energies and per-night battery needs of a block of rovers (local indices);
    ``ut_unw``: :func:`_ut_unwrapped_h` of the samples' times. Functions of time alone are numpy
    arrays here; every per-sample step is one compiled pass (:func:`_budget_rows`)."""
    n, m = lat.shape
    dt = float(t[1] - t[0])
    alive = np.ascontiguousarray(alive, dtype=np.bool_)
    # after a rover's end of life hold its last position (masked out of every sum below)
    latf, lonf = hold_position(_c64(lat), _c64(lon), alive)
    if climate is not None:
        tau = interpolate_climate(climate.dust_opacity, climate, ls[None, :], ut[None, :], latf, lonf)
    else:
        tau = np.full((n, m), cfg.tau_fixed)
    d = np.radians(declination_deg(ls))
    # the cells' combined factor in the order the budget has always multiplied it
    k_w = cfg.cell_efficiency * cfg.loss_factor * cfg.panel_area_m2
    dust = (1.0 - cfg.dust_degradation_per_sol) ** (t / SOL_S)
    orient = {"horizontal": 0, "sphere": 1, "tumbling_flat": 1}.get(cfg.orientation)
    if orient is None:
        raise ValueError(f"unknown orientation {cfg.orientation!r}")
    n_alive = alive.sum(axis=1)
    life_s = np.maximum(n_alive * dt, dt)
    prop_w = np.nan_to_num(np.asarray(prop_j, float) / life_s)
    full = int(math.floor(0.98 * SOL_S / dt))
    lt_unw = local_time_unwrapped_h(lonf, _c64(ut_unw))
    (rs_gen, rs_load, rs_rover, rs_sol, battery, b_rover, peak_w) = _budget_rows(
        latf, lonf, alive, _c64(tau), _c64(ut), lt_unw, np.sin(d), np.cos(d), toa_flux(ls), dust, prop_w,
        float(cfg.albedo), orient, float(k_w), float(cfg.load_day_w), float(cfg.load_night_w), dt, full)
    return {"rs_gen": rs_gen, "rs_load": rs_load, "rs_rover": rs_rover, "rs_sol": rs_sol,
            "battery": battery, "b_rover": b_rover,
            # per rover, so that totals over rovers do not depend on how rovers were split
            "tau_sum": np.where(alive, tau, 0.0).sum(axis=1), "tau_cnt": n_alive.astype(np.int64), "peak_w": peak_w}


def _c64(a) -> np.ndarray:
    # the one layout the compiled passes are compiled for
    return np.ascontiguousarray(a, dtype=np.float64)


@nb.njit(cache=True, nogil=True)
def _budget_rows(latf, lonf, alive, tau, ut, lt_unw, sin_d, cos_d, gob, dust, prop_w, albedo, orient, k_w,
                 load_day_w, load_night_w, dt, full):
    """The per-sample part of :func:`_budget_chunk`, rover by rover (module docstring); ``lt_unw``:
    :func:`~._tracks.local_time_unwrapped_h` of the held track. The same operations in the same
    order as the numpy expressions it replaced, so the numbers are identical bit for bit
    (tests/test_metrics_power.py compares it with that numpy form)."""
    n, m = latf.shape
    deg = np.pi / 180.0
    rad = 180.0 / np.pi
    # pass 1: the sun's cos z at each sample, the sol and night indices' ranges
    cosz = np.empty((n, m))
    sol_max = 0
    night_max = 0
    base = np.zeros(n)
    for i in range(n):
        first = 0
        for j in range(m):
            if alive[i, j]:
                first = j
                break
        for j in range(m):
            ltst = np_mod(ut[j] + lonf[i, j] / 15.0, 24.0)
            phi = latf[i, j] * deg
            om = (15.0 * ltst - 180.0) * deg
            cosz[i, j] = math.sin(phi) * sin_d[j] + math.cos(phi) * cos_d[j] * math.cos(om)
        base[i] = math.floor(lt_unw[i, first] / 24.0)
        for j in range(m):
            s = np.int64(math.floor(lt_unw[i, j] / 24.0) - base[i])
            nt = np.int64(math.floor((lt_unw[i, j] - 12.0) / 24.0) - base[i]) + 1
            sol_max = max(sol_max, s) if (i or j) else s
            night_max = max(night_max, nt) if (i or j) else nt
    nsol = sol_max + 2
    nn = night_max + 2
    rs_gen = np.empty(n * nsol)
    rs_load = np.empty(n * nsol)
    rs_rover = np.empty(n * nsol, np.int64)
    rs_sol = np.empty(n * nsol, np.int64)
    battery = np.empty(n * nn)
    b_rover = np.empty(n * nn, np.int64)
    peak_w = np.empty(n)
    gen = np.empty(nsol)
    load = np.empty(nsol)
    cnt = np.empty(nsol)
    bmax = np.empty(nn)
    bcnt = np.empty(nn, np.int64)
    net = np.empty(m)
    zen = np.empty(m)
    nf = np.empty(m)
    c = np.empty(m)
    nkey = np.empty(m, np.int64)
    n_rs = 0
    n_b = 0
    for i in range(n):
        gen[:] = 0.0
        load[:] = 0.0
        cnt[:] = 0.0
        peak = -np.inf
        cum = 0.0
        for j in range(m):
            zen[j] = math.acos(min(cosz[i, j], 1.0)) * rad if cosz[i, j] > 0.0 else 0.0
        for j in range(m):  # no calls in this loop: the polynomial runs in SIMD lanes
            nf[j] = _net_flux_scalar(zen[j], tau[i, j], albedo)
        for j in range(m):
            cz = cosz[i, j]
            if cz > 0.0:
                cc = min(cz, 1.0)
                gh = gob[j] * cc * nf[j] / (1.0 - albedo)
                gb = gob[j] * math.exp(-np_maximum(tau[i, j], 0.0) / cc)
                gdh = np_maximum(gh - gb * cc, 0.0)
            else:
                gh = 0.0
                gb = 0.0
                gdh = 0.0
            if orient == 0:
                geff = gh
            else:
                geff = 0.25 * gb + 0.5 * gdh + (0.5 * albedo) * gh
            a = alive[i, j]
            pw = k_w * geff * dust[j] if a else 0.0
            ld = ((load_day_w if cz > 0.0 else load_night_w) + prop_w[i]) if a else 0.0
            e_gen = pw * dt / 3600.0
            e_load = ld * dt / 3600.0
            net[j] = e_gen - e_load
            if a:
                peak = np_maximum(peak, pw)
                s = np.int64(math.floor(lt_unw[i, j] / 24.0) - base[i])
                s = min(max(s, 0), nsol - 1)
                gen[s] += e_gen
                load[s] += e_load
                cnt[s] += 1.0
            cum += net[j] if a else 0.0
            c[j] = cum
            nt = np.int64(math.floor((lt_unw[i, j] - 12.0) / 24.0) - base[i]) + 1
            nkey[j] = min(max(nt, 0), nn - 1)
        peak_w[i] = peak
        for s in range(nsol):
            if cnt[s] >= full:
                rs_gen[n_rs] = gen[s]
                rs_load[n_rs] = load[s]
                rs_rover[n_rs] = i
                rs_sol[n_rs] = s
                n_rs += 1
        # battery per night: maximum drawdown of the cumulative balance in each noon-to-noon
        # window, with the running maximum taken on c shifted by window (the numpy form)
        cmax = -np.inf
        for j in range(m):
            cmax = np_maximum(cmax, abs(c[j]))
        span = cmax * 4 + 1.0
        bmax[:] = 0.0
        bcnt[:] = 0
        runacc = -np.inf
        before = c[0] - net[0]  # the value before each window, carried forward (numpy's ffill)
        for j in range(m):
            shifted = c[j] + nkey[j] * span
            runacc = shifted if j == 0 else np_maximum(runacc, shifted)
            if j > 0 and nkey[j] != nkey[j - 1]:
                b = c[j] - net[j]
                if np.isfinite(b):
                    before = b
            runmax = np_maximum(runacc - nkey[j] * span, before)
            if alive[i, j]:
                bmax[nkey[j]] = np_maximum(bmax[nkey[j]], runmax - c[j])
                bcnt[nkey[j]] += 1
        for k in range(nn):
            if bcnt[k] >= full:
                battery[n_b] = bmax[k]
                b_rover[n_b] = i
                n_b += 1
    return (rs_gen[:n_rs].copy(), rs_load[:n_rs].copy(), rs_rover[:n_rs].copy(), rs_sol[:n_rs].copy(),
            battery[:n_b].copy(), b_rover[:n_b].copy(), peak_w)
