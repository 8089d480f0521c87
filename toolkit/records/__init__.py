"""Records: what a run leaves behind, whoever produced it.

A :class:`Record` holds a run's signals and its typed metadata (:class:`RunMeta`);
:mod:`toolkit.records.metrics` reads the figures of merit from it, and
:mod:`toolkit.records.compare` how far two records of one team are apart. Nothing here
knows how the record was made: the simulator (:mod:`toolkit.sim`) writes one, and
figures, replays, reports and sweeps read it, so a record from another machine
works everywhere.
"""

from toolkit.records.compare import Comparison, compare_records, format_comparison
from toolkit.records.meta import PER_JOINT, Fault, FaultKind, RobotEntry, RunMeta, Status
from toolkit.records.metrics import Metrics, compute_metrics, format_metrics
from toolkit.records.record import Record

__all__ = [
    "PER_JOINT",
    "Comparison",
    "Fault",
    "FaultKind",
    "Metrics",
    "Record",
    "RobotEntry",
    "RunMeta",
    "Status",
    "compare_records",
    "compute_metrics",
    "format_comparison",
    "format_metrics",
]
