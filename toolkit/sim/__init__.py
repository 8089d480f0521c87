"""Simulation: a scenario's closed loop assembled once, then stepped with RK4 into a record.

:func:`toolkit.sim.assemble.assemble` turns a scenario into a
:class:`~toolkit.sim.assemble.ClosedLoop`; :func:`~toolkit.sim.loop.simulate` steps it
with the first driver of :data:`~toolkit.sim.loop.DRIVERS` that supports it (the
native block, the sampled-data loop, the Python ``aba`` loop) and returns the
:class:`~toolkit.records.record.Record`; :func:`~toolkit.sim.loop.run_once` does both.
Nothing here prints: what a caller should say is in the record's metadata.

The names below are loaded lazily (importing a submodule, say the compiled stage,
does not import the whole loop).
"""

from __future__ import annotations

from toolkit.lazy import lazy_exports

_EXPORTS = {
    "DRIVERS": "toolkit.sim.loop",
    "ClosedLoop": "toolkit.sim.assemble",
    "Team": "toolkit.sim.assemble",
    "assemble_team": "toolkit.sim.assemble",
    "AutoGains": "toolkit.sim.tuning",
    "auto_gains": "toolkit.sim.tuning",
    "new_scenario": "toolkit.sim.generate",
    "choose_driver": "toolkit.sim.loop",
    "run_once": "toolkit.sim.loop",
    "simulate": "toolkit.sim.loop",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
