"""Records: what a run leaves behind, whoever produced it.

A :class:`Record` holds a run's signals and its typed metadata (:class:`RunMeta`);
:mod:`toolkit.records.metrics` reads the figures of merit from it, and
:mod:`toolkit.records.compare` how far two records of one team are apart. Nothing here
knows how the record was made: the simulator (:mod:`toolkit.sim`) writes one, and
figures, replays, reports and sweeps read it, so a record from another machine
works everywhere.

The names are imported on first use, so that reading a record (a figure helper
loading one) does not import the metrics' scenario windows, and through them the
scenario package and the compiled laws.
"""

from toolkit.lazy import lazy_exports

_EXPORTS = {
    "PER_JOINT": "toolkit.records.meta",
    "Comparison": "toolkit.records.compare",
    "Fault": "toolkit.records.meta",
    "FaultKind": "toolkit.records.meta",
    "Metrics": "toolkit.records.metrics",
    "Record": "toolkit.records.record",
    "RobotEntry": "toolkit.records.meta",
    "RunMeta": "toolkit.records.meta",
    "Status": "toolkit.records.meta",
    "compare_records": "toolkit.records.compare",
    "compute_metrics": "toolkit.records.metrics",
    "format_comparison": "toolkit.records.compare",
    "format_metrics": "toolkit.records.metrics",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
