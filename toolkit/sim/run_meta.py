"""The record's metadata, read from the assembled closed loop (never re-derived).

:func:`team_meta` is what a viewer needs to draw the team; :func:`run_meta` adds
the run: law, observer, channel, how the stepping ended, the dynamics path and
the package versions. Both read the :class:`~toolkit.sim.assemble.Team` /
:class:`~toolkit.sim.assemble.ClosedLoop` that ran.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
from pathlib import Path

import numpy as np

from toolkit.records.meta import Status
from toolkit.sim.assemble import ClosedLoop, Team
from toolkit.sim.stepping import Outcome


def team_meta(loop: ClosedLoop | Team) -> dict:
    """What a viewer needs to draw the team: names, URDFs, placements, graph.

    Args:
        loop: An assembled closed loop, or only its team
            (:func:`~toolkit.sim.assemble.assemble_team`).

    Returns:
        Keys ``followers``, ``joint_offsets``, ``joint_names``, ``effort_limit``,
        ``base_placements``, ``edges``, ``urdf`` (texts), ``robots`` (name, source,
        ``urdf_dir`` and ``package_dirs`` for mesh lookup).
    """
    team = loop if isinstance(loop, Team) else loop.team
    plant, sc = team.plant, loop.scenario
    robots = []
    for r in plant.robots:
        urdf_dir = getattr(r, "urdf_dir", None)
        if urdf_dir is None and Path(r.source).is_file():
            urdf_dir = str(Path(r.source).resolve().parent)
        robots.append(
            {
                "name": r.name,
                "source": r.source,
                "urdf_dir": urdf_dir,
                "package_dirs": [str(p) for p in getattr(r, "package_dirs", ())],
            }
        )
    return {
        "followers": [f.name for f in sc.followers],
        "joint_offsets": [int(x) for x in team.offsets],
        "joint_names": list(plant.joint_names),
        "effort_limit": [float(x) for x in plant.effort_limit],
        "base_placements": [np.asarray(b).tolist() for b in plant.base_placements],
        "edges": [[e.source, e.target, e.delay] for e in sc.edges],
        "urdf": [r.urdf_text for r in plant.robots],
        "robots": robots,
    }


def run_status(outcome: Outcome, interrupted_by: str | None) -> Status:
    """``fault`` when a fault stopped the run, ``interrupted`` on a signal, else ``complete``."""
    if outcome.fault is not None:
        return Status.FAULT
    if interrupted_by:
        return Status.INTERRUPTED
    return Status.COMPLETE


def run_meta(
    loop: ClosedLoop,
    outcome: Outcome,
    faults: list,
    interrupted_by: str | None,
    wall: float,
    path: str,
    dynamics_note: str | None = None,
) -> dict:
    """The record's metadata (a plain dict; :class:`~toolkit.records.meta.RunMeta` checks it).

    Args:
        loop: The closed loop that ran.
        outcome: How its stepping ended.
        faults: Every fault recorded, the stopping one last.
        interrupted_by: ``"SIGINT"``/``"SIGTERM"`` when a signal stopped it, else ``None``.
        wall: Wall time of the stepping loop [s].
        path: The forward-dynamics path it ran on.
        dynamics_note: Why it did not run on the native block (the driver table's
            fallback reason), or ``None``.
    """
    sc, law = loop.scenario, loop.law
    status = run_status(outcome, interrupted_by)
    return {
        **team_meta(loop),
        "law": sc.controller.law,
        "law_origin": law.origin,
        "law_signals": [sig._asdict() for sig in law.signals],
        "model_based": law.needs_nominal,
        "nominal": loop.nominal.described if loop.nominal is not None else None,
        "barrier": law.barrier,
        "compensate": sc.observer.compensate,
        "advance": sc.observer.mode,
        "controller_rate": sc.controller.rate,
        "switching": None if sc.switching is None else sc.switching.assumption(),
        "sampled": sc.controller.sampled,
        "channel": sc.channel.describe() | {"packets": sc.packet_mode},
        "status": status,
        "partial": status != Status.COMPLETE,
        "fault": outcome.fault,
        "faults": faults,
        "interrupted_by": interrupted_by or None,
        "steps_done": outcome.k_done,
        "wall_time": wall,
        "dynamics": path,
        "dynamics_note": dynamics_note,
        "dynamics_threads": _threads(loop, path),
        "step": sc.sim.step,
        "record_every": sc.sim.record_every,
        "scenario": sc.to_dict(),
        "versions": versions(),
        **({"auto_gains": loop.auto_gains.to_dict()} if loop.auto_gains is not None else {}),
        **({"checks": [f.to_dict() for f in loop.checks]} if loop.checks else {}),
    }


def _threads(loop: ClosedLoop, path: str) -> int:
    """Threads the plant's forward dynamics ran on (the native handle's; else 1)."""
    from toolkit.plant.native import NATIVE

    if path != NATIVE:
        return 1
    native = loop.team.plant.native_dynamics()
    return int(native.threads) if native is not None else 1


def versions() -> dict[str, str]:
    """Installed versions of the packages a record depends on."""
    out = {}
    for dist in ("elteam", "pin", "numpy", "scipy", "numba", "yourdfpy", "meshcat"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[dist] = importlib.metadata.version(dist)
    return out


__all__ = ["run_meta", "run_status", "team_meta", "versions"]
