"""Nominal models for model-based laws: ``M_n(q)`` and ``h_n(q, q') = C_n q' + g_n``.

A model-based law (``needs_nominal``) gets its own model of each arm, described in
the scenario's ``[controller.nominal]`` (and a follower's ``nominal`` table): the
follower's own description loaded again, another robot name or URDF, optional
factors on the link masses and inertias, or, for the Table-2 arms, the paper's
printed eq. (61). It is always a model of its own: never the plant's Pinocchio
model, and it knows nothing of the plant's disturbance.

The simulation evaluates it at every RK4 stage and writes the terms where the
law reads them; the controller side never imports this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio

from toolkit.errors import ScenarioError
from toolkit.plant.adapt import RobotOverrides
from toolkit.plant.merge import check_placement, merge_models
from toolkit.plant.robot import BUILTIN_ROBOTS, Robot, RobotOptionError
from toolkit.plant.sources import resolve_robot
from toolkit.plant.team import TeamPlant
from toolkit.plant.validate import paper_eq61
from toolkit.urdf_gen import ArmParameters


class NominalFollower(NamedTuple):
    """One follower's nominal description.

    Attributes:
        name: Follower name.
        p: Its joints.
        source: Its own robot description (robot name, URDF path or text).
        kind: ``"robot"``, ``"urdf"`` or ``"urdf_text"``.
        overrides: Its own robot options (joints, lock, limits, armature).
        spec: The nominal fields: ``robot``, ``urdf``, ``printed``, ``mass_scale``,
            ``inertia_scale`` (attributes, as ``toolkit.scenario.NominalSpec``).
        where: Scenario field of the spec, for error messages.
    """

    name: str
    p: int
    source: str
    kind: str
    overrides: RobotOverrides
    spec: Any
    where: str


def _scale_inertias(model: pinocchio.Model, mass: float, inertia: float) -> None:
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        model.inertias[j] = pinocchio.Inertia(
            Y.mass * mass, np.array(Y.lever), np.array(Y.inertia) * inertia
        )


def _scaled_params(params: ArmParameters, mass: float, inertia: float) -> ArmParameters:
    return ArmParameters(
        masses=tuple(m * mass for m in params.masses),
        lengths=params.lengths,
        inertias=tuple(J * inertia for J in params.inertias),
        name=params.name,
    )


def _load(f: NominalFollower, base_dir: str) -> Robot | ArmParameters:
    """The follower's nominal robot (a fresh model) or its printed-(61) parameters."""
    spec = f.spec
    mass = float(spec.mass_scale)
    inertia = float(spec.inertia_scale if spec.inertia_scale is not None else mass)
    if spec.printed:
        if f.kind != "robot" or f.source not in BUILTIN_ROBOTS:
            raise ScenarioError(
                f"{f.where}.printed",
                f"eq. (61) describes the Table-2 arms (follower_1..4); {f.name} is {f.source!r}",
                True,
            )
        return _scaled_params(BUILTIN_ROBOTS[f.source], mass, inertia)
    try:
        if spec.robot is not None:
            robot = resolve_robot(spec.robot, "robot", name=f"nominal_{f.name}")
        elif spec.urdf is not None:
            robot = resolve_robot(spec.urdf, "urdf", name=f"nominal_{f.name}", base_dir=base_dir)
        else:
            robot = resolve_robot(
                f.source, f.kind, name=f"nominal_{f.name}", base_dir=base_dir, overrides=f.overrides
            )
    except RobotOptionError as exc:
        raise ScenarioError(f.where, str(exc), exc.value) from exc
    if robot.nv != f.p:
        raise ScenarioError(
            f.where, f"the nominal model of {f.name} has {robot.nv} joints, the arm has {f.p}"
        )
    if mass != 1.0 or inertia != 1.0:
        _scale_inertias(robot.model, mass, inertia)  # a fresh model, ours alone
    return robot


