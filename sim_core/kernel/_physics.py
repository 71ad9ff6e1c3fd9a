"""The compiled kernel: unit-free physics of a rover step (paper Section 2.3) and the
rover-major, thread-parallel swarm loop. SI units throughout.

These functions work on plain floats and arrays; the validated public API is in
:mod:`sim_core.kernel.single` and :mod:`sim_core.montecarlo`. Everything here is
``numba.njit(cache=True)`` so a swarm run does no Python work and no allocation per step.

Forces (per unit mass, in the local east-north frame):

* wind (1):      F_W/m = (rho A c_D / 2m) |dv| dv,  dv = v_wind - v
* gravity (2):   F_G/m = g (sin alpha_e, sin alpha_n)
* friction (3):  F_F/m = g mu cos(beta), opposite to the velocity, with the static clamp

Integrators:

* ``EULER`` (0) — exactly the paper's scheme, eqs. (4)-(5): explicit drag and gravity, then
  friction on the speed, clamped at zero; position with the new velocity. First order;
  explicit drag is unstable for dt > ~2m/(rho A c_D |dv|) (tens of seconds on Mars).
* ``SEMI_IMPLICIT`` (1, default) — backward Euler in the velocity with the drag coefficient
  lagged, ``v' (1 + c) + a_F dt v'/|v'| = v + c w + a_G dt`` with ``c = k|w - v| dt/m``; friction
  acts along v' (which is parallel to the right-hand side), so the static clamp is exact.
  Unconditionally stable, never overshoots the wind, exact steady state (test 2) for any dt,
  first order in general and second-order local error when drag and friction are collinear
  (tests 1 and 2). Position with the trapezoidal mean of old and new velocity.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

EULER = 0
SEMI_IMPLICIT = 1

DEG = math.pi / 180.0
# Guard for the east spacing R cos(lat) at the poles: the nearest MOLA row is 0.125 deg away,
# cos(89.9999 deg) ~ 1.7e-6, so this floor only avoids a division by zero at exactly +-90 deg.
COSLAT_FLOOR = 1e-9
# contract + reciprocal + no-signed-zero: lets LLVM fuse multiply-adds; results stay
# bit-identical run to run and whatever the chunking (every rover runs the same code).
# no "contract": LLVM fused multiply-adds differently in a fresh compile than in the build numba
# loads from its cache (ulp-level differences between worker hosts with and without a cache)
FASTMATH = {"arcp", "nsz"}
#: a rover faster than this has diverged numerically (twice the speed of sound near the surface
#: of Mars; winds are tens of m/s): the kernel stops it and flags max speed = inf [m/s]
SPEED_DIVERGED_MS = 500.0


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def step_velocity(ve, vn, we, wn, rho, a_e, a_n, cos_beta, dt, k_area_over_m, g, mu, scheme):
    """Advance the rover velocity one step. Units: [m/s], [kg/m^3], [m/s^2], [s], [m^2/kg].

    ``a_e``, ``a_n`` are the non-drag, non-friction accelerations (gravity g sin(alpha), plus
    any steering or thrust); ``k_area_over_m`` = A c_D / (2 m) [m^2/kg]. Returns (ve, vn).
    """
    a_fric = g * mu * cos_beta
    due = we - ve
    dun = wn - vn
    c = k_area_over_m * rho * math.sqrt(due * due + dun * dun)  # drag rate [1/s]
    if scheme == EULER:
        v0e = ve + (c * due + a_e) * dt
        v0n = vn + (c * dun + a_n) * dt
        s0 = math.sqrt(v0e * v0e + v0n * v0n)
        v1 = s0 - a_fric * dt  # eq. (4)
        if v1 <= 0.0 or s0 == 0.0:  # static clamp
            return 0.0, 0.0
        f = v1 / s0  # eq. (5)
        return v0e * f, v0n * f
    cdt = c * dt
    pe = ve + cdt * we + a_e * dt
    pn = vn + cdt * wn + a_n * dt
    sp = math.sqrt(pe * pe + pn * pn)
    s1 = sp - a_fric * dt
    if s1 <= 0.0 or sp == 0.0:  # friction can hold the rover: static clamp
        return 0.0, 0.0
    f = s1 / (sp * (1.0 + cdt))
    return pe * f, pn * f


# ---------------------------------------------------------------- counter-based random numbers
# A rover's random stream is a pure function of (seed, rover index, step, lane): no state is
# carried between chunks, threads or workers, so a rover's path never depends on them.

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_G = np.uint64(0x9E3779B97F4A7C15)


@nb.njit(cache=True)
def _mix64(z):
    """SplitMix64 finaliser (Steele, Lea & Flood 2014): a bijective avalanche mix of 64 bits."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@nb.njit(cache=True)
def counter_uniform(seed, rover, step, lane):
    """Uniform (0, 1) from the counter (seed, rover, step, lane); all arguments non-negative ints."""
    z = _mix64(np.uint64(seed) ^ _mix64(np.uint64(rover) * _G + np.uint64(lane)))
    z = _mix64(z ^ (np.uint64(step) * _G))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True)
def counter_normal_pair(seed, rover, step, lane):
    """Two independent standard normals (Box-Muller) from lanes 2*lane and 2*lane + 1."""
    u1 = counter_uniform(seed, rover, step, 2 * lane)
    u2 = counter_uniform(seed, rover, step, 2 * lane + 1)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


@nb.njit(cache=True)
def counter_normals(seed, rover, n_steps, lane):
    """Array of the normal pairs a rover sees at steps 0..n_steps-1 (for tests)."""
    out = np.empty((n_steps, 2))
    for i in range(n_steps):
        out[i, 0], out[i, 1] = counter_normal_pair(seed, rover, i, lane)
    return out


@nb.njit(cache=True, fastmath=FASTMATH)
def advance_position(lat, lon, ve, vn, de, dn, radius):
    """Move by (de, dn) [m] east/north from (lat, lon) [deg]; handle pole crossing and wrap.

    Returns (lat, lon, ve, vn): the velocity is reversed when the rover crosses a pole,
    because the local east and north axes turn by 180 deg there.
    """
    return _advance(lat, lon, ve, vn, de, dn, 360.0 / (2.0 * math.pi * radius),
                    1.0 / max(math.cos(lat * DEG), COSLAT_FLOOR))


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _advance(lat, lon, ve, vn, de, dn, deg_per_m, inv_coslat):
    """:func:`advance_position` with 360 / (2 pi R) and 1 / max(cos(lat), COSLAT_FLOOR) supplied
    (the kernel computes the reciprocal once a step and shares it with the terrain slope)."""
    # The paper writes R_lon = R cos(q_lat/(180 pi)); that is a typo for R cos(q_lat pi/180).
    lat_new = lat + dn * deg_per_m
    lon_new = lon + de * deg_per_m * inv_coslat
    if lat_new > 90.0:
        lat_new = 180.0 - lat_new
        lon_new += 180.0
        ve = -ve
        vn = -vn
    elif lat_new < -90.0:
        lat_new = -180.0 - lat_new
        lon_new += 180.0
        ve = -ve
        vn = -vn
    if lon_new >= 360.0:
        lon_new -= 360.0
    elif lon_new < 0.0:
        lon_new += 360.0
    if not 0.0 <= lon_new < 360.0:  # near a pole one step can sweep more than a full turn
        lon_new = lon_new % 360.0
    return lat_new, lon_new, ve, vn


@nb.njit(cache=True, fastmath=FASTMATH)
def _wrap_index(j, n):
    """j mod n for j in [-n, 2n) without an integer division (the hot loop calls this a lot)."""
    if j < 0:
        return j + n
    if j >= n:
        return j - n
    return j


@nb.njit(cache=True, fastmath=FASTMATH)
def _row_step(height, i, j, nlat):
    """Central-difference height step between rows at node (i, j) [m] (one-sided at the ends)."""
    if nlat == 1:
        return 0.0
    if i == 0:
        return float(height[1, j]) - float(height[0, j])
    if i == nlat - 1:
        return float(height[i, j]) - float(height[i - 1, j])
    return 0.5 * (float(height[i + 1, j]) - float(height[i - 1, j]))


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _terrain_locate(lat, lon, nlat, nlon, tgeom, inv_dlat, inv_dlon):
    """Cell (i0, j0) and fractional position (fi, tj) of (lat, lon) on the height grid
    (inv_dlat, inv_dlon = 1 / tgeom[1], 1 / tgeom[3]: the hot loop multiplies)."""
    fi = (lat - tgeom[0]) * inv_dlat
    if fi < 0.0:
        fi = 0.0
    elif fi > nlat - 1.0:
        fi = nlat - 1.0
    i0 = int(fi)
    if i0 > nlat - 2:
        i0 = max(nlat - 2, 0)
    fj = (lon - tgeom[2]) * inv_dlon
    j = math.floor(fj)
    return i0, _wrap_index(int(j), nlon), fi, fj - j


