"""The native path: a whole block of integration steps in one compiled call.

A block is as long as the Python path's observer blocks (``B h`` within the shortest
follower-edge delay, so every packet the block reads was sent before it starts). One
call of :func:`observe_steps` computes the observers at the block's step times
(straight into the channel's ring buffer, where the next blocks read them), then one
call of :func:`run_steps` runs the steps: at every RK4 stage the observer read-out at
that time, the laws' input row (references and envelope, :mod:`toolkit.sim.inputs`),
a model-based law's nominal terms (:mod:`toolkit.plant.native.nominal_kernel`),
the laws (their team evaluators through their addresses, as in
:mod:`toolkit.sim.kernels`), then the plant's physics — saturation, the disturbance
scaling and Pinocchio's C++ ``aba`` through the shim — which belongs to the plant's
kernel handle (:func:`toolkit.plant.native.kernel.accelerate`), and the record rows.

Nothing of size ``(2B + 1) x 10 nv`` is made: a stage's input row is computed when the
stage needs it. A run whose observer side only the stream can compute (timestamped
packets, read by the channel's receivers) takes :func:`row_steps` instead: the Python
``aba`` loop's stages over the stream's input rows, with the shim's ``aba``. The
arithmetic is that of the Python ``aba`` path, operation for operation (the two paths
agree bit for bit on teams without zero-delay edges).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from toolkit.control.laws.layout import (
    COMBINE,
    H_K,
    H_M,
    H_NV,
    H_TAU_ABA,
    H_TAU_CMD,
    H_TAU_SAT,
    H_TAU_TV,
    H_XS,
    INPUT_ROWS,
    OK,
    STAGE2,
    STAGE4,
    START,
)
from toolkit.control.laws.native import vector
from toolkit.control.observer import estimate_block_kernel
from toolkit.plant.native.kernel import accelerate, call_aba
from toolkit.plant.native.nominal_kernel import has_terms, no_nominal, nominal_fill
from toolkit.sim.delay_line import read_many
from toolkit.sim.inputs import envelope_row, reference_row
from toolkit.sim.kernels import (
    advance,
    after_first_stage,
    finish,
    laws_checked,
    stage_slot,
)

PLANT = 5
"""``which`` of :func:`run_steps`'s result when the plant (the shim) failed."""


class ObserverArrays(NamedTuple):
    """The observer side of a block as the compiled code reads it: one argument (numba
    takes a ``NamedTuple`` of arrays and scalars and caches the code compiled for it).

    Shapes: ``n`` followers, ``m`` leader states, ``E_f`` delayed follower edges,
    ``E_l`` leader edges, ``B`` the longest block, 4 levels ``eta^(k)``.
    """

    xi: np.ndarray
    """Innovation state at the block start. Shape (n, m)."""
    v: np.ndarray
    """Leader state at the block start. Shape (m,)."""
    E_obs: np.ndarray
    """``e^{(S - I) s h / 2}`` per half step ``s``. Shape (2B + 1, m, m)."""
    E_leader: np.ndarray
    """``e^{S s h / 2}`` per half step. Shape (2B + 1, m, m)."""
    A_pow: np.ndarray
    """``(S - I)^k``. Shape (4, m, m)."""
    S_pow: np.ndarray
    """``S^k``. Shape (4, m, m)."""
    f_tgt: np.ndarray
    """Target follower of each delayed follower edge. Shape (E_f,)."""
    f_w: np.ndarray
    """Its weight ``d_i``. Shape (E_f,)."""
    f_adv: np.ndarray
    """Receiver-side advance of its packets. Shape (E_f, m, m)."""
    f_src: np.ndarray
    """Its sending follower. Shape (E_f,)."""
    lag: np.ndarray
    """Its delay in steps. Shape (E_f,)."""
    h: float
    """Step [s]."""
    history: np.ndarray
    """What each edge receives before ``t = 0``. Shape (E_f, 3, m)."""
    l_tgt: np.ndarray
    """Target follower of each leader edge. Shape (E_l,)."""
    l_w: np.ndarray
    """Its weight ``d_i``. Shape (E_l,)."""
    l_map: np.ndarray
    """What it receives as a function of ``v(t)``. Shape (E_l, m, m)."""
    solve: np.ndarray
    """``(I - A_0)^-1`` of the zero-delay edges. Shape (n, n)."""
    has_zero: bool
    """Some follower edges have zero delay (apply ``solve``)."""
    ring: np.ndarray
    """The delay line's ring of packets (read and written). Shape (size, n, 4, m)."""
    pending: np.ndarray
    """The packet of the block's first step, stored when the block ends. Shape (n, 4, m)."""


