"""Compiled RK4 stage of the closed loop (numba).

One call of :func:`stage` does the arithmetic between two forward-dynamics
calls: it stores the last acceleration into the RK4 slope table, forms the next
stage state (or combines the four slopes into the next step), evaluates every
follower's control law there (:func:`evaluate_laws`), saturates the torque and
scales it for the disturbed plant. At a step's first stage it also accumulates
the torque total variation and writes a record row. The forward dynamics itself
(Pinocchio ``aba``) is called from Python between stages, on views of the work
array.

A model-based law needs its nominal model at the stage state, which Python
evaluates: :func:`advance` forms the stage state, Python writes ``M_n, h_n`` into
the work array, and :func:`finish` does the rest. ``stage`` is both in one call;
:func:`stage_mid` is the same for stages 2-4, which record nothing: its fewer
arguments save about 0.35 µs of numba dispatch per call.

Whatever the law, these functions are compiled (and cached) once: the law's team
evaluator (``toolkit.control.laws.team``; the kernel compiled into the loop over
followers) is called through its address, or, for a law without one, the kernel
itself once per follower (:func:`evaluate_laws`, which takes it as a first-class
function, so that a larger compiled block can call it too). Every offset comes
from the integer parameters laid out by ``toolkit.control.laws.layout.pack_layout``;
the parameters (step, effort limits, gains, constants) are the work array's last
region.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from toolkit.control.laws.layout import (
    COMBINE,
    D_R,
    D_Z1,
    D_Z2,
    F_DIAG,
    F_INPUT,
    F_J0,
    F_NSTATE,
    F_P,
    F_STATE,
    FOLLOWER_COLS,
    H_CLOCK,
    H_K,
    H_LAW,
    H_M,
    H_N,
    H_NDIAG,
    H_NV,
    H_PARAMS,
    H_SAT_TIME,
    H_STATE_NORM,
    H_TAU_ABA,
    H_TAU_CMD,
    H_TAU_SAT,
    H_TAU_TV,
    H_TEAM,
    H_XS,
    HEADER,
    KA,
    KB,
    OK,
    P_H,
    P_HEADER,
    P_MAX_SAT,
    P_SCALE,
    PER_JOINT_SIGNALS,
    Q_R,
    R_KA,
    R_KB,
    R_Q,
    R_QD,
    R_QR,
    R_R,
    R_TAU,
    R_TAU_CMD,
    R_TAU_TV,
    R_Z1,
    R_Z2,
    REF_ROWS,
    STAGE2,
    STAGE3,
    STAGE4,
    START,
    PackedLayout,
)
from toolkit.control.laws.native import law_at, team_at
from toolkit.control.laws.team import barrier_crossed, follower_args

N_STANDARD = len(PER_JOINT_SIGNALS)
"""Per-joint record column blocks before the law's own signals."""


class StageBuffers:
    """The work array shared by Python (views for ``aba``) and the compiled stage.

    Args:
        packed: The team's layout and parameters (``layout.pack_layout``).

    Attributes:
        work: Float work array (see ``layout.WorkLayout``), the parameters included.
        fparams: View of the parameters in ``work``.
        iparams: Integer parameters.
        q, qd, qs, qds: Views of the state's and the stage state's ``q`` and ``q'``.
        tau_aba: View of the torque to pass to ``aba``.
        nominal: ``(start, p)`` of each follower's nominal block in ``work``.
    """

    def __init__(self, packed: PackedLayout) -> None:
        w = packed.work
        nv = int(packed.iparams[H_NV])
        self.work = np.zeros(w.size)
        self.work[w.params :] = packed.fparams
        self.fparams = self.work[w.params :]
        self.iparams = packed.iparams
        self.nv, self.m = nv, packed.m
        self.q, self.qd = self.work[:nv], self.work[nv : 2 * nv]
        self.qs, self.qds = self.work[w.xs : w.xs + nv], self.work[w.xs + nv : w.xs + 2 * nv]
        self.tau_aba = self.work[w.tau_aba : w.tau_aba + nv]
        self.nominal = tuple((start, p) for _, start, p in packed.nominal)