@nb.njit(cache=True, fastmath=FASTMATH)
def _terrain_cell(height, i0, j0, nlat, nlon):
    """The 12 numbers of one cell: corner heights and corner gradient steps [m]
    (h00, h01, h10, h11, column steps c.., row steps r..)."""
    i1 = min(i0 + 1, nlat - 1)
    j1 = _wrap_index(j0 + 1, nlon)
    jm = _wrap_index(j0 - 1, nlon)
    jp = _wrap_index(j1 + 1, nlon)
    a0 = float(height[i0, jm])
    a1 = float(height[i0, j0])
    a2 = float(height[i0, j1])
    a3 = float(height[i0, jp])
    b0 = float(height[i1, jm])
    b1 = float(height[i1, j0])
    b2 = float(height[i1, j1])
    b3 = float(height[i1, jp])
    return (a1, a2, b1, b2, 0.5 * (a2 - a0), 0.5 * (a3 - a1), 0.5 * (b2 - b0), 0.5 * (b3 - b1),
            _row_step(height, i0, j0, nlat), _row_step(height, i0, j1, nlat),
            _row_step(height, i1, j0, nlat), _row_step(height, i1, j1, nlat))


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _terrain_eval(cell, i0, fi, tj, inv_coslat, kx, ky):
    """Height and slope terms from a cell's 12 numbers (see :func:`terrain_sample`);
    kx, ky = 1 / (dlon DEG R), 1 / (dlat DEG R) [1/m], inv_coslat = 1 / max(cos lat, COSLAT_FLOOR)."""
    h00, h01, h10, h11, c00, c01, c10, c11, r00, r01, r10, r11 = cell
    ti = fi - i0
    w00 = (1.0 - ti) * (1.0 - tj)
    w01 = (1.0 - ti) * tj
    w10 = ti * (1.0 - tj)
    w11 = ti * tj
    h = w00 * h00 + w01 * h01 + w10 * h10 + w11 * h11
    dh_di = w00 * r00 + w01 * r01 + w10 * r10 + w11 * r11
    dh_dj = w00 * c00 + w01 * c01 + w10 * c10 + w11 * c11
    gx = dh_dj * kx * inv_coslat  # dh/dx_east
    gy = dh_di * ky  # dh/dy_north (dlat is signed)
    # sin(atan(-x)) and cos(atan(x)) without trigonometric calls
    ie = 1.0 / math.sqrt(1.0 + gx * gx)
    inn = 1.0 / math.sqrt(1.0 + gy * gy)
    return h, -gx * ie, -gy * inn, ie * inn


@nb.njit(cache=True, fastmath=FASTMATH)
def _clamped_coslat(lat, fi, nlat, tgeom):
    """cos of the latitude, or of the outermost row's latitude beyond it: the grid has no data
    closer to the pole, so the east spacing stays that of the polar row (32 m at 4 px/deg)."""
    if fi <= 0.0 or fi >= nlat - 1.0:
        return math.cos((tgeom[0] + fi * tgeom[1]) * DEG)
    return math.cos(lat * DEG)


@nb.njit(cache=True, fastmath=FASTMATH)
def terrain_sample(lat, lon, height, tgeom, radius):
    """Height [m] and slope terms at (lat, lon) [deg] on a MOLA-style grid.

    ``tgeom`` = (lat0, dlat, lon0, dlon, use_constant, sin_ae, sin_an, cos_beta). Returns
    (h, sin(alpha_e), sin(alpha_n), cos(beta)). Height and gradient are both bilinear
    interpolations: of the heights, and of the central-difference gradients at the four cell
    corners. (Differentiating the bilinear height patch instead gives a gradient that jumps
    at every cell edge; a rover then chatters across valley floors at ~g sin(alpha) dt
    forever instead of settling where the slope drops below the friction angle.)
    alpha > 0 means the ground descends toward east/north: tan(alpha_e) = -dh/dx_east;
    cos(beta) = cos(alpha_e) cos(alpha_n) (the paper's e_n . e_h).
    """
    if tgeom[4] != 0.0:
        return 0.0, tgeom[5], tgeom[6], tgeom[7]
    nlat = height.shape[0]
    nlon = height.shape[1]
    i0, j0, fi, tj = _terrain_locate(lat, lon, nlat, nlon, tgeom, 1.0 / tgeom[1], 1.0 / tgeom[3])
    cell = _terrain_cell(height, i0, j0, nlat, nlon)
    return _terrain_eval(cell, i0, fi, tj, 1.0 / max(_clamped_coslat(lat, fi, nlat, tgeom), COSLAT_FLOOR),
                         1.0 / (tgeom[3] * DEG * radius), 1.0 / (tgeom[1] * DEG * radius))


@nb.njit(cache=True)
def terrain_sample_many(lat, lon, height, tgeom, radius):
    """Vectorised :func:`terrain_sample` over 1-D arrays: (h, sin_ae, sin_an, cos_beta)."""
    n = lat.shape[0]
    out = np.empty((4, n))
    for k in range(n):
        out[0, k], out[1, k], out[2, k], out[3, k] = terrain_sample(lat[k], lon[k], height, tgeom, radius)
    return out


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _axis(x, x0, inv_dx, n, cyclic):
    """Index pair and weight of x on a regular axis (inv_dx = 1/step); cyclic axes wrap,
    others clamp."""
    if n == 1:
        return 0, 0, 0.0
    f = (x - x0) * inv_dx
    if cyclic:
        f = f - math.floor(f / n) * n
        i0 = int(f)
        if i0 >= n:
            i0 = n - 1
        i1 = i0 + 1
        if i1 == n:
            i1 = 0
        return i0, i1, f - i0
    if f <= 0.0:
        return 0, 1, 0.0
    if f >= n - 1.0:
        return n - 2, n - 1, 1.0
    i0 = int(f)
    return i0, i0 + 1, f - i0


@nb.njit(cache=True, fastmath=FASTMATH)
def _climate_axes(ls, ut, lat, lon, fields, cgeom):
    """Corner indices and weights of (ls, ut, lat, lon) on the climate grid (see :func:`climate_sample`)."""
    ny, nx, ns, nt = fields.shape[0], fields.shape[1], fields.shape[2], fields.shape[3]
    s0, s1, ws = _axis(ls, cgeom[0], cgeom[1], ns, True)
    t0, t1, wt = _axis(ut, cgeom[2], cgeom[3], nt, True)
    y0, y1, wy = _axis(lat, cgeom[4], cgeom[5], ny, False)
    x0, x1, wx = _axis(lon, cgeom[6], cgeom[7], nx, True)
    return s0, s1, ws, t0, t1, wt, y0, y1, wy, x0, x1, wx


@nb.njit(cache=True, fastmath=FASTMATH)
def _climate_gather(fields, s0, s1, t0, t1, y0, y1, x0, x1, n_ch, buf):
    """Copy the 16 corner values of the first ``n_ch`` channels into ``buf[corner, st, ch]``
    (place corner c = 2 [lat] + [lon], time corner st = 2 [season] + [UT])."""
    for c in range(4):
        yc = y1 if c & 2 else y0
        xc = x1 if c & 1 else x0
        for ch in range(n_ch):
            buf[c, 0, ch] = fields[yc, xc, s0, t0, ch]
            buf[c, 1, ch] = fields[yc, xc, s0, t1, ch]
            buf[c, 2, ch] = fields[yc, xc, s1, t0, ch]
            buf[c, 3, ch] = fields[yc, xc, s1, t1, ch]


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _climate_combine(buf, ws, wt, wy, wx, with_sd, f):
    """The multilinear sample from the 16 gathered corners: (u, v, ln rho0, su, sv)."""
    w00 = (1.0 - ws) * (1.0 - wt)
    w01 = (1.0 - ws) * wt
    w10 = ws * (1.0 - wt)
    w11 = ws * wt
    u = 0.0
    v = 0.0
    q = 0.0
    su = 0.0
    sv = 0.0
    for c in range(4):
        wc = (wy if c & 2 else 1.0 - wy) * (wx if c & 1 else 1.0 - wx)
        u += wc * (w00 * buf[c, 0, 0] + w01 * buf[c, 1, 0] + w10 * buf[c, 2, 0] + w11 * buf[c, 3, 0])
        v += wc * (w00 * buf[c, 0, 1] + w01 * buf[c, 1, 1] + w10 * buf[c, 2, 1] + w11 * buf[c, 3, 1])
        q += wc * (w00 * buf[c, 0, 2] + w01 * buf[c, 1, 2] + w10 * buf[c, 2, 2] + w11 * buf[c, 3, 2])
        if with_sd:
            su += wc * (w00 * buf[c, 0, 3] + w01 * buf[c, 1, 3] + w10 * buf[c, 2, 3] + w11 * buf[c, 3, 3])
            sv += wc * (w00 * buf[c, 0, 4] + w01 * buf[c, 1, 4] + w10 * buf[c, 2, 4] + w11 * buf[c, 3, 4])
    return f * u, f * v, q, f * su, f * sv