@njit(cache=True)
def _estimate_at(s, u, obs, fpk, u1, est1):
    """The observers' ``eta^(k)`` at half step ``s`` of the block (time ``u h``) into
    ``est1[0]``, as ``DistributedObserver.estimate_block`` computes it."""
    u1[0] = u
    read_many(obs.ring, obs.f_src, obs.lag, u1, obs.h, obs.history, fpk)
    estimate_block_kernel(
        obs.xi,
        obs.E_obs[s : s + 1],
        obs.v,
        obs.E_leader[s : s + 1],
        obs.A_pow,
        obs.S_pow,
        obs.f_tgt,
        obs.f_w,
        obs.f_adv,
        fpk,
        obs.l_tgt,
        obs.l_w,
        obs.l_map,
        est1,
    )
    if obs.has_zero:  # zero-delay edges: one linear solve over the followers
        solve = obs.solve
        n, levels, m = est1.shape[1], est1.shape[2], est1.shape[3]
        tmp = est1[0].copy()
        for i in range(n):
            for k in range(levels):
                for a in range(m):
                    acc = 0.0
                    for j in range(n):
                        acc += solve[i, j] * tmp[j, k, a]
                    est1[0, i, k, a] = acc


@njit(cache=True)
def observe_steps(k0, B, obs, every, v_steps, rec_eta, rec_v, fpk, u1, est1):
    """The observers at the block's ``B + 1`` step times, into the channel's ring buffer.

    The packet of the block's first step goes to ``obs.pending`` instead: the Python path
    reads a whole block's packets before it stores the block's own, so during the block
    that slot still holds the previous block's estimate of the same instant (equal to
    round-off). :meth:`NativeLoop.finish_block` stores it.

    Args:
        k0: First step of the block.
        B: Steps in the block.
        obs: The observer's arrays (:class:`ObserverArrays`).
        every: Steps per record row.
        v_steps: Leader state at the step times. Shape (B + 1, m).
        rec_eta, rec_v: Record of ``eta_i`` and ``v``. Shapes (rows, n, m), (rows, m).
        fpk, u1, est1: Scratch of shapes (1, E_f, 4, m), (1,), (1, n, 4, m).
    """
    ring, pending = obs.ring, obs.pending
    size = ring.shape[0]
    for j in range(B + 1):
        k = k0 + j
        _estimate_at(2 * j, k0 + 0.5 * (2 * j), obs, fpk, u1, est1)
        if j == 0:  # the block's reads see the slot's old packet, as on the Python path
            pending[:] = est1[0]
        else:
            ring[k % size] = est1[0]
        if k % every == 0:
            row = k // every
            for i in range(est1.shape[1]):
                for a in range(est1.shape[3]):
                    rec_eta[row, i, a] = est1[0, i, 0, a]
            for a in range(v_steps.shape[1]):
                rec_v[row, a] = v_steps[j, a]