@njit(cache=True)
def _stage_time(which, work, ipar, h):
    """Time of the stage ``which`` [s] from the step counter."""
    k = work[ipar[H_CLOCK]]
    if which == STAGE2 or which == STAGE3:  # noqa: SIM109 - plain compares for numba
        return (k + 0.5) * h
    if which == STAGE4:
        return (k + 1.0) * h
    return k * h


@njit(cache=True)
def evaluate_laws(law, t, slot, work, iparams, inputs):
    """Evaluate every follower's law at the stage state; slopes into slot ``slot``.

    The generic path: the kernel is called once per follower (a law's team evaluator,
    ``toolkit.control.laws.team``, is the same loop with the kernel compiled in).

    Args:
        law: The law kernel, a first-class function (``LawFunction``).
        t: Stage time [s].
        slot: RK4 slope row (0-3) that receives the state derivatives.
        work, iparams: From :class:`StageBuffers`.
        inputs: The input row of this stage: each follower's (10, p) block of
            references and envelope values. Shape (10 nv,).

    Returns:
        ``OK``, or the flat joint whose ``Z1`` is on or beyond its barrier (for a law
        with a barrier; the laws after it are then not evaluated).
    """
    for i in range(iparams[H_N]):
        code = barrier_crossed(i, work, iparams, inputs)
        if code != OK:
            return code
        a = follower_args(i, slot, work, iparams, inputs)
        law(t, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11])
    return OK


@njit(cache=True)
def _evaluate(t, slot, work, iparams, inputs):
    """The team evaluator when the law has one, else the generic path."""
    team = iparams[H_TEAM]
    if team != 0:
        return team_at(team)(t, slot, work, iparams, inputs)
    return evaluate_laws(law_at(iparams[H_LAW]), t, slot, work, iparams, inputs)


@njit(cache=True)
def advance(which, work, iparams, qdd):
    """Store ``qdd`` as the previous stage's slope and form the stage state.

    Args:
        which: One of ``COMBINE, STAGE2, STAGE3, STAGE4, START``.
        work, iparams: From :class:`StageBuffers`.
        qdd: Acceleration [rad/s²] the plant returned for the previous stage. Shape (nv,).

    Returns:
        ``OK``, or ``-2 - c`` when the combined state of joint ``c`` is non-finite.
    """
    n = iparams[H_N]
    nv = iparams[H_NV]
    m = iparams[H_M]
    h = work[iparams[H_PARAMS] + P_H]
    X = work[:m]
    Xs = work[iparams[H_XS] : iparams[H_XS] + m]
    K = work[iparams[H_K] : iparams[H_K] + 4 * m]
    if which == COMBINE:
        for c in range(nv):
            K[3 * m + nv + c] = qdd[c]
        s6 = h / 6.0
        for i in range(m):
            X[i] += s6 * (K[i] + 2.0 * K[m + i] + 2.0 * K[2 * m + i] + K[3 * m + i])
        for c in range(2 * nv):
            if not np.isfinite(X[c]):
                return -2 - (c % nv)
        for i in range(n):  # the state, reported on the follower's first joint
            row = HEADER + i * FOLLOWER_COLS
            s0 = 2 * nv + iparams[row + F_STATE]
            for k in range(iparams[row + F_NSTATE]):
                if not np.isfinite(X[s0 + k]):
                    return -2 - iparams[row + F_J0]
        work[iparams[H_CLOCK]] += 1.0
        for i in range(m):
            Xs[i] = X[i]
    elif which == START:
        for i in range(m):
            Xs[i] = X[i]
    else:
        prev = which - 1
        for c in range(nv):
            K[prev * m + nv + c] = qdd[c]
        a = h if which == STAGE4 else 0.5 * h
        for i in range(m):
            Xs[i] = X[i] + a * K[prev * m + i]
    return OK


