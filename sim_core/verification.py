"""The paper's verification tests 1-5 (Section 3.1) with analytic and independent references.

Each case prescribes wind, density and slope as functions of time and is integrated with
:func:`sim_core.kernel.integrate_prescribed` (the swarm kernel's own step). References:

* test 1 (coast-down, no wind): closed form of dv/dt = -c v^2 - g mu,
  v(t) = q tan(atan(v0/q) - c q t), q = sqrt(g mu / c), c = rho A c_D / (2 m);
* test 2 (constant wind from rest): with u = v_W - v, du/dt = -c u^2 + g mu, so
  u(t) = q coth(c q t + acoth(v_W/q)) and v -> v_W - sqrt(2 m g mu / (rho A c_D));
* test 3 (slope pulse, no wind force): v grows at g (sin a - mu cos a) while the slope lasts,
  then falls at g mu; v_max = g (sin a - mu cos a) T_slope;
* tests 4-5 (wind and slope pulses; 5: parallel, antiparallel, orthogonal): the continuous ODE
  solved piecewise by SciPy's DOP853 at rtol 1e-12 with the static-friction logic handled
  by events (an algorithm independent of the kernel). Test 4 is also piecewise closed form.

Forcing is sampled at the step start t_i = i dt (the paper holds forces constant over a
step), so pulse edges that fall between steps cost O(dt) for any integrator.

Error norms: ``max`` = max_i |v_num(t_i) - v_ref(t_i)| (first order for Euler); ``paper_l2`` =
the Euclidean norm over all steps that the paper's Table 3 reports, which grows like
sqrt(N) and so shows order 1/2 for a first-order method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .kernel.single import integrate_prescribed
from .params import Planet, RoverDesign

__all__ = ["Case", "CASES", "reference_velocity", "convergence", "fitted_order", "format_table", "verdict",
           "run_verification", "ORDER_MIN", "ERROR_PER_STEP_MAX"]

RHO_TEST = 0.0070872  # [kg/m^3], paper Tables 2, 4, 5, 7, 8


def _pulse(t, windows):
    t = np.asarray(t, dtype=float)
    on = np.zeros(t.shape, dtype=bool)
    for a, b in windows:
        on |= (t > a) & (t < b)
    return on


@dataclass(frozen=True)
class Case:
    """One verification case; forcings are vectorised functions of time [s]."""

    name: str
    duration_s: float
    paper_dt_s: float
    wind_east: Callable = lambda t: np.zeros_like(t)
    wind_north: Callable = lambda t: np.zeros_like(t)
    slope_east: Callable = lambda t: np.zeros_like(t)
    slope_north: Callable = lambda t: np.zeros_like(t)
    density: float = RHO_TEST
    v0_east: float = 0.0
    breakpoints: tuple[float, ...] = ()
    metric: str = "max"  # or "vmax" (test 3)
    rover: RoverDesign = field(default_factory=RoverDesign)
    planet: Planet = field(default_factory=Planet)

    def run(self, dt_s: float, integrator: str):
        n = int(round(self.duration_s / dt_s))
        return integrate_prescribed(
            dt_s=dt_s, n_steps=n, wind_east_ms=self.wind_east, wind_north_ms=self.wind_north,
            density_kgm3=self.density, slope_east_rad=self.slope_east, slope_north_rad=self.slope_north,
            v0_east_ms=self.v0_east, rover=self.rover, planet=self.planet, integrator=integrator)


T3_SLOPE_END = 40.0 / 3.0  # [s]; not a multiple of the test steps, so the edge costs O(dt)

CASES: dict[str, Case] = {
    "test1": Case("test1: no wind, flat, v0 = 10 m/s", 40.0, 0.1, v0_east=10.0),
    "test2": Case("test2: constant 10 m/s wind from rest", 500.0, 0.1, wind_east=lambda t: np.full_like(t, 10.0)),
    "test3": Case("test3: 0.2 rad slope pulse, no wind force", 50.0, 0.1, density=0.0,
                  slope_east=lambda t: np.where(np.asarray(t) < T3_SLOPE_END, 0.2, 0.0),
                  breakpoints=(T3_SLOPE_END,), metric="vmax"),
    "test4": Case("test4: 10 m/s wind pulses (10,30), (60,80)", 100.0, 1.0,
                  wind_east=lambda t: 10.0 * _pulse(t, [(10, 30), (60, 80)]), breakpoints=(10, 30, 60, 80)),
    "test5": Case("test5: 0.1 rad slope (east) pulses with wind parallel, antiparallel, orthogonal", 100.0, 1.0,
                  wind_east=lambda t: 10.0 * _pulse(t, [(3, 13)]) - 10.0 * _pulse(t, [(50, 60)]),
                  wind_north=lambda t: 10.0 * _pulse(t, [(70, 80)]),
                  slope_east=lambda t: 0.1 * _pulse(t, [(3, 13), (50, 60), (70, 80)]),
                  breakpoints=(3, 13, 50, 60, 70, 80)),
}


def _coefs(case: Case) -> tuple[float, float]:
    r = case.rover
    c = 0.5 * case.density * r.area_m2 * r.drag_coefficient / r.mass_kg
    return c, case.planet.gravity_ms2 * r.rolling_friction


def coast_down(t, v0: float, c: float, a: float) -> np.ndarray:
    """Test 1 closed form: speed [m/s] under quadratic drag rate c [1/m] and friction a [m/s^2]."""
    t = np.asarray(t, dtype=float)
    q = math.sqrt(a / c)
    t_stop = math.atan(v0 / q) / (c * q)
    return np.where(t < t_stop, q * np.tan(math.atan(v0 / q) - c * q * np.minimum(t, t_stop)), 0.0)


def spin_up(t, w: float, c: float, a: float) -> np.ndarray:
    """Test 2 closed form: speed [m/s] from rest in constant wind w [m/s] (needs c w^2 > a)."""
    t = np.asarray(t, dtype=float)
    q = math.sqrt(a / c)
    return w - q / np.tanh(c * q * t + math.atanh(q / w))


def _ode_reference(case: Case, t_eval: np.ndarray) -> np.ndarray:
    """Continuous-time solution (east, north velocity) by DOP853 with static-friction events."""
    c, _ = _coefs(case)
    g = case.planet.gravity_ms2
    mu = case.rover.rolling_friction
    edges = sorted({0.0, *case.breakpoints, case.duration_s})
    v = np.array([case.v0_east, 0.0])
    out = np.zeros((t_eval.size, 2))
    tiny = 1e-9

    def forcing(t):
        tm = np.array([t])
        return (case.wind_east(tm)[0], case.wind_north(tm)[0], case.slope_east(tm)[0], case.slope_north(tm)[0])

    for a, b in zip(edges[:-1], edges[1:]):
        we, wn, ae, an = forcing(0.5 * (a + b))
        af = g * mu * math.cos(ae) * math.cos(an)
        drive = lambda vv: (c * math.hypot(we - vv[0], wn - vv[1]) * np.array([we - vv[0], wn - vv[1]])  # noqa: E731
                            + g * np.array([math.sin(ae), math.sin(an)]))
        t = a
        while t < b - 1e-12:
            mask = (t_eval >= t) & (t_eval <= b)
            if np.hypot(*v) < tiny:
                f0 = drive(np.zeros(2))
                if np.hypot(*f0) <= af:  # static friction holds
                    out[mask] = 0.0
                    break
                direction = f0 / np.hypot(*f0)
            else:
                direction = None

            def rhs(_t, vv, direction=direction):
                s = math.hypot(vv[0], vv[1])
                if s > tiny:
                    d = vv / s
                elif direction is not None:
                    d = direction
                else:  # a trial stage past the stop event (scipy >= 1.17 probes there): no sliding direction
                    d = np.zeros(2)
                return drive(vv) - af * d

            def stop(_t, vv):
                return math.hypot(vv[0], vv[1]) - 1e-7
            stop.terminal = True
            stop.direction = -1
            v_start = v if direction is None else direction * 2e-7
            sol = solve_ivp(rhs, (t, b), v_start, method="DOP853", rtol=1e-12, atol=1e-13,
                            t_eval=t_eval[mask], events=stop, dense_output=True)
            out[mask][: sol.y.shape[1]] = sol.y.T
            idx = np.flatnonzero(mask)[: sol.y.shape[1]]
            out[idx] = sol.y.T
            if sol.status == 1:  # stopped: hold at rest from the event on
                t = float(sol.t_events[0][0])
                v = np.zeros(2)
                out[(t_eval > t) & (t_eval <= b)] = 0.0
                continue
            v = sol.y[:, -1] if sol.y.shape[1] and abs(sol.t[-1] - b) < 1e-12 else sol.sol(b)
            t = b
    return out


def reference_velocity(case: Case, t: np.ndarray) -> np.ndarray:
    """Reference (east, north) velocity [m/s] at times t [s], for comparison at step times.

    The forcing of a step is its value at the step start, so the reference for step-time
    comparisons is the continuous solution of that same piecewise-constant forcing."""
    c, a = _coefs(case)
    t = np.asarray(t, dtype=float)
    if case is CASES["test1"] or case.name.startswith("test1"):
        return np.stack([coast_down(t, case.v0_east, c, a), np.zeros_like(t)], axis=1)
    if case.name.startswith("test2"):
        return np.stack([spin_up(t, 10.0, c, a), np.zeros_like(t)], axis=1)
    if case.name.startswith("test4"):
        return np.stack([_test4_closed_form(t, c, a), np.zeros_like(t)], axis=1)
    return _ode_reference(case, t)


def _test4_closed_form(t: np.ndarray, c: float, a: float) -> np.ndarray:
    """Piecewise closed form of test 4: spin-up during each pulse, coast-down after it."""
    v = np.zeros_like(t)
    for start, end in ((10.0, 30.0), (60.0, 80.0)):
        on = (t > start) & (t <= end)
        v[on] = spin_up(t[on] - start, 10.0, c, a)
        v_end = float(spin_up(end - start, 10.0, c, a))
        after = (t > end) & (t <= end + 30.0)
        v[after] = coast_down(t[after] - end, v_end, c, a)
    return v


def _error(case: Case, res) -> tuple[float, float]:
    if case.metric == "vmax":
        g, mu = case.planet.gravity_ms2, case.rover.rolling_friction
        vmax = g * (math.sin(0.2) - mu * math.cos(0.2)) * T3_SLOPE_END
        e = abs(res.speed_ms.max() - vmax)
        return e, e
    ref = reference_velocity(case, res.time_s)
    d = np.hypot(res.velocity_east_ms - ref[:, 0], res.velocity_north_ms - ref[:, 1])
    return float(d.max()), float(np.sqrt(np.sum(d**2)))


def convergence(case: Case, integrator: str, dts=(1.0, 0.1, 0.01, 0.001)) -> list[dict]:
    """Rows of (dt_s, n_steps, err_max, err_paper_l2) for the given step sizes."""
    rows = []
    for dt in dts:
        res = case.run(dt, integrator)
        e_max, e_l2 = _error(case, res)
        rows.append({"dt_s": dt, "n_steps": int(round(case.duration_s / dt)), "err_max": e_max, "err_paper_l2": e_l2})
    return rows


def fitted_order(rows: list[dict], key: str = "err_max") -> float:
    """Least-squares slope of log(error) against log(dt)."""
    x = np.log([r["dt_s"] for r in rows])
    y = np.log([max(r[key], 1e-300) for r in rows])
    return float(np.polyfit(x, y, 1)[0])


def format_table(case: Case, integrator: str, rows: list[dict]) -> str:
    lines = [f"{case.name}  [{integrator}]", f"{'dt [s]':>10} {'N':>8} {'max|dv| [m/s]':>15} {'paper l2 [m/s]':>15}"]
    for r in rows:
        lines.append(f"{r['dt_s']:>10g} {r['n_steps']:>8d} {r['err_max']:>15.4e} {r['err_paper_l2']:>15.4e}")
    if len(rows) >= 2:
        lines.append(f"fitted order: max-norm {fitted_order(rows):.2f}, paper l2 {fitted_order(rows, 'err_paper_l2'):.2f}")
    return "\n".join(lines)


#: both integrators are at least first order: a fitted max-norm order below this fails [-]
ORDER_MIN = 0.9
#: error constant bound: max|dv| <= ERROR_PER_STEP_MAX * dt at every step size [m/s per s];
#: the largest seen is 0.64 (test 5); a wrong force term does not shrink with dt and fails
ERROR_PER_STEP_MAX = 1.0


def verdict(rows: list[dict]) -> tuple[bool, str]:
    """PASS/FAIL of one convergence table and why: every error within
    :data:`ERROR_PER_STEP_MAX` x dt and, with two or more steps, a fitted order >= :data:`ORDER_MIN`."""
    worst = max(rows, key=lambda r: r["err_max"] / r["dt_s"])
    if not all(math.isfinite(r["err_max"]) for r in rows):
        return False, "non-finite error"
    if worst["err_max"] > ERROR_PER_STEP_MAX * worst["dt_s"]:
        return False, (f"error {worst['err_max']:.3g} m/s at dt = {worst['dt_s']:g} s exceeds "
                       f"{ERROR_PER_STEP_MAX:g} x dt")
    if len(rows) >= 2:
        order = fitted_order(rows)
        if order < ORDER_MIN:
            return False, f"fitted order {order:.2f} < {ORDER_MIN:g}"
        return True, f"order {order:.2f}, errors <= {worst['err_max'] / worst['dt_s']:.2g} x dt"
    return True, f"error {worst['err_max']:.3g} m/s <= {ERROR_PER_STEP_MAX:g} x dt (one step size: no order fitted)"


def run_verification(integrators=("euler", "semi_implicit"), dts=(1.0, 0.1, 0.01, 0.001), echo=print) -> dict:
    """Print the tables of paper Tables 3/6 style for all cases, then a PASS/FAIL line per case.

    Returns {(case key, integrator): {"order", "passed", "reason", "rows"}}."""
    out = {}
    for key, case in CASES.items():
        for integ in integrators:
            rows = convergence(case, integ, dts)
            echo(format_table(case, integ, rows))
            echo("")
            passed, reason = verdict(rows)
            out[(key, integ)] = {"order": fitted_order(rows) if len(rows) >= 2 else float("nan"),
                                 "passed": passed, "reason": reason, "rows": rows}
    echo("verdict:")
    for (key, integ), v in out.items():
        echo(f"  {'PASS' if v['passed'] else 'FAIL'}  {key:6s} {integ:14s} {v['reason']}")
    return out
