"""The flat-array layout shared by the laws and the compiled simulation stage.

This module is the one place where rows, columns and offsets of the flat arrays
are defined. A law kernel reads its inputs by the row constants below; the
simulation's stage kernel (``toolkit.sim.kernels``) finds each follower's slices
through the integer table :func:`pack_layout` builds; the record columns and the
fault codes the stage returns are defined here too.

Per follower and per evaluation a law sees (shapes for a follower of p joints):

* ``ref`` (4, p): rows :data:`Q_R`, :data:`DQ_R`, :data:`DDQ_R`, :data:`DDDQ_R`;
* ``env`` (6, p): rows :data:`KA`, :data:`KB`, :data:`DKA`, :data:`DKB`,
  :data:`DDKA`, :data:`DDKB` (``-ka < Z1 < kb``);
* ``nominal`` (p + 1, p): ``M_n`` in rows ``0 .. p-1``, ``h_n = C_n q' + g_n`` in row
  :func:`nominal_h_row` ``= p``; (0, p) for a model-free law;
* ``diag`` (n_diag, p): rows :data:`D_Z1`, :data:`D_Z2`, :data:`D_R`, then the law's
  own signals in the order it declares them.

In the stage's input block (one row per half step), follower i's ``ref`` and
``env`` are one contiguous (10, p) block: ref rows then env rows.

The compiled kernels read these constants at compile time, and numba's disk
cache does not notice when an imported module changes: after editing a constant
here, delete the ``__pycache__`` folders of ``toolkit/control/laws`` and
``toolkit/sim`` (or touch the kernels' files).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

# ------------------------------------------------------------------ what a law reads and writes
Q_R, DQ_R, DDQ_R, DDDQ_R = range(4)
"""Rows of ``ref``: ``q_r`` [rad], ``q_r'`` [rad/s], ``q_r''`` [rad/s²], ``q_r'''`` [rad/s³]."""
REF_ROWS = 4
KA, KB, DKA, DKB, DDKA, DDKB = range(6)
"""Rows of ``env``: ``ka, kb`` [rad], ``ka', kb'`` [rad/s], ``ka'', kb''`` [rad/s²]."""
ENV_ROWS = 6
INPUT_ROWS = REF_ROWS + ENV_ROWS
"""Rows of a follower's input block: ``ref`` then ``env``."""
D_Z1, D_Z2, D_R = range(3)
"""Rows of ``diag`` every law writes: ``Z1 = q - q_r`` [rad], ``Z2 = q' - r`` [rad/s] and
``r`` [rad/s]."""
STANDARD_SIGNALS = ("Z1", "Z2", "r")
"""Names of the standard ``diag`` rows."""


@njit(cache=True)
def nominal_h_row(p: int) -> int:
    """Row of ``h_n`` in a ``nominal`` block of a p-joint follower (rows before it are ``M_n``)."""
    return p


# ------------------------------------------------------------------ the stage
COMBINE, STAGE2, STAGE3, STAGE4, START = range(5)
"""Stage codes: combine the four RK4 slopes into the next step (then evaluate its
first stage), form stage 2, 3 or 4, or evaluate the first stage of the first step."""

OK = -1
"""Stage return code: success. ``c >= 0``: flat joint ``c`` reached its barrier;
``-2 - c``: the state of joint ``c`` became non-finite; ``-2 - nv - c``: joint ``c``
was saturated longer than allowed (see :func:`decode_fault`)."""

# integer parameters: header, then one row of FOLLOWER_COLS per follower
(
    H_N,
    H_NV,
    H_M,
    H_LAW,
    H_BARRIER,
    H_NDIAG,
    H_SIZE,
    H_XS,
    H_K,
    H_TAU_ABA,
    H_TAU_CMD,
    H_TAU_SAT,
    H_TAU_TV,
    H_SAT_TIME,
    H_STATE_NORM,
    H_CLOCK,
    H_PARAMS,
    H_TEAM,
) = range(18)
"""Header of the integer parameters: followers, joints, length ``m`` of the state
``[q, q', state]``, law kernel address, barrier flag, diag rows, work length, the
offsets of the work regions (see :class:`WorkLayout`; ``x`` is at 0), and the
address of the law's team evaluator (0 for none: the kernel is called per follower)."""
HEADER = 18
(
    F_J0,
    F_P,
    F_STATE,
    F_NSTATE,
    F_GAINS,
    F_NGAINS,
    F_CONSTS,
    F_CROWS,
    F_CCOLS,
    F_INPUT,
    F_DIAG,
    F_NOMINAL,
    F_NROWS,
    F_SCRATCH,
    F_NSCRATCH,
) = range(15)
"""Columns of a follower's row: first flat joint, joints p, offset and length of
its state (within the state part of ``X``), offset and rows of its gains (in the
work array's parameters), offset, rows and columns of its constants (idem;
followers with equal gains or constants share one block), offset of its input
block (in an input row), offsets of its diag block, its nominal block (rows:
p + 1 or 0) and its scratch (length; one region shared by all) in the work array."""
FOLLOWER_COLS = 15

