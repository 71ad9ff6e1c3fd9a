"""Kernel speed-up regression (issue 24 item 2): Table-10 statistics of fixed small runs stay within
0.5 % of the numbers of the pre-change kernel.

REFERENCE was produced by the kernel at commit ba50fc1 (before the cached climate corners, the
hoisted reciprocal constants, the carried cos/sin of the latitude and density, the gust countdown)
with this file's CASES; ``bench/kernel.py --compare ba50fc1`` runs both trees side by side on the Table-9 swarm and
prints the largest relative difference of the statistics independently. The new kernel's
arithmetic differs from the old one by rounding only (~1e-15 relative), so the tolerance has room
for a compiler or libm change, not for a physics change.
"""

from __future__ import annotations

import pytest

from sim_core import from_dict
from sim_core.metrics.stats import swarm_statistics
from sim_core.montecarlo import simulate

REL = 5e-3  # the 0.5 %

CASES = {
    "default": {"mission": {"n_rovers": 12, "lifetime": {"mean_sols": 3}}, "seed": 2024},
    "euler-dt1": {"mission": {"n_rovers": 6, "lifetime": {"mean_sols": 0.5}}, "seed": 5,
                  "numerics": {"dt_s": 1.0, "integrator": "euler"}},
    "guided-variable": {"mission": {"n_rovers": 6, "duration_sols": 2}, "seed": 11,
                        "numerics": {"dt_s": 15.0, "output_interval_s": 450.0, "climate_refresh_s": 300.0},
                        "guidance": {"stop_at_night": True, "daily_distance_cap_km": 5.0, "target_lat_deg": 20.0,
                                     "target_lon_deg": 300.0, "steer_fraction": 0.3, "thrust_n": 0.5,
                                     "stop_within_km": 50.0},
                        "environment": {"variability": {"enabled": True, "wind_scale": 0.5, "update_interval_s": 60.0}}},
}

REFERENCE = {
    "default": {
        "distance_km": {
            "avg": 108.88334054693138,
            "max": 354.69285620022697,
            "min": 0.0,
            "std": 129.14729228863
        },
        "lifetime_sols": {
            "avg": 2.999935427486626,
            "max": 2.9999354274866254,
            "min": 2.9999354274866254,
            "std": 4.638360521155014e-16
        },
        "mean_speed_elapsed_ms": {
            "avg": 0.40884402428255995,
            "max": 1.331829589216833,
            "min": 0.0,
            "std": 0.4849327586686318
        },
        "mean_speed_moving_ms": {
            "avg": 1.113817694905664,
            "max": 2.3566792616479204,
            "min": 0.0,
            "std": 0.8116706448097748
        },
        "max_speed_ms": {
            "avg": 4.371120111097571,
            "max": 12.38351794830747,
            "min": 0.0,
            "std": 3.8716679755112056
        }
    },
    "euler-dt1": {
        "distance_km": {
            "avg": 7.7105820731077435,
            "max": 31.832125427860223,
            "min": 0.0,
            "std": 12.452582938255143
        },
        "lifetime_sols": {
            "avg": 0.5000042571165376,
            "max": 0.5000042571165377,
            "min": 0.5000042571165377,
            "std": 1.2161883888976234e-16
        },
        "mean_speed_elapsed_ms": {
            "avg": 0.17370870670243632,
            "max": 0.7171335817757102,
            "min": 0.0,
            "std": 0.2805394011502015
        },
        "mean_speed_moving_ms": {
            "avg": 0.47545502586704663,
            "max": 1.2634302610780006,
            "min": 0.0,
            "std": 0.5032572003363294
        },
        "max_speed_ms": {
            "avg": 1.154329916754321,
            "max": 2.727390865500399,
            "min": 0.0,
            "std": 1.281019659762699
        }
    },
    "guided-variable": {
        "distance_km": {
            "avg": 1.9257304913674613,
            "max": 10.16863739636073,
            "min": 0.0,
            "std": 4.072520239205014
        },
        "lifetime_sols": {
            "avg": 2.0000508216708766,
            "max": 2.0000508216708766,
            "min": 2.0000508216708766,
            "std": 0.0
        },
        "mean_speed_elapsed_ms": {
            "avg": 0.010845825188631475,
            "max": 0.05727035226471082,
            "min": 0.0,
            "std": 0.022936668858691747
        },
        "mean_speed_moving_ms": {
            "avg": 0.1829500876141155,
            "max": 0.691744040568757,
            "min": 0.0,
            "std": 0.2808326533256113
        },
        "max_speed_ms": {
            "avg": 0.6376821213135092,
            "max": 2.587141659160239,
            "min": 0.0,
            "std": 1.0395639004825834
        }
    }
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_table10_statistics_match_the_pre_change_kernel(name):
    st = swarm_statistics(simulate(from_dict(CASES[name])))
    for quantity, ref in REFERENCE[name].items():
        for agg, value in ref.items():
            # abs: std of equal lifetimes is rounding noise (~1e-16), zero distances stay zero
            assert st[quantity][agg] == pytest.approx(value, rel=REL, abs=1e-9), (quantity, agg)