@nb.njit(cache=True, fastmath=FASTMATH)
def climate_sample(ls, ut, lat, lon, fields, cgeom, with_sd):
    """Wind (u, v) [m/s], ln(rho reduced to the areoid) and wind SD (su, sv) [m/s] at one
    place and time; the SD channels are read only when ``with_sd``.

    ``fields`` is (n_lat, n_lon, n_season, n_ut, 5) float32 holding (u, v, ln rho0, su, sv): place-major,
    so a rover that stays in a cell for hours reads the same few kilobytes.
    ``cgeom`` = (ls0, 1/dls, ut0, 1/dut, lat0, 1/dlat, lon0, 1/dlon, wind factor) (inverse
    steps: the hot loop multiplies; the wind factor [-] scales u, v, su, sv: the log-profile
    move of the grid to the rover's height, ClimateGrid.wind_factor). Season [deg Ls] and UT [h] are cyclic, longitude cyclic, latitude
    clamped. Linear in every axis (ln rho: log-linear rho).
    """
    s0, s1, ws, t0, t1, wt, y0, y1, wy, x0, x1, wx = _climate_axes(ls, ut, lat, lon, fields, cgeom)
    buf = np.empty((4, 4, 5))
    _climate_gather(fields, s0, s1, t0, t1, y0, y1, x0, x1, 5 if with_sd else 3, buf)
    return _climate_combine(buf, ws, wt, wy, wx, with_sd, cgeom[8])


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def table_value(table, t, table_dt):
    """Linear interpolation in a regularly sampled table at time t [s]."""
    x = t / table_dt
    k = int(x)
    if k >= table.shape[0] - 1:
        k = table.shape[0] - 2
    f = x - k
    return table[k] + f * (table[k + 1] - table[k])


@nb.njit(cache=True)
def integrate_series(v0e, v0n, we, wn, rho, sin_ae, sin_an, cos_beta, dt, k_area_over_m, g, mu, scheme):
    """Velocity history of one rover under prescribed per-step forcing arrays (length N).

    Returns (ve, vn) arrays of length N + 1, the velocity at t = 0, dt, ..., N dt.
    """
    n = we.shape[0]
    ve = np.empty(n + 1)
    vn = np.empty(n + 1)
    ve[0] = v0e
    vn[0] = v0n
    for i in range(n):
        ve[i + 1], vn[i + 1] = step_velocity(ve[i], vn[i], we[i], wn[i], rho[i], g * sin_ae[i], g * sin_an[i],
                                             cos_beta[i], dt, k_area_over_m, g, mu, scheme)
    return ve, vn


# ---------------------------------------------------------------- swarm propagation
# Kept in this module on purpose: numba's on-disk cache only notices edits to the file of
# the cached function, so the swarm loop must live beside the functions it inlines.

# per-rover state columns of the ``state`` array
(S_LAT, S_LON, S_VE, S_VN, S_DIST, S_MOVING, S_VMAX, S_TIME, S_DAYDIST, S_PROP_J, S_ARRIVED,
 S_LT_PREV, S_XU_F, S_XV_F, S_XU_D, S_XV_D, S_ARRIVAL_T, S_BRAKED) = range(18)
N_STATE = 18

# guidance parameter vector ``gp`` (see sim_core.params.Guidance)
(G_ACTIVE, G_NIGHT, G_DAY_START, G_DAY_END, G_TLAT, G_TLON, G_STOP_M, G_HOLD_COS, G_DAY_CAP_M,
 G_STEER, G_THRUST, G_MU_STATIC, G_PROP_KG, G_TARGET) = range(14)
N_GUIDANCE = 14

# variability parameter vector ``vp`` (see sim_core.params.Variability)
V_ON, V_SCALE, V_A_FAST, V_A_DAY, V_FRAC_DAY, V_EVERY, V_SEED = range(7)
N_VARIABILITY = 7


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _bearing(lat, lon, tlat, tlon):
    """Unit vector (east, north) of the great-circle course to the target, and the distance
    [rad] to it (haversine)."""
    p1 = lat * DEG
    p2 = tlat * DEG
    dl = (tlon - lon) * DEG
    be = math.sin(dl) * math.cos(p2)
    bn = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    nb_ = math.sqrt(be * be + bn * bn)
    a = math.sin(0.5 * (p2 - p1)) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(0.5 * dl) ** 2
    d = 2.0 * math.asin(min(1.0, math.sqrt(a)))
    if nb_ == 0.0:
        return 0.0, 0.0, d
    return be / nb_, bn / nb_, d


def propagate_swarm(state, rover_ids, n_steps, dt, out_every, scheme,
                    k_area_over_m, g, mu, radius,
                    height, tgeom, fields, cgeom, inv_scale_height,
                    ls_tab, ut_tab, table_dt, gp, vp, climate_every,
                    out_lat, out_lon):
    """Advance every rover ``n_steps[r]`` steps of ``dt`` [s] from its ``state`` row
    (:func:`propagate_swarm_from` with each rover's first step index taken from its elapsed time)."""
    step0 = (state[:, S_TIME] / dt + 0.5).astype(np.int64)
    propagate_swarm_from(state, rover_ids, step0, n_steps, dt, out_every, scheme,
                         k_area_over_m, g, mu, radius, height, tgeom, fields, cgeom, inv_scale_height,
                         ls_tab, ut_tab, table_dt, gp, vp, climate_every, out_lat, out_lon)


