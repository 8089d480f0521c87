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
    S = np.zeros((m, m))
    v0 = np.zeros(m)
    F = np.zeros((p, m))
    for k, w in enumerate(freqs):
        # state pair (sin wt, cos wt): d/dt sin = w cos, d/dt cos = -w sin
        S[2 * k, 2 * k + 1] = w
        S[2 * k + 1, 2 * k] = -w
        v0[2 * k + 1] = 1.0
    for j in range(p):
        if omega[j] > 0 and amplitude[j] != 0:
            k = next(i for i, f in enumerate(freqs) if abs(f - omega[j]) < 1e-12)
            # a sin(wt + phi) = a cos(phi) sin(wt) + a sin(phi) cos(wt)
            F[j, 2 * k] = amplitude[j] * np.cos(phase[j])
            F[j, 2 * k + 1] = amplitude[j] * np.sin(phase[j])
        if has_const:
            const = bias[j] + (amplitude[j] * np.sin(phase[j]) if omega[j] == 0 else 0.0)
            F[j, m - 1] = const
    if has_const:
        v0[m - 1] = 1.0
    return Exosystem(S, v0), F
