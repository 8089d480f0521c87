"""Visualisation: paper-style figures, comparisons, quick looks and 3-D replays of recorded runs.

Everything here is drawn from a :class:`~toolkit.records.record.Record` alone.
The names below are re-exported lazily, so importing :mod:`toolkit.viz` (or one
of its modules) loads neither matplotlib nor meshcat:

* :func:`plot_signal` (:mod:`toolkit.viz.quicklook`): a quick look at any signal;
* :func:`write_figures`, :data:`FIGURES` (:mod:`toolkit.viz.figures`): the figures of one run;
* :func:`write_comparison` (:mod:`toolkit.viz.compare`): one figure comparing runs;
* :data:`FORMATS` (:mod:`toolkit.viz.plotting`): the file formats of figures;
* :func:`check_meshes`, :class:`MeshPathError` (:mod:`toolkit.viz.meshes`): a URDF's
  meshes, resolved safely;
* :class:`RealTimePacer` (:mod:`toolkit.viz.pacing`): pacing a live view.

The replay lives in :mod:`toolkit.viz.replay` (it needs meshcat).
"""

from __future__ import annotations

from toolkit.lazy import lazy_exports

_EXPORTS = {
    "FIGURES": "toolkit.viz.figures",
    "FORMATS": "toolkit.viz.plotting",
    "MeshPathError": "toolkit.viz.meshes",
    "RealTimePacer": "toolkit.viz.pacing",
    "check_meshes": "toolkit.viz.meshes",
    "plot_signal": "toolkit.viz.quicklook",
    "write_comparison": "toolkit.viz.compare",
    "write_figures": "toolkit.viz.figures",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