@nb.njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _propagate_rovers(state, rover_ids, step0, n_steps, dt, out_every, scheme,
                         k_area_over_m, g, mu, radius,
                         height, tgeom, fields, cgeom, inv_scale_height,
                         ls_tab, ut_tab, table_dt, gp, vp, climate_every,
                         out_lat, out_lon):
    """:func:`propagate_swarm_from` rover by rover (each rover its whole slice in turn): the
    guided runs, whose per-step control laws branch and call trigonometric functions."""
    n = state.shape[0]
    guided = gp[G_ACTIVE] != 0.0
    varied = vp[V_ON] != 0.0
    seed = np.int64(vp[V_SEED])
    every = max(np.int64(vp[V_EVERY]), 1)
    n_ch = 5 if varied else 3
    nlat = height.shape[0]
    nlon = height.shape[1]
    const_ground = tgeom[4] != 0.0
    # loop invariants, hoisted by hand (the compiler cannot: the loop writes arrays it might alias):
    # one division a step (1 / cos lat) instead of seven
    inv_dlat = 1.0 / tgeom[1]
    inv_dlon = 1.0 / tgeom[3]
    kx = 1.0 / (tgeom[3] * DEG * radius)
    ky = 1.0 / (tgeom[1] * DEG * radius)
    deg_per_m = 360.0 / (2.0 * math.pi * radius)
    af = vp[V_A_FAST]
    ad = vp[V_A_DAY]
    bf = math.sqrt(1.0 - af * af)
    bd = math.sqrt(1.0 - ad * ad)
    gscale = vp[V_SCALE]
    cf = math.sqrt(1.0 - vp[V_FRAC_DAY])
    cd = math.sqrt(vp[V_FRAC_DAY])
    # cos/sin of the latitude are exact at every multiple of both intervals (slices start there)
    # and rotated in between by the latitude change of a step
    a_, b_ = climate_every, out_every
    while b_:
        a_, b_ = b_, a_ % b_
    sync_every = climate_every // a_ * out_every
    for r in nb.prange(n):
        lat = state[r, S_LAT]
        lon = state[r, S_LON]
        ve = state[r, S_VE]
        vn = state[r, S_VN]
        dist = state[r, S_DIST]
        moving = state[r, S_MOVING]
        vmax = state[r, S_VMAX]
        t = state[r, S_TIME]
        daydist = state[r, S_DAYDIST]
        prop_j = state[r, S_PROP_J]
        arrived = state[r, S_ARRIVED]
        lt_prev = state[r, S_LT_PREV]
        xuf = state[r, S_XU_F]
        xvf = state[r, S_XV_F]
        xud = state[r, S_XU_D]
        xvd = state[r, S_XV_D]
        t_arr = state[r, S_ARRIVAL_T]
        braked = state[r, S_BRAKED]
        rid = rover_ids[r]
        i0 = step0[r]  # global step index of this call's first step
        if i0 == 0:
            out_lat[r, 0] = lat
            out_lon[r, 0] = lon
        k = i0 // out_every  # trajectory column of the last output so far
        countdown = out_every - i0 % out_every
        gust = (every - i0 % every) % every  # steps to the next OU refresh (no division a step)
        climate_due = 0  # a fresh sample at the first step: a slice starts on a climate step
        we_m = 0.0
        wn_m = 0.0
        lnrho0 = 0.0
        su = 0.0
        sv = 0.0
        # the 16 climate corners and their grid cell/time bin: a rover stays in one for hours, so
        # a refresh is usually just new weights on the same corners
        cbuf = np.empty((4, 4, 5))
        k_s = -1
        k_t = -1
        k_y = -1
        k_x = -1
        # (rotation error < 1e-14 over a sync interval): no cos call on most steps
        sync_cd = (sync_every - i0 % sync_every) % sync_every  # steps to the next exact cos/sin
        coslat = 1.0
        sinlat = 0.0
        # the density: exact at each climate refresh, in between rho = rho_r exp(q - q_r) with
        # q = ln rho0 - h / H changed only by the height (|q - q_r| ~ dh / H < 0.01): no exp call
        rho_r = 0.0
        q_r = 0.0
        ci = -1
        cj = -1
        h00, h01, h10, h11, c00, c01, c10, c11, r00, r01, r10, r11 = _terrain_cell(height, 0, 0, nlat, nlon)
        for i in range(n_steps[r]):
            step = i0 + i
            fresh = climate_due == 0  # a climate refresh at this step
            sync = sync_cd == 0 or i == 0
            sync_cd = sync_every - 1 if sync_cd == 0 else sync_cd - 1
            if sync:
                coslat = math.cos(lat * DEG)
                sinlat = math.sin(lat * DEG)
            inv_c = 1.0 / max(coslat, COSLAT_FLOOR)
            if const_ground:
                h, sae, san, cb = 0.0, tgeom[5], tgeom[6], tgeom[7]
            else:
                ti0, tj0, fi, tj = _terrain_locate(lat, lon, nlat, nlon, tgeom, inv_dlat, inv_dlon)
                if ti0 != ci or tj0 != cj:  # entered another cell: load its 12 numbers once
                    ci = ti0
                    cj = tj0
                    h00, h01, h10, h11, c00, c01, c10, c11, r00, r01, r10, r11 = _terrain_cell(
                        height, ci, cj, nlat, nlon)
                inv_ct = inv_c if 0.0 < fi < nlat - 1.0 else 1.0 / max(_clamped_coslat(lat, fi, nlat, tgeom),
                                                                       COSLAT_FLOOR)
                h, sae, san, cb = _terrain_eval((h00, h01, h10, h11, c00, c01, c10, c11, r00, r01, r10, r11),
                                                ci, fi, tj, inv_ct, kx, ky)
            if fresh:
                climate_due = climate_every
                ls = table_value(ls_tab, t, table_dt)
                ut = table_value(ut_tab, t, table_dt)
                s0, s1, ws, t0, t1, wt, y0, y1, wy, x0, x1, wx = _climate_axes(ls, ut, lat, lon, fields, cgeom)
                if s0 != k_s or t0 != k_t or y0 != k_y or x0 != k_x:  # (the low corner fixes the high one)
                    k_s = s0
                    k_t = t0
                    k_y = y0
                    k_x = x0
                    _climate_gather(fields, s0, s1, t0, t1, y0, y1, x0, x1, n_ch, cbuf)
                we_m, wn_m, lnrho0, su, sv = _climate_combine(cbuf, ws, wt, wy, wx, varied, cgeom[8])
            climate_due -= 1
            we = we_m
            wn = wn_m
            if varied:
                if gust == 0:  # step % every == 0: refresh the OU states (exact discretisation)
                    gust = every
                    # keyed by the update count, not the step: the same gusts at any dt whose
                    # multiple is the update interval, so a step-size study sees integration error only
                    n1, n2 = counter_normal_pair(seed, rid, step // every, 0)
                    n3, n4 = counter_normal_pair(seed, rid, step // every, 1)
                    if step == 0:  # start in the stationary distribution
                        xuf, xvf, xud, xvd = n1, n2, n3, n4
                    else:
                        xuf = af * xuf + bf * n1
                        xvf = af * xvf + bf * n2
                        xud = ad * xud + bd * n3
                        xvd = ad * xvd + bd * n4
                gust -= 1
                we += gscale * su * (cf * xuf + cd * xud)
                wn += gscale * sv * (cf * xvf + cd * xvd)
            q = lnrho0 - h * inv_scale_height  # hydrostatic: rover height vs areoid
            x = q - q_r
            if fresh:
                rho = math.exp(q)
                rho_r = rho
                q_r = q
            else:  # exp(x), 7 terms: relative error < 2e-16 at |x| = 0.01 (the default 60 s refresh),
                # 3e-11 at 0.1 (a 1 km drop between refreshes)
                rho = rho_r * (1.0 + x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (
                    1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0)))))))
            a_e = g * sae
            a_n = g * san
            brake = False
            if guided:
                lt = table_value(ut_tab, t, table_dt) + lon / 15.0
                lt = lt - math.floor(lt / 24.0) * 24.0
                if lt < lt_prev:  # local midnight passed: a new sol for the daily cap
                    daydist = 0.0
                lt_prev = lt
                if gp[G_NIGHT] != 0.0 and not (gp[G_DAY_START] <= lt < gp[G_DAY_END]):
                    brake = True
                if gp[G_DAY_CAP_M] > 0.0 and daydist >= gp[G_DAY_CAP_M]:
                    brake = True
                if gp[G_TARGET] != 0.0:
                    be, bn, dtar = _bearing(lat, lon, gp[G_TLAT], gp[G_TLON])
                    if dtar * radius <= gp[G_STOP_M]:
                        if t_arr < 0.0:
                            t_arr = t
                        arrived = 1.0
                    if arrived != 0.0 and gp[G_STOP_M] > 0.0:
                        brake = True
                    wmag = math.sqrt(we * we + wn * wn)
                    if gp[G_HOLD_COS] <= 1.0 and wmag > 0.0 and (we * be + wn * bn) < gp[G_HOLD_COS] * wmag:
                        brake = True
                    if gp[G_STEER] > 0.0:
                        due = we - ve
                        dun = wn - vn
                        urel = math.sqrt(due * due + dun * dun)
                        if urel > 0.0:
                            # lateral force up to a fraction of the drag, on the target's side
                            pe = -dun / urel
                            pn = due / urel
                            side = pe * be + pn * bn
                            if side < 0.0:
                                pe = -pe
                                pn = -pn
                            drag_acc = k_area_over_m * rho * urel * urel
                            frac = gp[G_STEER] * min(1.0, abs(side) * 4.0)
                            a_e += frac * drag_acc * pe
                            a_n += frac * drag_acc * pn
                    if gp[G_THRUST] > 0.0 and arrived == 0.0:
                        a_e += gp[G_THRUST] * be
                        a_n += gp[G_THRUST] * bn
                if gp[G_MU_STATIC] > mu and ve == 0.0 and vn == 0.0:
                    # breakaway: at rest the drive must beat static friction mu_s
                    c0 = k_area_over_m * rho * math.sqrt(we * we + wn * wn)
                    de0 = c0 * we + a_e
                    dn0 = c0 * wn + a_n
                    if de0 * de0 + dn0 * dn0 <= (g * gp[G_MU_STATIC] * cb) ** 2:
                        brake = True
            if brake:
                ve1 = 0.0
                vn1 = 0.0
                braked += dt
            else:
                ve1, vn1 = step_velocity(ve, vn, we, wn, rho, a_e, a_n, cb, dt, k_area_over_m, g, mu, scheme)
            if scheme == EULER or brake:
                de = ve1 * dt  # paper: dx = v^i dt
                dn = vn1 * dt
            else:
                de = 0.5 * (ve + ve1) * dt
                dn = 0.5 * (vn + vn1) * dt
            speed = math.sqrt(ve1 * ve1 + vn1 * vn1)
            if not speed < SPEED_DIVERGED_MS:  # (also NaN) the explicit scheme blew up: stop here,
                vmax = math.inf                # before a wild step indexes off the grids
                break
            if speed > 0.0:
                moving += dt
                if speed > vmax:
                    vmax = speed
            ds = math.sqrt(de * de + dn * dn)
            dist += ds
            if guided:
                daydist += ds
                if gp[G_THRUST] > 0.0 and gp[G_TARGET] != 0.0 and arrived == 0.0 and not brake:
                    # electrical energy of the thrust: work F ds / efficiency, F = m a_T,
                    # G_PROP_KG = m / efficiency
                    prop_j += gp[G_THRUST] * ds * gp[G_PROP_KG]
            lat, lon, ve, vn = _advance(lat, lon, ve1, vn1, de, dn, deg_per_m, inv_c)
            if ve == ve1 and vn == vn1:  # no pole crossed: rotate (cos, sin) by the latitude step
                d = dn * deg_per_m * DEG
                d2 = d * d
                cosd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
                sind = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
                c_ = coslat
                coslat = c_ * cosd - sinlat * sind
                sinlat = sinlat * cosd + c_ * sind
            else:
                coslat = math.cos(lat * DEG)
                sinlat = math.sin(lat * DEG)
            t += dt
            countdown -= 1
            if countdown == 0:
                countdown = out_every
                k += 1
                if k < out_lat.shape[1]:
                    out_lat[r, k] = lat
                    out_lon[r, k] = lon
        state[r, S_LAT] = lat
        state[r, S_LON] = lon
        state[r, S_VE] = ve
        state[r, S_VN] = vn
        state[r, S_DIST] = dist
        state[r, S_MOVING] = moving
        state[r, S_VMAX] = vmax
        state[r, S_TIME] = t
        state[r, S_DAYDIST] = daydist
        state[r, S_PROP_J] = prop_j
        state[r, S_ARRIVED] = arrived
        state[r, S_LT_PREV] = lt_prev
        state[r, S_XU_F] = xuf
        state[r, S_XV_F] = xvf
        state[r, S_XU_D] = xud
        state[r, S_XV_D] = xvd
        state[r, S_ARRIVAL_T] = t_arr
        state[r, S_BRAKED] = braked


