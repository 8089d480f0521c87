"""All followers in one Pinocchio model: forward dynamics, M, C, g, saturation.

:class:`TeamPlant` copies every robot's joints and body inertias into a single
fixed-base model, each robot's root joints placed at that robot's base placement.
The robots stay kinematically independent (they share only the universe), so the
merged mass matrix is block-diagonal and one ``pinocchio.aba`` call advances all
followers at once. Robot k's joints are contiguous; ``slices[k]`` is its slice of
the flat q, q', τ vectors.

Disturbance. The paper's plant (60)-(61) is ``M q'' + C q' + g = τ + w`` with
``w = f·(M q'' + C q' + g)`` (f = 5 %). Since w depends on q'', the plant is the
same as ``(1 − f)(M q'' + C q' + g) = τ``; :meth:`TeamPlant.acceleration` hence
returns ``aba(q, q', τ / (1 − f))`` and :meth:`TeamPlant.disturbance_torque`
gives ``w = f τ / (1 − f)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio

from toolkit.limits import CHUNK_NV
from toolkit.plant.merge import (
    NAME_SEPARATOR,  # noqa: F401 (kept importable from here, as line_placements)
    check_gravity,
    check_placements,
    check_robots,
    group_robots,
    line_placements,
    merge_models,
    readonly,
)
from toolkit.plant.robot import Robot

__all__ = ["TeamPlant", "line_placements", "native_groups"]

#: Largest joint count of one model in the native shim (its Data is the shim's own).
NATIVE_CHUNK_NV = 32


def native_groups(robots: Sequence[Robot], threads: int) -> tuple[list[tuple[int, int]], int]:
    """The shim's chunks of a team, ``[start, stop)`` robots each (at most
    :data:`NATIVE_CHUNK_NV` joints, or one robot), and the first chunk of the second
    half (0: one thread). On two threads the team is cut where the first half holds
    at least half of the joints, and each half is chunked on its own: two chunks at
    least, and when both threads keep pace each takes one half."""
    if threads < 2 or len(robots) < 2:
        return group_robots(robots, NATIVE_CHUNK_NV), 0
    total, acc, cut = sum(r.nv for r in robots), 0, 0
    while cut < len(robots) - 1 and 2 * acc < total:
        acc += robots[cut].nv
        cut += 1
    cut = max(cut, 1)
    first = group_robots(robots[:cut], NATIVE_CHUNK_NV)
    second = [(a + cut, b + cut) for a, b in group_robots(robots[cut:], NATIVE_CHUNK_NV)]
    return first + second, len(first)


class TeamPlant:
    """n fixed-base robots merged into one Pinocchio model.

    The object holds one ``pinocchio.Data``; it is not thread-safe (give each
    thread or process its own plant; plants pickle by their robots' URDF text).

    Attributes:
        robots: The robots, in follower order.
        model: The merged Pinocchio model (do not modify).
        nq: Configuration dimension (= nv).
        nv: Velocity dimension, sum of the robots' nv.
        n_robots: Number of robots.
        slices: ``slices[k]`` selects robot k's entries of a flat (nv,) vector.
        joint_names: ``"<robot>/<joint>"`` for each joint. Length nv.
        gravity: Gravity magnitude along -z [m/s²].
        disturbance: Relative model disturbance f ∈ [0, 1).
        base_placements: Base placement of each robot. Each shape (4, 4).
        lower, upper: Position limits [rad] or [m]. Shape (nq,).
        velocity_limit: Velocity limits [rad/s] or [m/s]. Shape (nv,).
        effort_limit: Effort limits [N·m] or [N]. Shape (nv,).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        base_placements: Sequence[np.ndarray] | None = None,
        gravity: float = 9.8,
        disturbance: float = 0.0,
    ) -> None:
        """Merge the robots into one model.

        Args:
            robots: At least one robot, with distinct names.
            base_placements: One homogeneous transform (4, 4) per robot, world ←
                robot base. Default :func:`line_placements` (0.5 m apart along +y).
            gravity: Gravity magnitude along -z [m/s²], ≥ 0.
            disturbance: Relative disturbance f ∈ [0, 1) (paper: 0.05).

        Raises:
            ScenarioError: Empty or non-Robot ``robots``, duplicate names, wrong
                number or malformed placements, gravity < 0, f outside [0, 1).
        """
        robots = check_robots(robots)
        placements = check_placements(base_placements, len(robots))
        gravity, disturbance = check_gravity(gravity, disturbance)

        self._robots = robots
        self._placements = tuple(readonly(p.homogeneous) for p in placements)
        self._gravity = gravity
        self._disturbance = disturbance
        self._tau_scale = 1.0 / (1.0 - disturbance)
        self._model, self._slices = merge_models(robots, placements, gravity)
        self._full_data = None
        self._se3 = tuple(placements)
        self._chunks = self._make_chunks()
        m = self._model
        self._lower = readonly(m.lowerPositionLimit)
        self._upper = readonly(m.upperPositionLimit)
        self._velocity = readonly(m.velocityLimit)
        self._effort = readonly(m.effortLimit)
        self._neg_effort = readonly(-m.effortLimit)
        self._joint_names = tuple(str(n) for n in m.names[1:])
        self._zero_v = np.zeros(m.nv)
        self._native = None
        self._native_asked = 0  # the thread count self._native was made for

    def _make_chunks(self) -> list[tuple[pinocchio.Model, pinocchio.Data, slice]]:
        """The merged models forward dynamics runs on, with their Data and slice.

        Chunks hold at most :data:`CHUNK_NV` joints: Pinocchio's Data grows much faster
        than linearly with nv (8 GiB at 512 joints), aba does not.
        """
        robots, placements, gravity = self._robots, self._se3, self._gravity
        chunks = []
        for start, stop in group_robots(robots, CHUNK_NV):
            if start == 0 and stop == len(robots):
                model = self._model
            else:
                model, _ = merge_models(robots[start:stop], placements[start:stop], gravity)
            first = self._slices[start].start
            nv = sum(r.nv for r in robots[start:stop])
            chunks.append((model, model.createData(), slice(first, first + nv)))
        return chunks

    # --- read-only description -------------------------------------------------------
    @property
    def robots(self) -> tuple[Robot, ...]:
        """The robots, in follower order."""
        return self._robots

    @property
    def model(self) -> pinocchio.Model:
        """The merged model (do not modify)."""
        return self._model

    @property
    def nq(self) -> int:
        """Configuration dimension (= nv)."""
        return int(self._model.nq)

    @property
    def nv(self) -> int:
        """Velocity dimension."""
        return int(self._model.nv)

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return len(self._robots)

    @property
    def slices(self) -> tuple[slice, ...]:
        """Robot k's entries of a flat (nv,) vector: ``x[plant.slices[k]]``."""
        return self._slices

    @property
    def joint_names(self) -> tuple[str, ...]:
        """``"<robot>/<joint>"`` per joint. Length nv."""
        return self._joint_names

    @property
    def gravity(self) -> float:
        """Gravity magnitude along -z [m/s²]."""
        return self._gravity

    @property
    def disturbance(self) -> float:
        """Relative disturbance f ∈ [0, 1)."""
        return self._disturbance

    @property
    def base_placements(self) -> tuple[np.ndarray, ...]:
        """Base placement of each robot (world ← base). Each shape (4, 4)."""
        return self._placements

    @property
    def lower(self) -> np.ndarray:
        """Lower position limits [rad]. Shape (nq,)."""
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        """Upper position limits [rad]. Shape (nq,)."""
        return self._upper

    @property
    def velocity_limit(self) -> np.ndarray:
        """Velocity limits [rad/s]. Shape (nv,)."""
        return self._velocity

    @property
    def effort_limit(self) -> np.ndarray:
        """Effort (torque) limits [N·m]. Shape (nv,)."""
        return self._effort

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """Views of a flat vector per robot.

        Args:
            x: Flat vector. Shape (nv,).

        Returns:
            ``[x[slices[0]], x[slices[1]], ...]`` (views, not copies).
        """
        return [x[s] for s in self._slices]

    def __repr__(self) -> str:
        names = ", ".join(r.name for r in self._robots)
        return (
            f"TeamPlant([{names}], nv={self.nv}, gravity={self._gravity}, "
            f"disturbance={self._disturbance})"
        )

    def __reduce__(self):
        """Pickle by URDF text (Pinocchio objects are rebuilt on unpickling)."""
        return (
            TeamPlant,
            (self._robots, list(self._placements), self._gravity, self._disturbance),
        )

    # --- dynamics --------------------------------------------------------------------
    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Clip torques at ±effort_limit.

        Args:
            tau: Commanded torques [N·m]. Shape (nv,).

        Returns:
            Saturated torques [N·m]. Shape (nv,), a new array.
        """
        return np.clip(tau, self._neg_effort, self._effort)

    def acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics of the disturbed plant (no saturation).

        Solves ``(1 − f)(M q'' + C q' + g) = τ`` with one ``pinocchio.aba`` call.

        Args:
            q: Joint positions [rad]. Shape (nq,), float64.
            qd: Joint velocities [rad/s]. Shape (nv,), float64.
            tau: Applied torques [N·m] (already saturated if wanted). Shape (nv,).

        Returns:
            Joint accelerations q'' [rad/s²]. Shape (nv,), a new array.
        """
        if self._tau_scale != 1.0:
            tau = tau * self._tau_scale
        if len(self._chunks) == 1:
            model, data, _ = self._chunks[0]
            return pinocchio.aba(model, data, q, qd, tau)
        out = np.empty(self.nv)
        for model, data, sl in self._chunks:
            out[sl] = pinocchio.aba(model, data, q[sl], qd[sl], tau[sl])
        return out

    def forward_dynamics_call(self):
        """The bare forward-dynamics call for a hot loop.

        Returns:
            ``(aba, model, data, tau_scale)`` for a single-chunk team, where
            ``aba(model, data, q, qd, tau_scale * tau)`` equals :meth:`acceleration`
            ``(q, qd, tau)`` (the returned array is owned by ``data`` and overwritten
            by the next call); for a team split into several chunks, ``aba`` is a
            function of the same signature that ignores ``model`` and ``data``.
        """
        if len(self._chunks) == 1:
            model, data, _ = self._chunks[0]
            return pinocchio.aba, model, data, self._tau_scale
        chunks = [(m, d, sl) for m, d, sl in self._chunks]
        out = np.empty(self.nv)
        aba = pinocchio.aba

        def chunked(_model, _data, q, qd, tau):
            for model, data, sl in chunks:
                out[sl] = aba(model, data, q[sl], qd[sl], tau[sl])
            return out

        return chunked, None, None, self._tau_scale

    def native_dynamics(self, threads: int | None = None):
        """The plant's physics for compiled code, or ``None`` on the Python ``aba`` path.

        The shim runs ``aba`` on merged models of at most :data:`NATIVE_CHUNK_NV` joints
        (its own ``Data`` per model stays small: 32 c³ bytes and about 48 kB per joint);
        each crosses as ``Model.saveToString()``. The robots stay independent, so the
        result equals ``pinocchio.aba`` on the whole team bit for bit. A team of
        :func:`~toolkit.plant.native.library.native_threads` 2 is chunked as two halves
        of about as many joints, and each call's chunks are shared between two threads.
        Made once per plant and thread count.

        Args:
            threads: 1 or 2; default :func:`~toolkit.plant.native.library.native_threads`.
                A loop paced to the clock asks for 1: the second thread spins between
                calls, on a core the other processes need.

        Returns:
            A :class:`~toolkit.plant.native.NativeDynamics`, or ``None`` when
            :func:`~toolkit.plant.native.dynamics_path` is ``"python-aba"``.
        """
        from toolkit.plant.native import NativeDynamics, native_threads, shim

        threads = native_threads(self.nv) if threads is None else threads
        if self._native is None or self._native_asked != threads:
            lib = shim()
            if lib is None:
                return None
            robots, gravity = self._robots, self._gravity
            groups, split = native_groups(robots, threads)
            texts = [
                merge_models(robots[a:b], self._se3[a:b], gravity)[0].saveToString().encode()
                for a, b in groups
            ]
            models = lib.models(texts, 2 if split else 1)
            self._native = NativeDynamics(
                lib.aba_address,
                models.address,
                self._effort.copy(),
                self._tau_scale,
                models,
                models.threads,
            )
            self._native_asked = threads
        return self._native

    @property
    def _data(self):
        """Data of the whole merged model, created on first use (it is large for big teams).

        A team in one chunk shares the chunk's: Pinocchio's ``Data`` takes 32 nv³
        bytes (its second-order derivative tensors), so a second one would double
        the memory of, e.g., ``elteam validate``.
        """
        if self._full_data is None:
            if len(self._chunks) == 1:
                self._full_data = self._chunks[0][1]
            else:
                self._full_data = self._model.createData()
        return self._full_data

    @property
    def chunks(self) -> tuple[tuple[pinocchio.Model, slice], ...]:
        """The merged models the dynamics runs on (at most ``CHUNK_NV`` joints each), with
        the slice of the team's flat vectors each covers. Do not modify them."""
        return tuple((model, sl) for model, _, sl in self._chunks)

    @property
    def n_chunks(self) -> int:
        """Number of merged models the forward dynamics is split into."""
        return len(self._chunks)

    def disturbance_torque(self, tau: np.ndarray) -> np.ndarray:
        """The paper's disturbance w for an applied torque τ.

        From ``w = f (M q'' + C q' + g)`` and ``M q'' + C q' + g = τ + w``:
        ``w = f τ / (1 − f)``.

        Args:
            tau: Applied torques [N·m]. Shape (nv,).

        Returns:
            w [N·m]. Shape (nv,).
        """
        return np.asarray(tau, dtype=float) * (self._disturbance * self._tau_scale)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Torque that produces q'' on the disturbed plant: ``(1 − f)·rnea(q, q', q'')``.

        Args:
            q: Joint positions [rad]. Shape (nq,).
            qd: Joint velocities [rad/s]. Shape (nv,).
            qdd: Joint accelerations [rad/s²]. Shape (nv,).

        Returns:
            τ [N·m]. Shape (nv,).
        """
        tau = np.array(pinocchio.rnea(self._model, self._data, q, qd, qdd))
        return tau / self._tau_scale

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q) (CRBA, symmetrised).

        Args:
            q: Joint positions [rad]. Shape (nq,).

        Returns:
            M [kg·m²]. Shape (nv, nv), symmetric, block-diagonal over robots.
        """
        M = np.array(pinocchio.crba(self._model, self._data, q))
        upper = np.triu(M)
        return upper + np.triu(M, 1).T

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q') (Christoffel form, Pinocchio).

        Args:
            q: Joint positions [rad]. Shape (nq,).
            qd: Joint velocities [rad/s]. Shape (nv,).

        Returns:
            C [kg·m²/s]. Shape (nv, nv); ``C q'`` is the velocity-product torque.
        """
        return np.array(pinocchio.computeCoriolisMatrix(self._model, self._data, q, qd))

    def gravity_vector(self, q: np.ndarray) -> np.ndarray:
        """Generalised gravity torque g(q).

        Args:
            q: Joint positions [rad]. Shape (nq,).

        Returns:
            g [N·m]. Shape (nv,).
        """
        return np.array(pinocchio.computeGeneralizedGravity(self._model, self._data, q))

    def mass_matrix_derivative(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Time derivative Ṁ = Σ_k ∂M/∂q_k q'_k, exact (RNEA derivatives).

        Column j is ``∂(M e_j)/∂q · q'``, from ``computeRNEADerivatives`` at
        (q, 0, e_j) minus the gravity derivative. Costs nv + 1 derivative passes;
        meant for validation, not for the simulation loop.

        Args:
            q: Joint positions [rad]. Shape (nq,).
            qd: Joint velocities [rad/s]. Shape (nv,).

        Returns:
            Ṁ [kg·m²/s]. Shape (nv, nv), symmetric.
        """
        model, data = self._model, self._data
        qd = np.asarray(qd, dtype=float)
        dg_dq = np.array(pinocchio.computeGeneralizedGravityDerivatives(model, data, q))
        out = np.empty((model.nv, model.nv))
        e = np.zeros(model.nv)
        for j in range(model.nv):
            e[j] = 1.0
            dtau_dq = pinocchio.computeRNEADerivatives(model, data, q, self._zero_v, e)[0]
            out[:, j] = (dtau_dq - dg_dq) @ qd
            e[j] = 0.0
        return out