@njit(cache=True)
def _laws_and_torque(which, work, iparams, inputs):
    """Evaluate the laws at the stage state and apply the torque; see :func:`stage`."""
    code = laws_checked(which, work, iparams, inputs)
    if code != OK:
        return code
    _apply_torque(which, stage_slot(which), work, iparams)
    return OK


@njit(cache=True)
def stage_slot(which):
    """RK4 slope row (0-3) a stage's derivatives go to."""
    return 0 if which == COMBINE or which == START else which  # noqa: SIM109


@njit(cache=True)
def laws_checked(which, work, iparams, inputs):
    """Evaluate the laws at the stage state (the torque command and the state slopes).

    At a first stage (``COMBINE``, ``START``) it also checks that the command and each
    follower's state are finite and stores the state norms. Returns what :func:`stage`
    returns.
    """
    n = iparams[H_N]
    nv = iparams[H_NV]
    h = work[iparams[H_PARAMS] + P_H]
    slot = stage_slot(which)
    code = _evaluate(_stage_time(which, work, iparams, h), slot, work, iparams, inputs)
    if code != OK:
        return code
    xs = iparams[H_XS]
    tau_cmd = work[iparams[H_TAU_CMD] : iparams[H_TAU_CMD] + nv]
    state_norm = work[iparams[H_STATE_NORM] : iparams[H_STATE_NORM] + n]
    if slot == 0:  # nothing non-finite reaches a record row
        for c in range(nv):
            if not np.isfinite(tau_cmd[c]):
                return -2 - c
        for i in range(n):
            r0 = HEADER + i * FOLLOWER_COLS
            s0 = xs + 2 * nv + iparams[r0 + F_STATE]
            acc = 0.0
            for k in range(iparams[r0 + F_NSTATE]):
                acc += work[s0 + k] * work[s0 + k]
            if not np.isfinite(acc):
                return -2 - iparams[r0 + F_J0]
            state_norm[i] = np.sqrt(acc)
    return OK


@njit(cache=True)
def finish(which, work, iparams, RE, s, rec, row):
    """Evaluate the laws at the stage state, saturate, record; see :func:`stage`."""
    inputs = RE[s]
    code = _laws_and_torque(which, work, iparams, inputs)
    if code != OK:
        return code
    return after_first_stage(which, work, iparams, inputs, rec, row)


@njit(cache=True)
def after_first_stage(which, work, iparams, inputs, rec, row):
    """A first stage's bookkeeping once the torque is applied: the record row (if
    ``row >= 0``) and, after ``COMBINE``, the saturation timers; see :func:`stage`."""
    first = which in (COMBINE, START)
    if first and row >= 0:
        record_row(rec[row], work, iparams, inputs)
    if which == COMBINE:
        return count_saturation(work, iparams)
    return OK


@njit(cache=True)
def _apply_torque(which, slot, work, iparams):
    """q-slope of this stage, saturation, total variation and the torque for ``aba``."""
    nv = iparams[H_NV]
    m = iparams[H_M]
    p0 = iparams[H_PARAMS]
    scale = work[p0 + P_SCALE]
    xs = iparams[H_XS]
    k = iparams[H_K] + slot * m
    cmd = iparams[H_TAU_CMD]
    sat = iparams[H_TAU_SAT]
    tv = iparams[H_TAU_TV]
    aba = iparams[H_TAU_ABA]
    for c in range(nv):
        work[k + c] = work[xs + nv + c]
        t = work[cmd + c]
        e = work[p0 + P_HEADER + c]
        t = e if t > e else (-e if t < -e else t)
        if slot == 0:
            if which == COMBINE:
                work[tv + c] += abs(t - work[sat + c])
            work[sat + c] = t
        work[aba + c] = t * scale