# ---------------------------------------------------------------- swarm propagation in SIMD blocks
LANES = 8  # rovers stepped together, one per SIMD lane (8 doubles: one AVX-512 register)
# block field rows
(F_LAT, F_LON, F_VE, F_VN, F_DIST, F_MOV, F_VMAX, F_T, F_COS, F_SIN, F_WE, F_WN, F_RHOR, F_HR,
 F_FI, F_TI, F_TJ, F_CI, F_CJ, F_ACT, F_FLAG,
 F_H00, F_H01, F_H10, F_H11, F_C00, F_C01, F_C10, F_C11, F_R00, F_R01, F_R10, F_R11,
 F_FRESH, F_GUST, F_WEM, F_WNM, F_LNR, F_SU, F_SV, F_XUF, F_XVF, F_XUD, F_XVD, F_GK,
 F_KS, F_KT, F_KY, F_KX, F_S1, F_T1, F_Y1, F_X1, F_WS, F_WT, F_WY, F_WX, F_NG, F_LS, F_UT, F_U1, F_U2, F_U3, F_U4) = range(64)
F_CB = 64  # 80 rows: climate corners (corner, time corner, channel)
NF = F_CB + 80

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_POW2 = np.array([2.0 ** k for k in range(-1022, 1024)])


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _vexp(x):
    """exp(x) without a libm call (vectorisable): 2^n exp(r), |r| <= ln2 / 2, Taylor to r^13."""
    x = min(max(x, -700.0), 700.0)
    nf = math.floor(x * _LOG2E + 0.5)
    r = (x - nf * _LN2_HI) - nf * _LN2_LO
    p = 1.0 + r * (1.0 + r * (1.0 / 2 + r * (1.0 / 6 + r * (1.0 / 24 + r * (1.0 / 120 + r * (1.0 / 720 + r * (
        1.0 / 5040 + r * (1.0 / 40320 + r * (1.0 / 362880 + r * (1.0 / 3628800 + r * (1.0 / 39916800 + r * (
            1.0 / 479001600 + r * (1.0 / 6227020800.0)))))))))))))
    return p * _POW2[int(nf) + 1022]


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _vlog_unit(u):
    """ln(u) for u in [2^-64, 1] without a libm call (vectorisable)."""
    m = u
    e = 0.0
    c = m < 2.0 ** -32
    m = m * 2.0 ** 32 if c else m
    e = e - 32.0 if c else e
    c = m < 2.0 ** -16
    m = m * 2.0 ** 16 if c else m
    e = e - 16.0 if c else e
    c = m < 2.0 ** -8
    m = m * 2.0 ** 8 if c else m
    e = e - 8.0 if c else e
    c = m < 2.0 ** -4
    m = m * 2.0 ** 4 if c else m
    e = e - 4.0 if c else e
    c = m < 0.25
    m = m * 4.0 if c else m
    e = e - 2.0 if c else e
    c = m < 0.5
    m = m * 2.0 if c else m
    e = e - 1.0 if c else e
    c = m < 0.7071067811865476
    m = m * 2.0 if c else m
    e = e - 1.0 if c else e
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    p = 1.0 + z * (1.0 / 3 + z * (1.0 / 5 + z * (1.0 / 7 + z * (1.0 / 9 + z * (1.0 / 11 + z * (
        1.0 / 13 + z * (1.0 / 15 + z * (1.0 / 17 + z * (1.0 / 19 + z * (1.0 / 21))))))))))
    return e * _LN2_HI + (e * _LN2_LO + 2.0 * s * p)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _vsincos_2pi(u):
    """(cos 2 pi u, sin 2 pi u) without a libm call (vectorisable)."""
    a = u - math.floor(u + 0.5)
    a4 = 4.0 * a
    q = math.floor(a4 + 0.5)
    th = (a4 - q) * (0.5 * math.pi)
    z = th * th
    sn = th * (1.0 - z * (1.0 / 6 - z * (1.0 / 120 - z * (1.0 / 5040 - z * (1.0 / 362880 - z * (
        1.0 / 39916800 - z * (1.0 / 6227020800.0 - z * (1.0 / 1307674368000.0 - z * (1.0 / 355687428096000.0)))))))))
    cs = 1.0 - z * (0.5 - z * (1.0 / 24 - z * (1.0 / 720 - z * (1.0 / 40320 - z * (1.0 / 3628800 - z * (
        1.0 / 479001600 - z * (1.0 / 87178291200.0 - z * (1.0 / 20922789888000.0))))))))
    qm = q - 4.0 * math.floor(q * 0.25)
    c1 = -sn if qm == 1.0 else (-cs if qm == 2.0 else sn)
    s1 = cs if qm == 1.0 else (-sn if qm == 2.0 else -cs)
    return (cs if qm == 0.0 else c1), (sn if qm == 0.0 else s1)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _vaxis(x, x0, inv_dx, n, cyclic):
    """:func:`_axis` with float indices (vectorisable)."""
    if n == 1:
        return 0.0, 0.0, 0.0
    nf = float(n)
    f = (x - x0) * inv_dx
    if cyclic:
        f = f - math.floor(f / nf) * nf
        i0 = min(max(math.floor(f), 0.0), nf - 1.0)
        i1 = i0 + 1.0
        i1 = 0.0 if i1 == nf else i1
        return i0, i1, f - i0
    i0 = min(max(math.floor(f), 0.0), nf - 2.0)
    w = f - i0
    w = 0.0 if f <= 0.0 else w
    w = 1.0 if f >= nf - 1.0 else w
    return i0, i0 + 1.0, w