class NominalModel:
    """The team's nominal dynamics, evaluated into the laws' nominal blocks.

    Args:
        followers: One description per follower, in follower order.
        placements: Base placement of each follower (4, 4), as the plant's.
        gravity: Gravity magnitude along -z [m/s²].
        base_dir: Folder relative URDF paths are resolved against.

    Attributes:
        models: The Pinocchio models used (none is the plant's).
        described: Per follower, what its nominal model is (for the record).
    """

    def __init__(
        self,
        followers: Sequence[NominalFollower],
        placements: Sequence[np.ndarray],
        gravity: float,
        base_dir: str = ".",
    ) -> None:
        loaded = [_load(f, base_dir) for f in followers]
        offsets = np.concatenate([[0], np.cumsum([f.p for f in followers])]).astype(int)
        self.gravity = float(gravity)
        self.printed = [
            (i, params, offsets[i])
            for i, params in enumerate(loaded)
            if not isinstance(params, Robot)
        ]
        robots = [(i, r) for i, r in enumerate(loaded) if isinstance(r, Robot)]
        self._robots = [(i, r, placements[i]) for i, r in robots]
        self._native: tuple[Any, Any] | None = None  # (the shim's handle, its address)
        self._chunks: list[tuple[Any, Any, np.ndarray | slice]] = []
        if robots:
            team = TeamPlant(
                [r for _, r in robots], [placements[i] for i, _ in robots], gravity=gravity
            )
            flat = np.concatenate([np.arange(offsets[i], offsets[i + 1]) for i, _ in robots])
            for model, sl in team.chunks:
                idx = flat[sl]
                if np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
                    idx = slice(int(idx[0]), int(idx[0]) + len(idx))  # the usual case: no copies
                self._chunks.append((model, model.createData(), idx))
        self.models = tuple(model for model, _, _ in self._chunks)
        self.offsets = offsets
        self.described = [_describe(f) for f in followers]
        self._targets: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def bind(self, spans: Sequence[tuple[int, int]]) -> None:
        """Where the nominal blocks live in the work array: ``(start, p)`` per follower."""
        dst_m, src_m, dst_h, src_h = [], [], [], []
        nv = int(self.offsets[-1])
        for i, (start, p) in enumerate(spans):
            j0 = int(self.offsets[i])
            for r in range(p):
                for c in range(p):
                    a, b = sorted((j0 + r, j0 + c))  # the upper triangle of the full M
                    dst_m.append(start + r * p + c)
                    src_m.append(a * nv + b)
                dst_h.append(start + p * p + r)
                src_h.append(j0 + r)
        self._targets = tuple(np.array(x, dtype=np.int64) for x in (dst_m, src_m, dst_h, src_h))

    def terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M_n, h_n)`` of the whole team. Shapes (nv, nv) (upper triangle filled), (nv,)."""
        nv = int(self.offsets[-1])
        M = np.zeros((nv, nv))
        h = np.zeros(nv)
        for model, data, idx in self._chunks:
            block = (idx, idx) if isinstance(idx, slice) else np.ix_(idx, idx)
            M[block] = pinocchio.crba(model, data, q[idx])
            h[idx] = pinocchio.nonLinearEffects(model, data, q[idx], qd[idx])
        for _, params, j0 in self.printed:
            sl = slice(j0, j0 + 2)
            dyn = paper_eq61(params, q[sl], qd[sl], self.gravity)
            M[sl, sl] = dyn.M
            h[sl] = dyn.C @ qd[sl] + dyn.g
        return M, h

    def fill(self, q: np.ndarray, qd: np.ndarray, work: np.ndarray) -> None:
        """Evaluate at ``(q, q')`` and write each follower's (p + 1, p) block into ``work``."""
        M, h = self.terms(q, qd)
        dst_m, src_m, dst_h, src_h = self._targets
        work[dst_m] = M.ravel()[src_m]
        work[dst_h] = h[src_h]

    def native(self, spans: Sequence[tuple[int, int]]):
        """The terms for compiled code (``nominal_fill``), written where ``spans`` say.

        The followers with a Pinocchio model get one model each in a handle of the
        shim's (made on the first call, kept with this object); the others are on
        eq. (61).

        Args:
            spans: ``(start, p)`` of each follower's nominal block in the work array.

        Returns:
            A :class:`~toolkit.plant.native.nominal_kernel.NativeNominal`, or ``None``
            on the Python ``aba`` path (no shim).
        """
        from toolkit.plant.native import shim
        from toolkit.plant.native.nominal_kernel import PRINTED_COLUMNS, NativeNominal

        lib = shim()
        if lib is None:
            return None
        if self._native is None:
            handle = None
            if self._robots:
                texts = [
                    merge_models([r], [check_placement(i, T)], self.gravity)[0]
                    .saveToString()
                    .encode()
                    for i, r, T in self._robots
                ]
                handle = lib.models(texts)
            self._native = (handle, lib.nominal_address)
        handle, address = self._native
        gather, dst_m, src_m, dst_h, src_h = [], [], [], [], []
        flat = packed = 0
        for i, _, _ in self._robots:
            start, p = spans[i]
            j0 = int(self.offsets[i])
            for r in range(p):
                gather.append(j0 + r)
                for c in range(p):
                    a, b = sorted((r, c))  # the upper triangle
                    dst_m.append(start + r * p + c)
                    src_m.append(packed + a * p + b)
                dst_h.append(start + p * p + r)
                src_h.append(flat + r)
            flat, packed = flat + p, packed + p * p
        printed = np.array(
            [_printed_row(params) for _, params, _ in self.printed], dtype=float
        ).reshape(-1, PRINTED_COLUMNS)
        ints = [np.array(x, dtype=np.int64) for x in (gather, dst_m, src_m, dst_h, src_h)]
        return NativeNominal(
            address if handle is not None else 0,
            handle.address if handle is not None else 0,
            ints[0],
            np.zeros(flat),
            np.zeros(flat),
            np.zeros(packed),
            np.zeros(flat),
            *ints[1:],
            printed,
            np.array([j0 for _, _, j0 in self.printed], dtype=np.int64),
            np.array([spans[i][0] for i, _, _ in self.printed], dtype=np.int64),
            self.gravity,
        )


def _printed_row(params: ArmParameters) -> list[float]:
    """``m1, m2, l1, l2, J1, J2`` of a 2-link arm, as eq. (61) takes them."""
    return [*params.masses, *params.lengths, *params.inertias]


def _describe(f: NominalFollower) -> dict[str, Any]:
    s = f.spec
    if s.printed:
        model = "paper eq. (61), as printed"
    elif s.robot is not None:
        model = f"robot {s.robot}"
    elif s.urdf is not None:
        model = f"urdf {Path(s.urdf).name}"
    else:
        model = "own description"
    inertia = s.inertia_scale if s.inertia_scale is not None else s.mass_scale
    return {
        "follower": f.name,
        "model": model,
        "mass_scale": s.mass_scale,
        "inertia_scale": inertia,
    }
