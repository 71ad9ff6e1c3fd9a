# name                 : Optimize Swarm Design
# script-type          : Python
# description          : Search the selected element's design space (SwarmSim.OptimizationSetup, default: maximize distance_km_avg under SwarmSim.Thresholds over radius and mass) on the Tumbleweed service and write SwarmSim.Optimization and the front CSV
# popup                : enableFor(org.polarsys.capella.core.data.cs.Component)
'''
Python4Capella button: an optimisation study of the selected element's design.

Select a system, component or actor (System Analysis, Logical or Physical Architecture) and choose
"Optimize Swarm Design". The same study as `tumbleweed capella optimize MODEL.aird --component NAME`:

  1. reads SwarmSim.Design / SwarmSim.Mission / SwarmSim.Thresholds as "Run Swarm Simulation" does, and
     the options from the element's optional SwarmSim.OptimizationSetup group (String PVs maximize,
     minimize, constraints, factors -- several separated by ';' -- and algorithm; Integer PVs
     budget_cases, seed, reevaluate_rovers; Boolean use_thresholds, apply_design). Without it: maximize
     distance_km_avg, the thresholds as constraints, radius_m and mass_kg from 1/1.5 to 1.5 times the
     design's values, 30 evaluations;
  2. checks everything (all problems in one message) and that the model files can be written;
  3. runs the study on the service (POST /v1/studies; no transaction open while it computes), or in
     Capella's own Python when TUMBLEWEED_OPTIMIZE_LOCAL=1 and sim_core is installed there;
  4. writes the element's own SwarmSim.Optimization (recommended values, results with intervals, why,
     study id, front CSV name, provenance) -- and, with apply_design = true, the recommended values into
     SwarmSim.Design -- in ONE write transaction, writes the front CSV beside the model and saves.

Set-up: as for "Run Swarm Simulation" (capella_bridge importable, TUMBLEWEED_URL, TUMBLEWEED_API_KEY).
'''

include('workspace://Python4Capella/simplified_api/capella.py')
if False:
    from simplified_api.capella import *

import os
import sys

try:
    from capella_bridge import p4c_button
except ImportError:
    _path = os.environ.get('TUMBLEWEED_BRIDGE_PATH')
    if not _path:
        raise ImportError('capella_bridge is not importable: pip install --no-deps -e <repository> into the '
                          'Python4Capella interpreter, or set TUMBLEWEED_BRIDGE_PATH to the repository folder')
    sys.path.insert(0, _path)
    from capella_bridge import p4c_button

p4c_button.optimize(globals())
