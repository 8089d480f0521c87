"""elteam: distributed adaptive control of robot-arm teams on Pinocchio and URDF.

The public API is re-exported here lazily, so that importing a controller-side
module (``toolkit.control.*``) never pulls in the plant side or Pinocchio.

Example:
    >>> import toolkit
    >>> scenario = toolkit.load_scenario().with_run(law="algorithm2")  # the paper's
    >>> loop = toolkit.assemble(scenario)    # checked and built once (reusable)
    >>> record = toolkit.simulate(loop)      # toolkit.run_once(scenario) does both
    >>> print(toolkit.format_metrics([toolkit.compute_metrics(record)]))
"""

from __future__ import annotations

from toolkit.files import use_private_numba_cache
from toolkit.lazy import lazy_exports

use_private_numba_cache()  # before any kernel is decorated: numba's cache under XDG_CACHE_HOME

__version__ = "0.1.0"

_EXPORTS = {
    "ToolkitError": "toolkit.errors",
    "ScenarioError": "toolkit.errors",
    "SimulationFault": "toolkit.errors",
    "Scenario": "toolkit.scenario",
    "load_scenario": "toolkit.scenario",
    "parse_scenario": "toolkit.scenario",
    "simulate": "toolkit.sim.loop",
    "run_once": "toolkit.sim.loop",
    "assemble": "toolkit.sim.assemble",
    "build": "toolkit.sim.loop",
    "AutoGains": "toolkit.sim.tuning",
    "auto_gains": "toolkit.sim.tuning",
    "new_scenario": "toolkit.sim.generate",
    "Record": "toolkit.records.record",
    "RunMeta": "toolkit.records.meta",
    "Fault": "toolkit.records.meta",
    "Metrics": "toolkit.records.metrics",
    "compute_metrics": "toolkit.records.metrics",
    "format_metrics": "toolkit.records.metrics",
    "run_scenario": "toolkit.run",
    "RunOptions": "toolkit.run",
    "plot_signal": "toolkit.viz.quicklook",
    "load_robot": "toolkit.plant.robot",
    "resolve_robot": "toolkit.plant.sources",
    "RobotOverrides": "toolkit.plant.adapt",
    "load_sweep": "toolkit.sweep",
    "run_sweep": "toolkit.sweep",
    "TeamPlant": "toolkit.plant.team",
    "validate_robot": "toolkit.plant.validate",
    "Law": "toolkit.control.laws",
    "LawGains": "toolkit.control.laws",
    "register_law": "toolkit.control.laws",
    "load_plugin": "toolkit.control.laws",
    "get_law": "toolkit.control.laws",
    "available_laws": "toolkit.control.laws",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
