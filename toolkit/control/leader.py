"""Virtual leader as a linear exosystem, eq. (2): ``v' = S v``, ``q_leader = F v``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from toolkit.errors import LeaderError

_IMAG_TOL = 1e-9
_SIMPLE_TOL = 1e-7


@dataclass(frozen=True)
class Exosystem:
    """Linear exosystem ``v' = S v`` with ``v(0) = v0``.

    Validated for Assumption 3: every eigenvalue of ``S`` lies on the imaginary
    axis and is simple, so that ``v`` stays bounded and does not vanish.

    Attributes:
        S: System matrix [1/s]. Shape (m, m).
        v0: Initial state. Shape (m,).
    """

    S: np.ndarray
    v0: np.ndarray
    eigenvalues: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        S = np.array(self.S, dtype=float)
        v0 = np.array(self.v0, dtype=float).reshape(-1)
        if S.ndim != 2 or S.shape[0] != S.shape[1]:
            raise LeaderError(f"S must be a square matrix, got shape {S.shape}")
        if v0.shape != (S.shape[0],):
            raise LeaderError(f"v0 must have shape ({S.shape[0]},) to match S, got {v0.shape}")
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(v0))):
            raise LeaderError("S and v0 must be finite")
        eig = np.linalg.eigvals(S)
        if np.any(np.abs(eig.real) > _IMAG_TOL * max(1.0, np.abs(eig).max())):
            raise LeaderError(
                f"Assumption 3 fails: S has eigenvalues off the imaginary axis {eig.tolist()}; "
                "use a skew-symmetric S (pure oscillators and constants)",
                eigenvalues=eig,
            )
        gaps = np.abs(eig[:, None] - eig[None, :]) + np.eye(len(eig))
        if np.any(gaps < _SIMPLE_TOL):
            raise LeaderError(
                f"Assumption 3 fails: S has repeated eigenvalues {eig.tolist()}; "
                "give each frequency one oscillator and keep one constant state",
                eigenvalues=eig,
            )
        S.setflags(write=False)
        v0.setflags(write=False)
        object.__setattr__(self, "S", S)
        object.__setattr__(self, "v0", v0)
        object.__setattr__(self, "eigenvalues", eig)

    @property
    def m(self) -> int:
        """Leader state dimension."""
        return self.S.shape[0]

    def transition(self, dt: float) -> np.ndarray:
        """State transition ``e^{S dt}``. Shape (m, m)."""
        return scipy.linalg.expm(self.S * dt)

    def state(self, t: float | np.ndarray) -> np.ndarray:
        """Leader state ``v(t) = e^{S t} v0``. Shape (m,) or (len(t), m)."""
        t_arr = np.asarray(t, dtype=float)
        if t_arr.ndim == 0:
            return self.transition(float(t_arr)) @ self.v0
        return np.stack([self.transition(float(ti)) @ self.v0 for ti in t_arr])


def sinusoid_leader(
    amplitude: Sequence[float],
    omega: Sequence[float] | float,
    phase: Sequence[float],
    bias: Sequence[float],
) -> tuple[Exosystem, np.ndarray]:
    """Build ``S``, ``F`` and ``v(0)`` for per-joint sinusoids.

    Joint ``k`` follows ``amplitude[k] sin(omega[k] t + phase[k]) + bias[k]``. One
    oscillator pair is created per distinct non-zero frequency, plus one constant
    state when any bias is non-zero, so ``S`` has simple eigenvalues.

    Args:
        amplitude: Per-joint amplitudes [rad]. Shape (p,).
        omega: Per-joint angular frequencies [rad/s], or one for all. Shape (p,).
        phase: Per-joint phases [rad]. Shape (p,).
        bias: Per-joint offsets [rad]. Shape (p,).

    Returns:
        The exosystem and the output map ``F``, shape (p, m).
    """
    amplitude = np.asarray(amplitude, dtype=float).reshape(-1)
    p = amplitude.size
    omega = np.broadcast_to(np.asarray(omega, dtype=float), (p,)).copy()
    phase = np.broadcast_to(np.asarray(phase, dtype=float), (p,)).copy()
    bias = np.broadcast_to(np.asarray(bias, dtype=float), (p,)).copy()
    if np.any(omega < 0) or not np.all(np.isfinite(omega)):
        raise LeaderError(f"frequencies must be finite and >= 0, got {omega.tolist()}")
    freqs: list[float] = []
    for w, a in zip(omega, amplitude, strict=True):
        if w > 0 and a != 0 and not any(abs(w - f) < 1e-12 for f in freqs):
            freqs.append(float(w))
    has_const = bool(np.any(bias != 0) or np.any((omega == 0) & (amplitude != 0)))
    m = 2 * len(freqs) + int(has_const)
    if m == 0:
        raise LeaderError("the leader is identically zero: give a non-zero amplitude or bias")
    S, v0 = _oscillators(freqs, m)
    F = _sinusoid_outputs(amplitude, omega, phase, bias, freqs, has_const, m)
    if has_const:
        v0[m - 1] = 1.0
    return Exosystem(S, v0), F


def _oscillators(freqs: Sequence[float], m: int) -> tuple[np.ndarray, np.ndarray]:
    """``S`` (m, m) and ``v0`` (m,) with one ``(sin wt, cos wt)`` pair per frequency.

    The states after the pairs (a constant state) are left zero for the caller.
    """
    S = np.zeros((m, m))
    v0 = np.zeros(m)
    for k, w in enumerate(freqs):
        # state pair (sin wt, cos wt): d/dt sin = w cos, d/dt cos = -w sin
        S[2 * k, 2 * k + 1] = w
        S[2 * k + 1, 2 * k] = -w
        v0[2 * k + 1] = 1.0
    return S, v0


def _sinusoid_outputs(
    amplitude: np.ndarray,
    omega: np.ndarray,
    phase: np.ndarray,
    bias: np.ndarray,
    freqs: Sequence[float],
    has_const: bool,
    m: int,
) -> np.ndarray:
    """The output map ``F`` (p, m) of :func:`sinusoid_leader`."""
    p = amplitude.size
    F = np.zeros((p, m))
    for j in range(p):
        if omega[j] > 0 and amplitude[j] != 0:
            k = next(i for i, f in enumerate(freqs) if abs(f - omega[j]) < 1e-12)
            # a sin(wt + phi) = a cos(phi) sin(wt) + a sin(phi) cos(wt)
            F[j, 2 * k] = amplitude[j] * np.cos(phase[j])
            F[j, 2 * k + 1] = amplitude[j] * np.sin(phase[j])
        if has_const:
            const = bias[j] + (amplitude[j] * np.sin(phase[j]) if omega[j] == 0 else 0.0)
            F[j, m - 1] = const
    return F


class LeaderLimitError(LeaderError):
    """A posture leader would leave a follower's joint limits (less the margin).

    Attributes:
        follower: Follower index (0-based).
        follower_name: Follower name (or ``"follower <i>"``).
        joint: Joint index within the follower (0-based).
        joint_name: Joint name (or ``"joint <k>"``).
        low: Lowest leader value ``nominal − |amplitude|`` [rad].
        high: Highest leader value ``nominal + |amplitude|`` [rad].
        lower: Joint lower limit [rad].
        upper: Joint upper limit [rad].
        margin: Required clearance from the limits [rad].
    """

    def __init__(
        self,
        message: str,
        *,
        follower: int,
        follower_name: str,
        joint: int,
        joint_name: str,
        low: float,
        high: float,
        lower: float,
        upper: float,
        margin: float,
    ) -> None:
        self.follower = follower
        self.follower_name = follower_name
        self.joint = joint
        self.joint_name = joint_name
        self.low = low
        self.high = high
        self.lower = lower
        self.upper = upper
        self.margin = margin
        super().__init__(message)


def _per_joint_values(value, sizes: Sequence[int], what: str) -> list[np.ndarray]:
    """Scalar, one per follower, or one list per follower -> one array (p_i,) per follower."""
    n = len(sizes)
    if np.isscalar(value):
        return [np.full(p, float(value)) for p in sizes]
    value = list(value)
    if len(value) != n:
        raise LeaderError(
            f"{what}: give a number, one per follower ({n}) or one list per follower, "
            f"got {len(value)} entries"
        )
    out = []
    for i, (v, p) in enumerate(zip(value, sizes, strict=True)):
        arr = np.full(p, float(v)) if np.isscalar(v) else np.asarray(v, dtype=float)
        if arr.shape != (p,):
            raise LeaderError(
                f"{what}[{i}]: give one value per joint of follower {i} ({p}), got shape "
                f"{arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise LeaderError(f"{what}[{i}]: values must be finite, got {arr.tolist()}")
        out.append(arr)
    return out


def posture_leader(
    nominal: Sequence[Sequence[float]],
    amplitude: float | Sequence,
    omega: float | Sequence,
    lower: Sequence[Sequence[float]] | None = None,
    upper: Sequence[Sequence[float]] | None = None,
    margin: float = 0.0,
    *,
    phase: float | Sequence = 0.0,
    velocity: Sequence[Sequence[float]] | None = None,
    names: Sequence[str] | None = None,
    joint_names: Sequence[Sequence[str]] | None = None,
) -> tuple[Exosystem, list[np.ndarray]]:
    """A leader that moves every joint of every arm sinusoidally around a posture.

    Joint k of follower i follows
    ``q_leader,ik(t) = nominal_ik + amplitude_ik sin(omega_ik t + phase_ik)``.
    The leader state is one ``(sin ω t, cos ω t)`` pair per distinct frequency
    plus one constant state, so ``S`` satisfies Assumption 3, and
    ``q_leader,i = F_i v``. With ``phase = 0`` the leader starts at the nominal
    posture (``F_i v0 = nominal_i``), moving.

    Args:
        nominal: Nominal posture of each follower [rad]. n arrays of shape (p_i,).
        amplitude: Amplitude [rad]: a number, one per follower, or one list per
            follower (p_i,).
        omega: Angular frequency [rad/s] > 0, nested like ``amplitude``.
        lower: Lower joint limits of each follower [rad], (p_i,) each; ``None``: no check.
        upper: Upper joint limits of each follower [rad], (p_i,) each; ``None``: no check.
        margin: Clearance the leader keeps from the limits [rad], >= 0.
        phase: Phase [rad], nested like ``amplitude``.
        velocity: Velocity limits [rad/s], (p_i,) each; if given, ``|amplitude| omega``
            must not exceed them.
        names: Follower names, for messages.
        joint_names: Joint names per follower, for messages.

    Returns:
        The exosystem (state size m = 2·(distinct frequencies) + 1) and the
        output maps ``F_i``, shape (p_i, m) each.

    Raises:
        LeaderLimitError: ``nominal ± |amplitude|`` leaves
            ``[lower + margin, upper − margin]`` (or the speed exceeds
            ``velocity``); names the follower, the joint and the values.
        LeaderError: Inconsistent shapes, non-finite values, ``omega <= 0`` or
            ``margin < 0``.
    """
    nominal, amp, om, ph, margin = _posture_inputs(nominal, amplitude, omega, phase, margin)
    label = _labeller(names, joint_names)
    bounds = (lower, upper)
    if any(b is not None for b in bounds):
        if lower is None or upper is None:
            raise LeaderError("give both lower and upper joint limits, or neither")
        _check_position_limits(nominal, amp, lower, upper, margin, label)
    if velocity is not None:
        _check_speed_limits(amp, om, velocity, label)
    return _posture_exosystem(nominal, amp, om, ph)


def _posture_inputs(nominal, amplitude, omega, phase, margin):
    """Checked nominal postures and per-joint amplitude, omega, phase; and the margin."""
    nominal = [np.asarray(x, dtype=float).reshape(-1) for x in nominal]
    if not nominal:
        raise LeaderError("posture leader: give the nominal posture of at least one follower")
    for i, x in enumerate(nominal):
        if not np.all(np.isfinite(x)):
            raise LeaderError(f"nominal[{i}]: values must be finite, got {x.tolist()}")
    sizes = [x.size for x in nominal]
    amp = _per_joint_values(amplitude, sizes, "amplitude")
    om = _per_joint_values(omega, sizes, "omega")
    ph = _per_joint_values(phase, sizes, "phase")
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 0.0):
        raise LeaderError(f"margin must be finite and >= 0 [rad], got {margin!r}")
    for i, w in enumerate(om):
        if np.any(w <= 0.0):
            raise LeaderError(f"omega[{i}]: frequencies must be > 0 [rad/s], got {w.tolist()}")
    return nominal, amp, om, ph, margin


def _labeller(names, joint_names):
    """``label(i, k)`` -> (follower name, joint name) for messages."""

    def label(i: int, k: int) -> tuple[str, str]:
        fn = names[i] if names is not None else f"follower {i}"
        jn = joint_names[i][k] if joint_names is not None else f"joint {k + 1}"
        return fn, jn

    return label


def _check_position_limits(nominal, amp, lower, upper, margin: float, label) -> None:
    """Refuse a leader whose ``nominal ± |amplitude|`` leaves the limits less the margin."""
    for i, (x, a) in enumerate(zip(nominal, amp, strict=True)):
        lo = np.asarray(lower[i], dtype=float).reshape(-1)
        hi = np.asarray(upper[i], dtype=float).reshape(-1)
        if lo.shape != x.shape or hi.shape != x.shape:
            raise LeaderError(
                f"limits of follower {i} have shapes {lo.shape}, {hi.shape}; the nominal "
                f"posture has {x.size} joints"
            )
        for k in range(x.size):
            low, high = x[k] - abs(a[k]), x[k] + abs(a[k])
            if low < lo[k] + margin or high > hi[k] - margin:
                fn, jn = label(i, k)
                raise LeaderLimitError(
                    f"the leader of follower {fn!r} joint {jn!r} spans "
                    f"[{low:.6g}, {high:.6g}] rad (nominal {x[k]:.6g} ± amplitude "
                    f"{abs(a[k]):.6g}), outside its limits [{lo[k]:.6g}, {hi[k]:.6g}] "
                    f"less the margin {margin:.6g}, i.e. [{lo[k] + margin:.6g}, "
                    f"{hi[k] - margin:.6g}]; move the nominal posture (q0) inward or "
                    "reduce the amplitude",
                    follower=i,
                    follower_name=fn,
                    joint=k,
                    joint_name=jn,
                    low=float(low),
                    high=float(high),
                    lower=float(lo[k]),
                    upper=float(hi[k]),
                    margin=margin,
                )


def _check_speed_limits(amp, om, velocity, label) -> None:
    """Refuse a leader whose peak speed ``|amplitude| omega`` exceeds a velocity limit."""
    for i, (a, w) in enumerate(zip(amp, om, strict=True)):
        vmax = np.asarray(velocity[i], dtype=float).reshape(-1)
        for k in range(a.size):
            speed = abs(a[k]) * w[k]
            if speed > vmax[k]:
                fn, jn = label(i, k)
                raise LeaderLimitError(
                    f"the leader of follower {fn!r} joint {jn!r} moves at up to "
                    f"{speed:.6g} rad/s (|amplitude| {abs(a[k]):.6g} × omega {w[k]:.6g}), "
                    f"above its velocity limit {vmax[k]:.6g} rad/s; reduce the "
                    "amplitude or the frequency",
                    follower=i,
                    follower_name=fn,
                    joint=k,
                    joint_name=jn,
                    low=float(-speed),
                    high=float(speed),
                    lower=float(-vmax[k]),
                    upper=float(vmax[k]),
                    margin=0.0,
                )


def _posture_exosystem(nominal, amp, om, ph) -> tuple[Exosystem, list[np.ndarray]]:
    """The exosystem (pairs per distinct frequency + one constant state) and the ``F_i``."""
    freqs: list[float] = []
    for a, w in zip(amp, om, strict=True):
        for ak, wk in zip(a, w, strict=True):
            if ak != 0.0 and not any(abs(wk - f) <= 1e-12 * max(1.0, f) for f in freqs):
                freqs.append(float(wk))
    m = 2 * len(freqs) + 1
    S, v0 = _oscillators(freqs, m)
    v0[-1] = 1.0
    F_list = []
    for x, a, w, p in zip(nominal, amp, om, ph, strict=True):
        F = np.zeros((x.size, m))
        F[:, -1] = x
        for k in range(x.size):
            if a[k] == 0.0:
                continue
            j = next(i for i, f in enumerate(freqs) if abs(w[k] - f) <= 1e-12 * max(1.0, f))
            # a sin(wt + phi) = a cos(phi) sin(wt) + a sin(phi) cos(wt)
            F[k, 2 * j] = a[k] * np.cos(p[k])
            F[k, 2 * j + 1] = a[k] * np.sin(p[k])
        F_list.append(F)
    return Exosystem(S, v0), F_list