@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _load_cell(b, l, height, nlat, nlon):
    h00, h01, h10, h11, c00, c01, c10, c11, r00, r01, r10, r11 = _terrain_cell(
        height, int(b[F_CI * LANES + l]), int(b[F_CJ * LANES + l]), nlat, nlon)
    b[F_H00 * LANES + l] = h00
    b[F_H01 * LANES + l] = h01
    b[F_H10 * LANES + l] = h10
    b[F_H11 * LANES + l] = h11
    b[F_C00 * LANES + l] = c00
    b[F_C01 * LANES + l] = c01
    b[F_C10 * LANES + l] = c10
    b[F_C11 * LANES + l] = c11
    b[F_R00 * LANES + l] = r00
    b[F_R01 * LANES + l] = r01
    b[F_R10 * LANES + l] = r10
    b[F_R11 * LANES + l] = r11


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _locate_lane(b, l, lat0, inv_dlat, lon0, inv_dlon, nlat, nlon):
    """fi (clamped), ti, tj, ci, cj of lane l (floats)."""
    fi = (b[F_LAT * LANES + l] - lat0) * inv_dlat
    fi = min(max(fi, 0.0), nlat - 1.0)
    i0 = min(math.floor(fi), max(nlat - 2.0, 0.0))
    fj = (b[F_LON * LANES + l] - lon0) * inv_dlon
    jf = math.floor(fj)
    tj = fj - jf
    jf = jf + nlon if jf < 0.0 else (jf - nlon if jf >= nlon else jf)
    b[F_FI * LANES + l] = fi
    b[F_TI * LANES + l] = fi - i0
    b[F_TJ * LANES + l] = tj
    b[F_CI * LANES + l] = i0
    b[F_CJ * LANES + l] = jf


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _vtable(table, t, inv_tdt):
    x = t * inv_tdt
    k = min(int(x), table.shape[0] - 2)
    f = x - k
    return table[k] + f * (table[k + 1] - table[k])


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _clim_axes_block(b, cgeom, ny, nx, ns, nt):
    """Climate axes of every lane (vector); lanes with a fresh sample get their weights and
    keys; returns how many of them left their cell/time bin (F_NG = 1)."""
    nng = 0
    for l in range(LANES):
        ls = b[F_LS * LANES + l]
        ut = b[F_UT * LANES + l]
        s0, s1, ws = _vaxis(ls, cgeom[0], cgeom[1], ns, True)
        t0, t1, wt = _vaxis(ut, cgeom[2], cgeom[3], nt, True)
        y0, y1, wy = _vaxis(b[F_LAT * LANES + l], cgeom[4], cgeom[5], ny, False)
        x0, x1, wx = _vaxis(b[F_LON * LANES + l], cgeom[6], cgeom[7], nx, True)
        fr = b[F_FRESH * LANES + l] != 0.0
        ng = fr and (s0 != b[F_KS * LANES + l] or t0 != b[F_KT * LANES + l] or y0 != b[F_KY * LANES + l] or x0 != b[F_KX * LANES + l])
        if fr:
            b[F_KS * LANES + l] = s0
            b[F_KT * LANES + l] = t0
            b[F_KY * LANES + l] = y0
            b[F_KX * LANES + l] = x0
            b[F_S1 * LANES + l] = s1
            b[F_T1 * LANES + l] = t1
            b[F_Y1 * LANES + l] = y1
            b[F_X1 * LANES + l] = x1
            b[F_WS * LANES + l] = ws
            b[F_WT * LANES + l] = wt
            b[F_WY * LANES + l] = wy
            b[F_WX * LANES + l] = wx
        b[F_NG * LANES + l] = 1.0 if ng else 0.0
        nng += 1 if ng else 0
    return nng


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _clim_gather_lane(b, l, fields, n_ch):
    s0 = int(b[F_KS * LANES + l])
    s1 = int(b[F_S1 * LANES + l])
    t0 = int(b[F_KT * LANES + l])
    t1 = int(b[F_T1 * LANES + l])
    y0 = int(b[F_KY * LANES + l])
    y1 = int(b[F_Y1 * LANES + l])
    x0 = int(b[F_KX * LANES + l])
    x1 = int(b[F_X1 * LANES + l])
    for c in range(4):
        yc = y1 if c & 2 else y0
        xc = x1 if c & 1 else x0
        for ch in range(n_ch):
            b[F_CB * LANES + ((c * 4 + 0) * 5 + ch) * LANES + l] = fields[yc, xc, s0, t0, ch]
            b[F_CB * LANES + ((c * 4 + 1) * 5 + ch) * LANES + l] = fields[yc, xc, s0, t1, ch]
            b[F_CB * LANES + ((c * 4 + 2) * 5 + ch) * LANES + l] = fields[yc, xc, s1, t0, ch]
            b[F_CB * LANES + ((c * 4 + 3) * 5 + ch) * LANES + l] = fields[yc, xc, s1, t1, ch]


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _chan(b, ch, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3):
    a = 0.0
    a += wc0 * (w00 * b[F_CB * LANES + (0 * 5 + ch) * LANES + l] + w01 * b[F_CB * LANES + (1 * 5 + ch) * LANES + l]
                + w10 * b[F_CB * LANES + (2 * 5 + ch) * LANES + l] + w11 * b[F_CB * LANES + (3 * 5 + ch) * LANES + l])
    a += wc1 * (w00 * b[F_CB * LANES + (4 * 5 + ch) * LANES + l] + w01 * b[F_CB * LANES + (5 * 5 + ch) * LANES + l]
                + w10 * b[F_CB * LANES + (6 * 5 + ch) * LANES + l] + w11 * b[F_CB * LANES + (7 * 5 + ch) * LANES + l])
    a += wc2 * (w00 * b[F_CB * LANES + (8 * 5 + ch) * LANES + l] + w01 * b[F_CB * LANES + (9 * 5 + ch) * LANES + l]
                + w10 * b[F_CB * LANES + (10 * 5 + ch) * LANES + l] + w11 * b[F_CB * LANES + (11 * 5 + ch) * LANES + l])
    a += wc3 * (w00 * b[F_CB * LANES + (12 * 5 + ch) * LANES + l] + w01 * b[F_CB * LANES + (13 * 5 + ch) * LANES + l]
                + w10 * b[F_CB * LANES + (14 * 5 + ch) * LANES + l] + w11 * b[F_CB * LANES + (15 * 5 + ch) * LANES + l])
    return a


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _clim_combine_block(b, with_sd, fac, const_ground, inv_scale_height):
    for l in range(LANES):
        ws = b[F_WS * LANES + l]
        wt = b[F_WT * LANES + l]
        wy = b[F_WY * LANES + l]
        wx = b[F_WX * LANES + l]
        w00 = (1.0 - ws) * (1.0 - wt)
        w01 = (1.0 - ws) * wt
        w10 = ws * (1.0 - wt)
        w11 = ws * wt
        wc0 = (1.0 - wy) * (1.0 - wx)
        wc1 = (1.0 - wy) * wx
        wc2 = wy * (1.0 - wx)
        wc3 = wy * wx
        u = _chan(b, 0, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3)
        v = _chan(b, 1, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3)
        q = _chan(b, 2, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3)
        if with_sd:
            su = _chan(b, 3, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3)
            sv = _chan(b, 4, l, w00, w01, w10, w11, wc0, wc1, wc2, wc3)
        else:
            su = 0.0
            sv = 0.0
        if const_ground:
            h = 0.0
        else:
            ti = b[F_TI * LANES + l]
            tj = b[F_TJ * LANES + l]
            h = ((1.0 - ti) * (1.0 - tj) * b[F_H00 * LANES + l] + (1.0 - ti) * tj * b[F_H01 * LANES + l]
                 + ti * (1.0 - tj) * b[F_H10 * LANES + l] + ti * tj * b[F_H11 * LANES + l])
        rho = _vexp(q - h * inv_scale_height)
        if b[F_FRESH * LANES + l] != 0.0:
            b[F_WEM * LANES + l] = fac * u
            b[F_WNM * LANES + l] = fac * v
            b[F_LNR * LANES + l] = q
            b[F_SU * LANES + l] = fac * su
            b[F_SV * LANES + l] = fac * sv
            b[F_HR * LANES + l] = h
            b[F_RHOR * LANES + l] = rho


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _gust_block(b, rids, seed, af, bf, ad, bd):
    for l in range(LANES):
        r1 = math.sqrt(-2.0 * _vlog_unit(b[F_U1 * LANES + l]))
        c1, s1 = _vsincos_2pi(b[F_U2 * LANES + l])
        r2 = math.sqrt(-2.0 * _vlog_unit(b[F_U3 * LANES + l]))
        c2, s2 = _vsincos_2pi(b[F_U4 * LANES + l])
        n1 = r1 * c1
        n2 = r1 * s1
        n3 = r2 * c2
        n4 = r2 * s2
        st0 = b[F_GK * LANES + l] == 0.0
        xuf = n1 if st0 else af * b[F_XUF * LANES + l] + bf * n1
        xvf = n2 if st0 else af * b[F_XVF * LANES + l] + bf * n2
        xud = n3 if st0 else ad * b[F_XUD * LANES + l] + bd * n3
        xvd = n4 if st0 else ad * b[F_XVD * LANES + l] + bd * n4
        if b[F_GUST * LANES + l] != 0.0:
            b[F_XUF * LANES + l] = xuf
            b[F_XVF * LANES + l] = xvf
            b[F_XUD * LANES + l] = xud
            b[F_XVD * LANES + l] = xvd


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _wind_block(b, varied, gscale, cf, cd):
    for l in range(LANES):
        we = b[F_WEM * LANES + l]
        wn = b[F_WNM * LANES + l]
        if varied:
            we += gscale * b[F_SU * LANES + l] * (cf * b[F_XUF * LANES + l] + cd * b[F_XUD * LANES + l])
            wn += gscale * b[F_SV * LANES + l] * (cf * b[F_XVF * LANES + l] + cd * b[F_XVD * LANES + l])
        b[F_WE * LANES + l] = we
        b[F_WN * LANES + l] = wn