@njit(cache=True)
def record_row(r, work, iparams, inputs):
    """Write one record row (see ``layout.PER_JOINT_SIGNALS``)."""
    n = iparams[H_N]
    nv = iparams[H_NV]
    ndiag = iparams[H_NDIAG]
    xs = iparams[H_XS]
    cmd = iparams[H_TAU_CMD]
    sat = iparams[H_TAU_SAT]
    tv = iparams[H_TAU_TV]
    for i in range(n):
        row = HEADER + i * FOLLOWER_COLS
        j0 = iparams[row + F_J0]
        p = iparams[row + F_P]
        inp = iparams[row + F_INPUT]
        dg = iparams[row + F_DIAG]
        for j in range(p):
            c = j0 + j
            r[R_Q * nv + c] = work[xs + c]
            r[R_QD * nv + c] = work[xs + nv + c]
            r[R_QR * nv + c] = inputs[inp + Q_R * p + j]
            r[R_Z1 * nv + c] = work[dg + D_Z1 * p + j]
            r[R_Z2 * nv + c] = work[dg + D_Z2 * p + j]
            r[R_R * nv + c] = work[dg + D_R * p + j]
            r[R_TAU_CMD * nv + c] = work[cmd + c]
            r[R_TAU * nv + c] = work[sat + c]
            r[R_TAU_TV * nv + c] = work[tv + c]
            r[R_KA * nv + c] = inputs[inp + (REF_ROWS + KA) * p + j]
            r[R_KB * nv + c] = inputs[inp + (REF_ROWS + KB) * p + j]
            for e in range(3, ndiag):
                r[(N_STANDARD + e - 3) * nv + c] = work[dg + e * p + j]
    base = (N_STANDARD + ndiag - 3) * nv
    for i in range(n):
        r[base + i] = work[iparams[H_STATE_NORM] + i]


@njit(cache=True)
def count_saturation(work, iparams):
    """Advance each joint's saturation timer; ``-2 - nv - c`` for the first one too long."""
    nv = iparams[H_NV]
    p0 = iparams[H_PARAMS]
    h = work[p0 + P_H]
    max_sat = work[p0 + P_MAX_SAT]
    cmd = iparams[H_TAU_CMD]
    st = iparams[H_SAT_TIME]
    first = -1
    for c in range(nv):  # every counter advances before the first one is reported
        if abs(work[cmd + c]) > work[p0 + P_HEADER + c]:
            work[st + c] += h
            if work[st + c] > max_sat and first < 0:
                first = c
        else:
            work[st + c] = 0.0
    if first >= 0:
        work[st + first] = 0.0
        return -2 - nv - first
    return OK


@njit(cache=True)
def stage(which, work, iparams, qdd, RE, s, rec, row):
    """Advance the RK4 bookkeeping by one stage and evaluate the laws there.

    Args:
        which: One of ``COMBINE, STAGE2, STAGE3, STAGE4, START``.
        work, iparams: From :class:`StageBuffers`.
        qdd: Acceleration [rad/s²] returned by the plant for the previous stage. Shape (nv,).
        RE: Input rows of the block, one per half step. Shape (2B+1, 10 nv).
        s: Half-step index of this stage within the block.
        rec: Record rows. Shape (rows, record width).
        row: Record row to write at a first stage, or -1.

    Returns:
        ``OK`` (-1) on success; ``c >= 0``: joint ``c`` reached its barrier;
        ``-2 - c``: the state of joint ``c`` became non-finite;
        ``-2 - nv - c``: joint ``c`` has been saturated longer than ``max_saturation``
        (its counter is reset, the step is complete and may be continued).
    """
    code = advance(which, work, iparams, qdd)
    if code != OK:
        return code
    return finish(which, work, iparams, RE, s, rec, row)