@njit(cache=True)
def _inputs(s, k0, obs, ref, row, fpk, u1, est1):
    """The input row of half step ``s`` of the block starting at step ``k0``."""
    F, offsets, input_offsets, kind, curves, h = ref
    u = k0 + 0.5 * s
    if s == 0:  # the block's first step time: held back until the block ends
        est = obs.pending
    elif s % 2 == 0:  # a step time: its estimates are in the ring already
        ring = obs.ring
        est = ring[(k0 + s // 2) % ring.shape[0]]
    else:
        _estimate_at(s, u, obs, fpk, u1, est1)
        est = est1[0]
    reference_row(est, F, offsets, input_offsets, row)
    envelope_row(u * h, kind, curves, offsets, input_offsets, row)


@njit(cache=True)
def _physics(which, work, iparams, dyn, qdd, applied):
    """Slope of ``q`` for this stage, then the plant's response at the stage state."""
    address, handle, effort, scale = dyn
    nv = iparams[H_NV]
    m = iparams[H_M]
    xs = iparams[H_XS]
    slot = stage_slot(which)
    k = iparams[H_K] + slot * m
    for c in range(nv):
        work[k + c] = work[xs + nv + c]
    code = accelerate(
        address,
        handle,
        effort,
        scale,
        vector(work, xs, nv),
        vector(work, xs + nv, nv),
        vector(work, iparams[H_TAU_CMD], nv),
        applied,
        vector(work, iparams[H_TAU_ABA], nv),
        qdd,
    )
    if slot == 0:
        sat = iparams[H_TAU_SAT]
        tv = iparams[H_TAU_TV]
        for c in range(nv):
            if which == COMBINE:
                work[tv + c] += abs(applied[c] - work[sat + c])
            work[sat + c] = applied[c]
    return code


@njit(cache=True)
def _stage(which, work, iparams, dyn, qdd, applied, row, nom):
    """Advance to stage ``which``, evaluate the laws there (a model-based law's nominal
    terms first), apply the plant. Returns ``(code, the shim failed)``."""
    code = advance(which, work, iparams, qdd)
    if code != OK:
        return code, False
    if has_terms(nom):
        nv, xs = iparams[H_NV], iparams[H_XS]
        if nominal_fill(nom, vector(work, xs, nv), vector(work, xs + nv, nv), work):
            return OK, True
    code = laws_checked(which, work, iparams, row)
    if code != OK:
        return code, False
    return OK, _physics(which, work, iparams, dyn, qdd, applied) != 0


@njit(cache=True)
def run_steps(j0, j1, k0, work, iparams, obs, ref, dyn, every, rec, scratch, nom):
    """Steps ``j0 .. j1 - 1`` of the block starting at step ``k0`` (or, with ``j0 = -1``,
    the first stage of step 0 first).

    Args:
        j0: First step of the block to run; ``-1``: evaluate ``START`` first.
        j1: One past the last step to run (at most the block's length).
        k0: The block's first step.
        work, iparams: The stage's work array and integer parameters.
        obs: The observer's arrays (:class:`ObserverArrays`).
        ref: ``(F, offsets, input_offsets, kind, curves, h)`` for the input rows.
        dyn: ``(aba address, model handle, effort (nv,), scale)``, the plant's physics.
        every: Steps per record row.
        rec: Record rows. Shape (rows, record width).
        scratch: ``(row, qdd, applied, fpk, u1, est1)``.
        nom: A model-based law's nominal terms
            (:class:`~toolkit.plant.native.nominal_kernel.NativeNominal`; ``no_nominal()``
            for the other laws).

    Returns:
        ``(code, j, which)``: ``code`` as :func:`toolkit.sim.kernels.stage` (``OK`` when
        the steps are done), the block step it stopped at (``j1`` when done) and its
        stage. ``which`` is :data:`PLANT` when the shim failed: at the step ``j`` (whose
        steps before are complete), as the Python path counts its ``aba`` calls.
    """
    row, qdd, applied, fpk, u1, est1 = scratch
    if j0 < 0:
        _inputs(0, k0, obs, ref, row, fpk, u1, est1)
        code, bad = _stage(START, work, iparams, dyn, qdd, applied, row, nom)
        if code != OK:
            return code, 0, START
        code = after_first_stage(START, work, iparams, row, rec, 0 if k0 % every == 0 else -1)
        if bad:  # the record row is kept, as on the Python path
            return OK, 0, PLANT
        if code != OK:
            return code, 0, START
        j0 = 0
    for j in range(j0, j1):
        s = 2 * j
        k = k0 + j
        for w in range(1, 5):  # STAGE2, STAGE3, STAGE4, then COMBINE (one call site:
            which = w % 4  # the compiled block stays small)
            if which == STAGE2:
                _inputs(s + 1, k0, obs, ref, row, fpk, u1, est1)
            elif which == STAGE4:
                _inputs(s + 2, k0, obs, ref, row, fpk, u1, est1)
            code, bad = _stage(which, work, iparams, dyn, qdd, applied, row, nom)
            if code != OK:
                return code, j, which
            if bad and which != COMBINE:
                return OK, j, PLANT
        r = (k + 1) // every if (k + 1) % every == 0 else -1
        code = after_first_stage(COMBINE, work, iparams, row, rec, r)
        if bad:  # the next step's first aba failed: this step is complete, as in Python
            return OK, j + 1, PLANT
        if code != OK:
            return code, j, COMBINE
    return OK, j1, COMBINE


@njit(cache=True)
def row_steps(j0, j1, k0, work, iparams, RE, dyn, every, rec, views, nom):
    """Steps ``k0 + j0 .. k0 + j1 - 1`` from the stream's input rows, on the shim's ``aba``.

    For runs whose observer side only the stream computes (timestamped packets): the
    Python ``aba`` loop (:mod:`toolkit.sim.drive_python`) stage for stage, its
    ``pinocchio.aba`` calls replaced by the shim's (the same bits), in one call.

    Args:
        j0, j1, k0: The range of the block's steps, and its first step.
        work, iparams: The stage's work array and integer parameters.
        RE: The block's input rows. Shape (2B + 1, 10 nv).
        dyn: ``(aba, handle)``: the shim's ``aba`` and the model handle.
        every: Steps per record row.
        rec: The record.
        views: ``(q, q', stage q, stage q', tau_aba, qdd)``: the stage buffers' views of
            ``work`` and the acceleration's scratch. Each (nv,).
        nom: A model-based law's nominal terms, evaluated at each stage state before
            the laws (a :class:`~toolkit.plant.native.nominal_kernel.NativeNominal`;
            ``no_nominal()`` for the other laws).

    Returns:
        ``(code, j, which)``: ``OK`` and ``j1`` when every step ran; else a stage's code
        at block step ``j`` and the stage (``COMBINE``: the step is complete), or
        ``(OK, j, PLANT)`` when the shim failed (its ``aba`` or the nominal terms).
    """
    address, handle = dyn
    q, qd, qs, qds, tau, qdd = views
    nominal = has_terms(nom)
    for j in range(j0, j1):
        s = 2 * j
        k = k0 + j
        if call_aba(address, handle, q, qd, tau, qdd):  # the step's first slope
            return OK, j, PLANT
        for w in range(1, 5):  # STAGE2, STAGE3, STAGE4, each followed by the slope it
            which = w % 4  # sets up, then COMBINE
            code = advance(which, work, iparams, qdd)
            if code != OK:
                return code, j, which
            if nominal and nominal_fill(nom, qs, qds, work):
                return OK, j, PLANT
            if which == COMBINE:
                row = (k + 1) // every if (k + 1) % every == 0 else -1
                code = finish(COMBINE, work, iparams, RE, s + 2, rec, row)
                if code != OK:
                    return code, j, COMBINE
            else:
                code = finish(which, work, iparams, RE, s + (2 if which == STAGE4 else 1),
                              rec, -1)  # fmt: skip
                if code != OK:
                    return code, j, which
                if call_aba(address, handle, qs, qds, tau, qdd):
                    return OK, j, PLANT
    return OK, j1, COMBINE


class NativeLoop:
    """The Python side of the native path: the arrays of the compiled block, and the
    blocks run one after the other.

    Args:
        stream: The loop's observer stream (:class:`~toolkit.sim.stream.ReferenceStream`): its
            observer, channel, propagators and state are used, its blocks are not.
        work, iparams: The stage's work array and integer parameters.
        dynamics: The plant's kernel handle (``TeamPlant.native_dynamics()``).
        kind, curves: The envelope as :func:`toolkit.sim.inputs.envelope_table` gives it.
        every: Steps per record row.
        nominal: A model-based law's nominal terms
            (:meth:`toolkit.plant.nominal.NominalModel.native`), or ``None``.
    """

    def __init__(self, stream, work, iparams, dynamics, kind, curves, every, nominal=None):
        self.stream = stream
        self.nom = no_nominal() if nominal is None else nominal
        self.work, self.iparams = work, iparams
        self.every = int(every)
        # one set of observer arrays (and packet scratch) per link: a switching
        # topology has one per edge set, and the active one is passed to the kernels
        self._links = [self._link_arrays(stream, link) for link in stream.links]
        self.arrays, fpk = self._links[stream.active]
        nv, n, levels, m = stream.nv, stream.obs.n, self.arrays.pending.shape[1], stream.obs.m
        # the row, the slopes and the applied torque carry from block to block: shared
        self.scratch = (
            np.zeros(INPUT_ROWS * nv),
            np.zeros(nv),
            np.zeros(nv),
            fpk,
            np.zeros(1),
            np.zeros((1, n, levels, m)),
        )
        self.ref = (
            stream.F_flat,
            stream.offsets,
            stream.input_offsets,
            int(kind),
            curves,
            float(stream.h),
        )
        self.dyn = (int(dynamics.aba), int(dynamics.handle), dynamics.effort, float(dynamics.scale))
        self._dynamics = dynamics  # keeps the model handle alive

    @staticmethod
    def _link_arrays(stream, link) -> tuple[ObserverArrays, np.ndarray]:
        """One link's :class:`ObserverArrays` and the packet scratch of its read-outs
        (one per follower edge of its edge set)."""
        obs, ch = link.obs, link.channel
        fe, le = obs.follower_edges, obs.leader_edges
        n, m, E = obs.n, obs.m, len(fe.target)
        arrays = ObserverArrays(
            xi=np.ascontiguousarray(stream.xi, dtype=float),
            v=np.ascontiguousarray(stream.v, dtype=float),
            E_obs=stream.E_obs,
            E_leader=stream.E_leader,
            A_pow=obs.A_powers,
            S_pow=obs.S_powers,
            f_tgt=fe.target,
            f_w=obs.graph.d[fe.target],
            f_adv=obs.advance_f,
            f_src=ch.source,
            lag=ch.delay / ch.step,
            h=float(ch.step),
            history=ch.history,
            l_tgt=le.target,
            l_w=obs.graph.d[le.target],
            l_map=obs.leader_map,
            solve=np.ascontiguousarray(obs.zero_delay_solve, dtype=float),
            has_zero=bool(obs.has_zero_delay),
            ring=ch.buffer,
            pending=np.zeros((n, ch.levels, m)),
        )
        return arrays, np.zeros((1, E, ch.levels, m))

    def _obs(self) -> ObserverArrays:
        """The observer arrays with the stream's current state."""
        self.arrays = self.arrays._replace(
            xi=np.ascontiguousarray(self.stream.xi, dtype=float),
            v=np.ascontiguousarray(self.stream.v, dtype=float),
        )
        return self.arrays

    def observe(self, n_steps: int, rec_eta: np.ndarray, rec_v: np.ndarray) -> tuple[int, int]:
        """The observers at the next block's step times (into the channel and the record).

        At a switching instant the next link takes over first, from the estimates at
        the block's first step (as the Python path's stream switches).

        Returns:
            ``(k0, B)``: the block's first step and its number of steps.
        """
        st = self.stream
        if st.next_switch is not None and st.next_switch[0] <= st.k0:
            ring = self.arrays.ring
            st.eta = ring[st.k0 % ring.shape[0], :, 0].copy()
            if st.switch_if_due():
                self.arrays, fpk = self._links[st.active]
                self.scratch = (*self.scratch[:3], fpk, *self.scratch[4:])
        B = st.block_length(n_steps)
        S = 2 * B + 1
        m = st.obs.m
        self._v = (st.E_leader[:S].reshape(S * m, m) @ st.v).reshape(S, m)
        self._block = (st.k0, B)
        sc = self.scratch
        observe_steps(st.k0, B, self._obs(), self.every, self._v[0::2], rec_eta, rec_v, *sc[3:])
        return st.k0, B

    def run(self, j0: int, j1: int, rec: np.ndarray) -> tuple[int, int, int]:
        """Steps ``j0 .. j1 - 1`` of the observed block. Returns what :func:`run_steps`
        returns."""
        k0, _ = self._block
        return run_steps(
            j0,
            j1,
            k0,
            self.work,
            self.iparams,
            self._obs(),
            self.ref,
            self.dyn,
            self.every,
            rec,
            self.scratch,
            self.nom,
        )

    def start(self, rec: np.ndarray) -> tuple[int, int, int]:
        """Only the first stage of step 0 (call :meth:`observe` first)."""
        return self.run(-1, 0, rec)

    def finish_block(self) -> None:
        """Advance the observer state past the block (as the Python path's stream does)."""
        st = self.stream
        _, B = self._block
        S = 2 * B + 1
        st.xi, st.v = st.xi @ st.E_obs[S - 1].T, self._v[-1]
        ring = self.arrays.ring
        ring[st.k0 % ring.shape[0]] = self.arrays.pending  # the packet held back (observe_steps)
        if len(self._links) > 1:  # every link keeps every estimate, ready for a switch
            steps = st.k0 + np.arange(B + 1)
            block = ring[steps % ring.shape[0]]
            for arrays, _ in self._links:
                if arrays.ring is not ring:
                    arrays.ring[steps % arrays.ring.shape[0]] = block
        st.k0 += B