@nb.njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _propagate_blocks(state, rover_ids, step0, n_steps, dt, out_every, scheme,
                    k_area_over_m, g, mu, radius,
                    height, tgeom, fields, cgeom, inv_scale_height,
                    ls_tab, ut_tab, table_dt, gp, vp, climate_every,
                    out_lat, out_lon):
    n = state.shape[0]
    varied = vp[V_ON] != 0.0
    seed = np.int64(vp[V_SEED])
    every = max(np.int64(vp[V_EVERY]), 1)
    n_ch = 5 if varied else 3
    nlat = height.shape[0]
    nlon = height.shape[1]
    const_ground = tgeom[4] != 0.0
    inv_dlat = 1.0 / tgeom[1]
    inv_dlon = 1.0 / tgeom[3]
    kx = 1.0 / (tgeom[3] * DEG * radius)
    ky = 1.0 / (tgeom[1] * DEG * radius)
    deg_per_m = 360.0 / (2.0 * math.pi * radius)
    dpm_deg = deg_per_m * DEG
    af = vp[V_A_FAST]
    ad = vp[V_A_DAY]
    bf = math.sqrt(1.0 - af * af)
    bd = math.sqrt(1.0 - ad * ad)
    gscale = vp[V_SCALE]
    cf = math.sqrt(1.0 - vp[V_FRAC_DAY])
    cd = math.sqrt(vp[V_FRAC_DAY])
    a_, b_ = climate_every, out_every
    while b_:
        a_, b_ = b_, a_ % b_
    sync_every = climate_every // a_ * out_every
    # inverse east spacing factor of the polar rows (the grid holds no data closer to the pole)
    inv_ct_lo = 1.0 / max(math.cos((tgeom[0] + 0.0 * tgeom[1]) * DEG), COSLAT_FLOOR)
    inv_ct_hi = 1.0 / max(math.cos((tgeom[0] + (nlat - 1.0) * tgeom[1]) * DEG), COSLAT_FLOOR)
    fi_top = nlat - 1.0
    sae_c = tgeom[5]
    san_c = tgeom[6]
    cb_c = tgeom[7]
    a_fric_dt = g * mu * dt
    euler = scheme == EULER
    lat0g = tgeom[0]
    lon0g = tgeom[2]
    order = np.argsort(n_steps, kind="mergesort")
    inv_tdt = 1.0 / table_dt
    cny, cnx, cns, cnt = fields.shape[0], fields.shape[1], fields.shape[2], fields.shape[3]
    nblk = (n + LANES - 1) // LANES
    for bk in nb.prange(nblk):
        b = np.zeros(NF * LANES)
        lane_r = np.full(LANES, -1, dtype=np.int64)
        nst = np.zeros(LANES, dtype=np.int64)
        i0s = np.zeros(LANES, dtype=np.int64)
        nx_clim = np.zeros(LANES, dtype=np.int64)
        nx_gust = np.zeros(LANES, dtype=np.int64)
        nx_sync = np.zeros(LANES, dtype=np.int64)
        nx_out = np.zeros(LANES, dtype=np.int64)
        kcol = np.zeros(LANES, dtype=np.int64)
        rids = np.zeros(LANES, dtype=np.int64)
        big = np.int64(1) << 62
        max_n = 0
        for l in range(LANES):
            q = bk * LANES + l
            if q < n:
                r = order[q]
                lane_r[l] = r
                nst[l] = n_steps[r]
                max_n = max(max_n, n_steps[r])
                i0 = step0[r]
                i0s[l] = i0
                b[F_LAT * LANES + l] = state[r, S_LAT]
                b[F_LON * LANES + l] = state[r, S_LON]
                b[F_VE * LANES + l] = state[r, S_VE]
                b[F_VN * LANES + l] = state[r, S_VN]
                b[F_DIST * LANES + l] = state[r, S_DIST]
                b[F_MOV * LANES + l] = state[r, S_MOVING]
                b[F_VMAX * LANES + l] = state[r, S_VMAX]
                b[F_T * LANES + l] = state[r, S_TIME]
                rids[l] = rover_ids[r]
                b[F_XUF * LANES + l] = state[r, S_XU_F]
                b[F_XVF * LANES + l] = state[r, S_XV_F]
                b[F_XUD * LANES + l] = state[r, S_XU_D]
                b[F_XVD * LANES + l] = state[r, S_XV_D]
                if i0 == 0:
                    out_lat[r, 0] = b[F_LAT * LANES + l]
                    out_lon[r, 0] = b[F_LON * LANES + l]
                kcol[l] = i0 // out_every
                nx_out[l] = out_every - i0 % out_every  # record after step nx_out - 1
                nx_gust[l] = (every - i0 % every) % every if varied else big
                nx_clim[l] = 0
                nx_sync[l] = 0
                b[F_ACT * LANES + l] = 1.0 if n_steps[r] > 0 else 0.0
            else:
                nx_out[l] = big
                nx_gust[l] = big
                nx_clim[l] = 0
                nx_sync[l] = 0
                b[F_ACT * LANES + l] = 0.0
            b[F_RHOR * LANES + l] = 0.01
            b[F_KS * LANES + l] = -1.0
            _locate_lane(b, l, lat0g, inv_dlat, lon0g, inv_dlon, nlat, nlon)
            _load_cell(b, l, height, nlat, nlon)
        for l in range(LANES):
            if nst[l] == 0:
                nx_out[l] = big
                nx_gust[l] = big
        nx_pre = 0
        nx_post = 0
        for i in range(max_n):
            if i == nx_pre:  # ------------------------------------------------ pre-step events
                nx_pre = big
                any_fr = False
                any_gu = False
                for l in range(LANES):
                    if nx_sync[l] == i:
                        la = b[F_LAT * LANES + l]
                        b[F_COS * LANES + l] = math.cos(la * DEG)
                        b[F_SIN * LANES + l] = math.sin(la * DEG)
                        nx_sync[l] = i + sync_every - (i0s[l] + i) % sync_every
                    fr = nx_clim[l] == i
                    gu = nx_gust[l] == i
                    b[F_FRESH * LANES + l] = 1.0 if fr else 0.0
                    b[F_GUST * LANES + l] = 1.0 if gu else 0.0
                    if fr:
                        nx_clim[l] = i + climate_every
                        any_fr = True
                        t = b[F_T * LANES + l]
                        b[F_LS * LANES + l] = _vtable(ls_tab, t, inv_tdt)
                        b[F_UT * LANES + l] = _vtable(ut_tab, t, inv_tdt)
                    if gu:
                        gk = (i0s[l] + i) // every
                        b[F_GK * LANES + l] = gk
                        b[F_U1 * LANES + l] = counter_uniform(seed, rids[l], gk, 0)
                        b[F_U2 * LANES + l] = counter_uniform(seed, rids[l], gk, 1)
                        b[F_U3 * LANES + l] = counter_uniform(seed, rids[l], gk, 2)
                        b[F_U4 * LANES + l] = counter_uniform(seed, rids[l], gk, 3)
                        nx_gust[l] = i + every
                        any_gu = True
                    if nst[l] > i:
                        nx_pre = min(nx_pre, nx_sync[l], nx_clim[l], nx_gust[l])
                if any_fr:
                    if _clim_axes_block(b, cgeom, cny, cnx, cns, cnt) > 0:
                        for l in range(LANES):
                            if b[F_NG * LANES + l] != 0.0:
                                _clim_gather_lane(b, l, fields, n_ch)
                    _clim_combine_block(b, varied, cgeom[8], const_ground, inv_scale_height)
                if any_gu:
                    _gust_block(b, rids, seed, af, bf, ad, bd)
                if any_fr or any_gu:
                    _wind_block(b, varied, gscale, cf, cd)
            # ---------------------------------------------------------------- the vector step
            nflag = 0
            for l in range(LANES):
                lat = b[F_LAT * LANES + l]
                lon = b[F_LON * LANES + l]
                ve = b[F_VE * LANES + l]
                vn = b[F_VN * LANES + l]
                coslat = b[F_COS * LANES + l]
                sinlat = b[F_SIN * LANES + l]
                inv_c = 1.0 / max(coslat, COSLAT_FLOOR)
                if const_ground:
                    sae = sae_c
                    san = san_c
                    cb = cb_c
                    x = 0.0
                else:
                    fi = b[F_FI * LANES + l]
                    ti = b[F_TI * LANES + l]
                    tj = b[F_TJ * LANES + l]
                    inv_ct = inv_c if fi > 0.0 else inv_ct_lo
                    inv_ct = inv_ct if fi < fi_top else inv_ct_hi
                    w00 = (1.0 - ti) * (1.0 - tj)
                    w01 = (1.0 - ti) * tj
                    w10 = ti * (1.0 - tj)
                    w11 = ti * tj
                    h = w00 * b[F_H00 * LANES + l] + w01 * b[F_H01 * LANES + l] + w10 * b[F_H10 * LANES + l] + w11 * b[F_H11 * LANES + l]
                    dh_di = w00 * b[F_R00 * LANES + l] + w01 * b[F_R01 * LANES + l] + w10 * b[F_R10 * LANES + l] + w11 * b[F_R11 * LANES + l]
                    dh_dj = w00 * b[F_C00 * LANES + l] + w01 * b[F_C01 * LANES + l] + w10 * b[F_C10 * LANES + l] + w11 * b[F_C11 * LANES + l]
                    gx = dh_dj * kx * inv_ct
                    gy = dh_di * ky
                    ie = 1.0 / math.sqrt(1.0 + gx * gx)
                    inn = 1.0 / math.sqrt(1.0 + gy * gy)
                    sae = -gx * ie
                    san = -gy * inn
                    cb = ie * inn
                    x = (b[F_HR * LANES + l] - h) * inv_scale_height
                rho = b[F_RHOR * LANES + l] * (1.0 + x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (
                    1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0)))))))
                we = b[F_WE * LANES + l]
                wn = b[F_WN * LANES + l]
                a_e = g * sae
                a_n = g * san
                due = we - ve
                dun = wn - vn
                c = k_area_over_m * rho * math.sqrt(due * due + dun * dun)
                a_f = a_fric_dt * cb
                if euler:
                    v0e = ve + (c * due + a_e) * dt
                    v0n = vn + (c * dun + a_n) * dt
                    s0 = math.sqrt(v0e * v0e + v0n * v0n)
                    v1 = s0 - a_f
                    ok = v1 > 0.0
                    f = v1 / s0 if ok else 0.0
                    ve1 = v0e * f
                    vn1 = v0n * f
                    speed = v1 if ok else 0.0
                    de = ve1 * dt
                    dn = vn1 * dt
                    ds = speed * dt
                else:
                    cdt = c * dt
                    pe = ve + cdt * we + a_e * dt
                    pn = vn + cdt * wn + a_n * dt
                    sp = math.sqrt(pe * pe + pn * pn)
                    s1 = sp - a_f
                    ok = s1 > 0.0
                    f = s1 / (sp * (1.0 + cdt)) if ok else 0.0
                    ve1 = pe * f
                    vn1 = pn * f
                    speed = s1 / (1.0 + cdt) if ok else 0.0
                    de = 0.5 * (ve + ve1) * dt
                    dn = 0.5 * (vn + vn1) * dt
                    ds = math.sqrt(de * de + dn * dn)
                act = b[F_ACT * LANES + l] != 0.0
                good = speed < SPEED_DIVERGED_MS
                commit = act and good
                # position (pole crossing by reflection)
                lat_n = lat + dn * deg_per_m
                lon_n = lon + de * deg_per_m * inv_c
                over = lat_n > 90.0
                under = lat_n < -90.0
                pole = over or under
                lat_n = (180.0 - lat_n) if over else lat_n
                lat_n = (-180.0 - lat_n) if under else lat_n
                lon_n = lon_n + 180.0 if pole else lon_n
                ve2 = -ve1 if pole else ve1
                vn2 = -vn1 if pole else vn1
                lon_n = lon_n - 360.0 if lon_n >= 360.0 else lon_n
                lon_n = lon_n + 360.0 if lon_n < 0.0 else lon_n
                odd = not (0.0 <= lon_n < 360.0)
                d = dn * dpm_deg
                d2 = d * d
                cosd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
                sind = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
                c_n = coslat * cosd - sinlat * sind
                s_n = sinlat * cosd + coslat * sind
                # the cell of the new position
                fi = (lat_n - lat0g) * inv_dlat
                fi = min(max(fi, 0.0), fi_top)
                i0f = min(math.floor(fi), max(nlat - 2.0, 0.0))
                fj = (lon_n - lon0g) * inv_dlon
                jf = math.floor(fj)
                tj = fj - jf
                jf = jf + nlon if jf < 0.0 else jf
                jf = jf - nlon if jf >= nlon else jf
                newcell = (i0f != b[F_CI * LANES + l]) or (jf != b[F_CJ * LANES + l])
                flag = (0 if good else 1) + (2 if pole else 0) + (4 if odd else 0) + (8 if newcell else 0)
                flag = flag if commit else (flag & 1 if act else 0)
                nflag += flag
                if commit:
                    b[F_LAT * LANES + l] = lat_n
                    b[F_LON * LANES + l] = lon_n
                    b[F_VE * LANES + l] = ve2
                    b[F_VN * LANES + l] = vn2
                    b[F_COS * LANES + l] = c_n
                    b[F_SIN * LANES + l] = s_n
                    b[F_FI * LANES + l] = fi
                    b[F_TI * LANES + l] = fi - i0f
                    b[F_TJ * LANES + l] = tj
                    b[F_T * LANES + l] += dt
                    b[F_DIST * LANES + l] += ds
                    b[F_MOV * LANES + l] += dt if speed > 0.0 else 0.0
                    b[F_VMAX * LANES + l] = max(b[F_VMAX * LANES + l], speed)
                b[F_FLAG * LANES + l] = flag
            if nflag != 0:  # ------------------------------------------------- rare lane fix-ups
                for l in range(LANES):
                    fl = int(b[F_FLAG * LANES + l])
                    if fl == 0:
                        continue
                    if fl & 1:
                        b[F_VMAX * LANES + l] = math.inf
                        b[F_ACT * LANES + l] = 0.0
                        nst[l] = i  # its life ends here
                        continue
                    if fl & 4:
                        b[F_LON * LANES + l] = b[F_LON * LANES + l] % 360.0
                    if fl & 6:
                        la = b[F_LAT * LANES + l]
                        b[F_COS * LANES + l] = math.cos(la * DEG)
                        b[F_SIN * LANES + l] = math.sin(la * DEG)
                    if fl & 12:
                        ci = b[F_CI * LANES + l]
                        cj = b[F_CJ * LANES + l]
                        _locate_lane(b, l, lat0g, inv_dlat, lon0g, inv_dlon, nlat, nlon)
                        if b[F_CI * LANES + l] != ci or b[F_CJ * LANES + l] != cj:
                            _load_cell(b, l, height, nlat, nlon)
            # ---------------------------------------------------------------- outputs, ends
            if i + 1 < nx_post:
                continue
            nx_post = big
            for l in range(LANES):
                if nx_out[l] == i + 1 and nst[l] > i:
                    nx_out[l] += out_every
                    kcol[l] += 1
                    r = lane_r[l]
                    if kcol[l] < out_lat.shape[1]:
                        out_lat[r, kcol[l]] = b[F_LAT * LANES + l]
                        out_lon[r, kcol[l]] = b[F_LON * LANES + l]
                if nst[l] == i + 1:
                    b[F_ACT * LANES + l] = 0.0
                if nst[l] > i + 1:
                    nx_post = min(nx_post, nx_out[l], nst[l])
        for l in range(LANES):
            r = lane_r[l]
            if r < 0:
                continue
            state[r, S_LAT] = b[F_LAT * LANES + l]
            state[r, S_LON] = b[F_LON * LANES + l]
            state[r, S_VE] = b[F_VE * LANES + l]
            state[r, S_VN] = b[F_VN * LANES + l]
            state[r, S_DIST] = b[F_DIST * LANES + l]
            state[r, S_MOVING] = b[F_MOV * LANES + l]
            state[r, S_VMAX] = b[F_VMAX * LANES + l]
            state[r, S_TIME] = b[F_T * LANES + l]
            state[r, S_XU_F] = b[F_XUF * LANES + l]
            state[r, S_XV_F] = b[F_XVF * LANES + l]
            state[r, S_XU_D] = b[F_XUD * LANES + l]
            state[r, S_XV_D] = b[F_XVD * LANES + l]