P_H, P_SCALE, P_MAX_SAT = range(3)
"""The parameters (the work array's last region, from ``H_PARAMS``): step [s],
torque scale ``1 / (1 - f)``, longest saturation [s]; then the effort limits (nv),
then the followers' gains and constants. One float array carries both, so that a
stage call passes one array fewer."""
P_HEADER = 3

# ------------------------------------------------------------------ the record
PER_JOINT_SIGNALS = ("q", "qd", "q_r", "Z1", "Z2", "r", "tau_cmd", "tau", "tau_tv", "ka", "kb")
"""Per-joint record columns the stage writes, in order; each takes nv columns. The
law's own signals follow (nv columns each), then ``W_norm`` (one per follower)."""
(
    R_Q,
    R_QD,
    R_QR,
    R_Z1,
    R_Z2,
    R_R,
    R_TAU_CMD,
    R_TAU,
    R_TAU_TV,
    R_KA,
    R_KB,
) = range(len(PER_JOINT_SIGNALS))
"""Record column blocks: block ``k`` holds columns ``k nv .. (k + 1) nv - 1``."""


def record_width(nv: int, n: int, n_extra: int) -> int:
    """Columns of a record row: the per-joint signals, the law's own signals, ``W_norm``."""
    return (len(PER_JOINT_SIGNALS) + n_extra) * nv + n


class WorkLayout(NamedTuple):
    """Offsets of the regions of the stage's float work array.

    Attributes:
        x: State ``[q, q', state]`` (length m).
        xs: Stage state (m).
        k: The four RK4 slopes, shape (4, m).
        tau_aba: Torque passed to the forward dynamics [N·m] (nv).
        tau_cmd: Law output before saturation [N·m] (nv).
        tau_sat: Applied torque [N·m] (nv).
        tau_tv: Cumulative total variation of the applied torque [N·m] (nv).
        diag: Diag blocks, follower i's (n_diag, p) at ``diag + n_diag j0_i``.
        nominal: Nominal blocks, follower i's (p + 1, p) when the law needs them.
        scratch: The laws' scratch, shared by the followers (a law's scratch is live
            during its own call only).
        sat_time: Time each joint has been saturated [s] (nv).
        state_norm: Norm of each follower's state (n).
        clock: Steps completed (one float).
        params: The parameters (see :data:`P_H`), read-only.
        size: Total length.
    """

    x: int
    xs: int
    k: int
    tau_aba: int
    tau_cmd: int
    tau_sat: int
    tau_tv: int
    diag: int
    nominal: int
    scratch: int
    sat_time: int
    state_norm: int
    clock: int
    params: int
    size: int


class FollowerSlots(NamedTuple):
    """Sizes of one follower's law data.

    Attributes:
        j0: First flat joint.
        p: Joints.
        gains: Gains, shape (n_gains, p).
        consts: The law's constants, 2-D.
        n_state: Length of its adaptive state.
        n_scratch: Length of its scratch.
    """

    j0: int
    p: int
    gains: np.ndarray
    consts: np.ndarray
    n_state: int
    n_scratch: int


class PackedLayout(NamedTuple):
    """Everything the stage needs to find its data.

    Attributes:
        iparams: Header and follower rows. Shape (HEADER + n FOLLOWER_COLS,), int64.
        fparams: The parameters, copied into the work array at ``work.params``.
            Shape (P_HEADER + nv + gains + constants,).
        work: Offsets of the work array.
        m: Length of ``[q, q', state]``.
        input_width: Length of one input row (10 nv).
        nominal: ``(follower, start, p)`` of each nominal block in the work array.
    """

    iparams: np.ndarray
    fparams: np.ndarray
    work: WorkLayout
    m: int
    input_width: int
    nominal: tuple[tuple[int, int, int], ...]