@njit(cache=True)
def stage_mid(which, work, iparams, qdd, RE, s):
    """:func:`stage` for ``STAGE2, STAGE3, STAGE4``, which write no record row."""
    code = advance(which, work, iparams, qdd)
    if code != OK:
        return code
    return _laws_and_torque(which, work, iparams, RE[s])


@njit(cache=True)
def evaluate_at(t, work, iparams, inputs):
    """Every follower's law at the stage state held in ``work``, slopes into slot 0.

    For drivers other than :func:`stage` (e.g. a simulator that holds the torque over
    its own step). Returns what :func:`evaluate_laws` returns.
    """
    return _evaluate(t, 0, work, iparams, inputs)


HOT_PATH_MODULES = (
    "toolkit.sim.kernels",
    "toolkit.sim.delay_line",
    "toolkit.sim.inputs",
    "toolkit.control.observer",
    "toolkit.control.laws.layout",
    "toolkit.control.laws.blf",
    "toolkit.control.laws.rbf",
)
"""Modules whose numba kernels a run on the Python ``aba`` path compiles (those missing
are skipped); the built-in laws' modules are added by :func:`compiled_cache_ready`."""

NATIVE_ENTRY_POINTS = (
    ("toolkit.sim.native_block", "observe_steps"),
    ("toolkit.sim.native_block", "run_steps"),
)
"""The kernels a run on the native path calls from Python (everything else it runs is
compiled into them)."""

NOT_ON_THE_RUN_PATH = frozenset({"evaluate_at"})
"""Cached kernels of :data:`HOT_PATH_MODULES` that a run never calls (the bench does)."""


def compiled_cache_ready(native: bool | None = None) -> bool:
    """True when numba's on-disk cache holds every kernel of the hot path for this source.

    False means the next run compiles them first (about half a minute on the Python
    ``aba`` path, a minute on the native path). Reads only the cache index files of the
    ``cache=True`` kernels: on the Python ``aba`` path those of
    :data:`HOT_PATH_MODULES` and of the built-in laws (their team evaluators are made on
    first use and are not counted), on the native path those of
    :data:`NATIVE_ENTRY_POINTS` and of the built-in laws. If numba's cache layout is not
    what this expects, it answers True (nothing to announce) rather than guess.

    Args:
        native: Which path to ask about; default the path this process runs
            (:func:`toolkit.plant.native.dynamics_path`).
    """
    import importlib

    from toolkit.control.laws import BUILTIN_LAWS, get_law

    if native is None:
        from toolkit.plant.native import NATIVE, dynamics_path

        native = dynamics_path() == NATIVE
    laws = [get_law(n).kernel.py_func.__module__ for n in BUILTIN_LAWS]
    names = laws if native else [*HOT_PATH_MODULES, *laws]

    def dispatched(k) -> bool:
        """A kernel a run calls from Python: not a helper inlined into its callers (it
        never gets a cache entry of its own), not a bench-only entry point."""
        inlined = getattr(k, "targetoptions", {}).get("inline") == "always"
        return not inlined and k.py_func.__name__ not in NOT_ON_THE_RUN_PATH

    try:
        kernels = []
        for name in names:
            try:
                module = importlib.import_module(name)
            except ImportError:
                continue
            kernels += [
                k
                for k in vars(module).values()
                if hasattr(getattr(k, "_cache", None), "_cache_file")
                and hasattr(k, "py_func")
                and k.py_func.__module__ == name
                and dispatched(k)
            ]
        if native:
            kernels += [getattr(importlib.import_module(m), f) for m, f in NATIVE_ENTRY_POINTS]
        return all(kernel_cached(k) for k in kernels)
    except Exception:  # numba internals changed: nothing to announce
        return True


def kernel_cached(kernel: Any) -> bool:
    """True when numba's on-disk cache holds code of ``kernel`` (a ``cache=True``
    dispatcher) for this source: reads its cache index only. Raises when numba's cache
    layout is not what this expects (a caller answers for itself)."""
    return bool(kernel._cache._cache_file._load_index())