@nb.njit(cache=True)
def propagate_swarm_from(state, rover_ids, step0, n_steps, dt, out_every, scheme,
                         k_area_over_m, g, mu, radius,
                         height, tgeom, fields, cgeom, inv_scale_height,
                         ls_tab, ut_tab, table_dt, gp, vp, climate_every,
                         out_lat, out_lon):
    """Advance every rover ``n_steps[r]`` steps of ``dt`` [s] from its ``state`` row, its first
    step being global step ``step0[r]``.

    Resumable: a rover's life may be cut into slices (successive calls, each continuing from
    the state the previous one left) with the same numbers bit for bit, provided every slice
    starts at a multiple of ``climate_every`` and of ``out_every`` steps (the held climate
    sample, the cos/sin of the latitude and the density carried from the last multiple of both,
    and the output countdown are not part of ``state``). The service slices long lives so the Python side can renew its lease and
    check deadlines between slices.

    state : (n, N_STATE) float64, updated in place (columns S_*): position [deg], velocity
        [m/s], distance [m], moving time [s], max speed [m/s], elapsed time [s], distance in the
        current local sol [m], propulsion energy [J], arrived flag, previous local time [h],
        wind-perturbation states (fast and day-to-day Ornstein-Uhlenbeck, unit variance),
        first arrival time at the target [s] (-1: never), time braked [s].
    rover_ids : (n,) global rover indices (key of the counter-based random streams).
    gp, vp : guidance and variability parameter vectors (layouts G_* and V_*).
    climate_every : the climate (wind, density, SD) is sampled every this many steps and held
        in between (the grids resolve hours and ~100 km; a rover moves metres per step).
    out_lat, out_lon : (n, n_out) float32, trajectory every ``out_every`` steps; column k
        holds the position at t = k out_every dt. Columns past a rover's life are untouched.
    """
    if gp[G_ACTIVE] != 0.0:
        _propagate_rovers(state, rover_ids, step0, n_steps, dt, out_every, scheme, k_area_over_m, g, mu, radius,
                          height, tgeom, fields, cgeom, inv_scale_height, ls_tab, ut_tab, table_dt, gp, vp,
                          climate_every, out_lat, out_lon)
    else:
        _propagate_blocks(state, rover_ids, step0, n_steps, dt, out_every, scheme, k_area_over_m, g, mu, radius,
                          height, tgeom, fields, cgeom, inv_scale_height, ls_tab, ut_tab, table_dt, gp, vp,
                          climate_every, out_lat, out_lon)


@nb.njit(cache=True, parallel=True, fastmath=FASTMATH)
def climate_field_many(values, cgeom, ls, ut, lat, lon):
    """A climate field (n_lat, n_lon, n_season, n_ut) float32, place-major, sampled at many
    points with exactly the kernel's axes and weights (see :func:`climate_sample`)."""
    ny, nx, ns, nt = values.shape[0], values.shape[1], values.shape[2], values.shape[3]
    out = np.empty(ls.shape[0])
    for k in nb.prange(ls.shape[0]):
        s0, s1, ws = _axis(ls[k], cgeom[0], cgeom[1], ns, True)
        t0, t1, wt = _axis(ut[k], cgeom[2], cgeom[3], nt, True)
        y0, y1, wy = _axis(lat[k], cgeom[4], cgeom[5], ny, False)
        x0, x1, wx = _axis(lon[k], cgeom[6], cgeom[7], nx, True)
        acc = 0.0
        for c in range(4):
            yc = y1 if c & 2 else y0
            xc = x1 if c & 1 else x0
            wc = (wy if c & 2 else 1.0 - wy) * (wx if c & 1 else 1.0 - wx)
            acc += wc * ((1.0 - ws) * ((1.0 - wt) * values[yc, xc, s0, t0] + wt * values[yc, xc, s0, t1])
                         + ws * ((1.0 - wt) * values[yc, xc, s1, t0] + wt * values[yc, xc, s1, t1]))
        out[k] = acc
    return out


@nb.njit(cache=True, parallel=True, fastmath=FASTMATH)
def climate_sample_many(ls, ut, lat, lon, fields, cgeom, with_sd):
    """Vectorised :func:`climate_sample` over 1-D arrays: (5, n) of (u, v, ln rho0, su, sv)."""
    n = ls.shape[0]
    out = np.empty((5, n))
    for k in nb.prange(n):
        out[0, k], out[1, k], out[2, k], out[3, k], out[4, k] = climate_sample(
            ls[k], ut[k], lat[k], lon[k], fields, cgeom, with_sd)
    return out


@nb.njit(cache=True, parallel=True)
def wind_draws(we, wn, su, sv, scale, seed, n_draws):
    """Draws of the semi-stochastic wind at n places: (2, n, n_draws) of we + scale su z_e,
    wn + scale sv z_n, with z the stationary unit normals of the kernel's perturbation model
    (point k, draw j from the counter-based stream (seed, k, j))."""
    n = we.shape[0]
    out = np.empty((2, n, n_draws))
    for k in nb.prange(n):
        for j in range(n_draws):
            z1, z2 = counter_normal_pair(seed, k, j, 0)
            out[0, k, j] = we[k] + scale * su[k] * z1
            out[1, k, j] = wn[k] + scale * sv[k] * z2
    return out