def pack_layout(
    followers: Sequence[FollowerSlots],
    input_offsets: Sequence[int],
    *,
    law_address: int,
    team_address: int = 0,
    barrier: bool,
    n_diag: int,
    nominal: bool,
    effort: np.ndarray,
    h: float,
    scale: float,
    max_saturation: float,
) -> PackedLayout:
    """Lay out a team's law data for the stage.

    Args:
        followers: One entry per follower, in follower order (flat joints contiguous).
        input_offsets: Offset of each follower's (10, p) input block within an input row.
        law_address: The law kernel's address (``native.law_address``).
        team_address: Its team evaluator's address (``native.team_address``), or 0.
        barrier: Whether the stage stops at a barrier crossing.
        n_diag: Rows of each diag block (3 standard + the law's own signals).
        nominal: Whether each follower gets a nominal block.
        effort: Effort limits [N·m]. Shape (nv,).
        h: Step [s].
        scale: Torque scale ``1 / (1 - f)``.
        max_saturation: Longest saturation before a fault [s] (``inf`` for none).
    """
    n = len(followers)
    nv = sum(f.p for f in followers)
    n_state = sum(f.n_state for f in followers)
    m = 2 * nv + n_state
    n_nominal = sum((f.p + 1) * f.p for f in followers) if nominal else 0
    n_scratch = max((f.n_scratch for f in followers), default=0)  # shared: live during one call
    fparams, placed = _pack_params(followers, nv, effort, h, scale, max_saturation)
    work = _work_regions(m, nv, n, n_diag, n_nominal, n_scratch, fparams.size)
    ipar = np.zeros(HEADER + n * FOLLOWER_COLS, dtype=np.int64)
    ipar[:HEADER] = (
        n,
        nv,
        m,
        law_address,
        int(barrier),
        n_diag,
        work.size,
        work.xs,
        work.k,
        work.tau_aba,
        work.tau_cmd,
        work.tau_sat,
        work.tau_tv,
        work.sat_time,
        work.state_norm,
        work.clock,
        work.params,
        team_address,
    )
    spans = _follower_rows(ipar, followers, placed, input_offsets, work, n_diag, nominal)
    return PackedLayout(ipar, fparams, work, m, INPUT_ROWS * nv, spans)


def _pack_params(
    followers: Sequence[FollowerSlots],
    nv: int,
    effort: np.ndarray,
    h: float,
    scale: float,
    max_saturation: float,
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The parameter array and, per follower, the offsets of its gains and constants in it.

    Identical gain or constant blocks are stored once.
    """
    blocks = [np.array([h, scale, max_saturation]), np.asarray(effort, dtype=float)]
    fo = P_HEADER + nv
    stored: dict[tuple, int] = {}  # identical gain or constant blocks are stored once

    def place(block: np.ndarray) -> int:
        nonlocal fo
        key = (block.shape, block.tobytes())
        if key not in stored:
            stored[key] = fo
            blocks.append(block.ravel())
            fo += block.size
        return stored[key]

    placed = [
        (place(np.ascontiguousarray(f.gains, float)), place(np.ascontiguousarray(f.consts, float)))
        for f in followers
    ]
    return np.concatenate(blocks), placed


def _work_regions(
    m: int, nv: int, n: int, n_diag: int, n_nominal: int, n_scratch: int, n_params: int
) -> WorkLayout:
    """The offsets of the work array's regions, one after the other."""
    regions = {}
    size = 0
    for name, length in (
        ("x", m),
        ("xs", m),
        ("k", 4 * m),
        ("tau_aba", nv),
        ("tau_cmd", nv),
        ("tau_sat", nv),
        ("tau_tv", nv),
        ("diag", n_diag * nv),
        ("nominal", n_nominal),
        ("scratch", n_scratch),
        ("sat_time", nv),
        ("state_norm", n),
        ("clock", 1),
        ("params", n_params),
    ):
        regions[name] = size
        size += length
    return WorkLayout(**regions, size=size)


def _follower_rows(
    ipar: np.ndarray,
    followers: Sequence[FollowerSlots],
    placed: Sequence[tuple[int, int]],
    input_offsets: Sequence[int],
    work: WorkLayout,
    n_diag: int,
    nominal: bool,
) -> tuple[tuple[int, int, int], ...]:
    """Fill each follower's row of ``ipar``; return the nominal blocks' spans."""
    so = no = 0
    spans = []
    for i, (f, (g0, c0)) in enumerate(zip(followers, placed, strict=True)):
        nom_rows = f.p + 1 if nominal else 0
        row = HEADER + i * FOLLOWER_COLS
        ipar[row : row + FOLLOWER_COLS] = (
            f.j0,
            f.p,
            so,
            f.n_state,
            work.params + g0,
            f.gains.shape[0],
            work.params + c0,
            f.consts.shape[0],
            f.consts.shape[1],
            input_offsets[i],
            work.diag + n_diag * f.j0,
            work.nominal + no,
            nom_rows,
            work.scratch,
            f.n_scratch,
        )
        if nominal:
            spans.append((i, work.nominal + no, f.p))
        so += f.n_state
        no += nom_rows * f.p
    return tuple(spans)


def decode_fault(code: int, nv: int) -> tuple[str, int]:
    """``(kind, flat joint)`` of a stage return code other than :data:`OK`.

    ``kind`` is ``"barrier"``, ``"non_finite"`` or ``"saturation"``.
    """
    if code >= 0:
        return "barrier", code
    if -2 - code < nv:
        return "non_finite", -2 - code
    return "saturation", -2 - nv - code
