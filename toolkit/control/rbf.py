"""Gaussian radial-basis-function network, eq. (65)-(66)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.errors import ControllerError


@dataclass(frozen=True)
class RBFNetwork:
    """Gaussian RBF features ``phi_j(z) = exp(-||z - c_j||^2 / sigma_j^2)``.

    Attributes:
        centers: Node centres ``c_j``. Shape (l, dim).
        widths: Node widths ``sigma_j``. Shape (l,).
    """

    centers: np.ndarray
    widths: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.centers, dtype=float)
        w = np.broadcast_to(np.asarray(self.widths, dtype=float), (c.shape[0],)).copy()
        if c.ndim != 2 or c.shape[0] < 1:
            raise ControllerError(
                f"RBF centres must have shape (l, dim) with l >= 1, got {c.shape}"
            )
        if not np.all(np.isfinite(c)):
            raise ControllerError("RBF centres must be finite")
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ControllerError(f"RBF widths must be finite and > 0, got {w.tolist()}")
        c.setflags(write=False)
        w.setflags(write=False)
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "widths", w)

    @property
    def nodes(self) -> int:
        """Number of nodes ``l``."""
        return self.centers.shape[0]

    @property
    def dim(self) -> int:
        """Input dimension (``4 p`` for ``z = [q, q', r, r']``)."""
        return self.centers.shape[1]

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """Evaluate the features.

        Args:
            z: Inputs. Shape (..., dim).

        Returns:
            Features ``phi``. Shape (..., l).
        """
        diff = z[..., None, :] - self.centers
        return np.exp(-np.einsum("...ld,...ld->...l", diff, diff) / self.widths**2)

    @classmethod
    def on_diagonal(
        cls, nodes: int, low: Sequence[float], high: Sequence[float], width: float
    ) -> RBFNetwork:
        """Centres evenly spaced on the diagonal of the box ``[low, high]``.

        ``c_j = low + j / (l - 1) (high - low)``, the paper's reading (notes).

        Args:
            nodes: Number of nodes ``l`` >= 1.
            low: Box lower corner. Shape (dim,).
            high: Box upper corner. Shape (dim,).
            width: Common width ``sigma``.
        """
        if nodes < 1:
            raise ControllerError(f"an RBF network needs at least one node, got {nodes}")
        low = np.asarray(low, dtype=float)
        high = np.asarray(high, dtype=float)
        frac = np.linspace(0.0, 1.0, nodes) if nodes > 1 else np.array([0.5])
        return cls(low + frac[:, None] * (high - low), np.full(nodes, float(width)))

    @classmethod
    def paper(cls, p: int, nodes: int = 6, width: float = 2.0) -> RBFNetwork:
        """The paper's network: ``[q, q']`` in ``[-5, 5]`` and ``[r, r']`` in ``[-0.5, 0.5]``."""
        low = np.r_[np.full(2 * p, -5.0), np.full(2 * p, -0.5)]
        return cls.on_diagonal(nodes, low, -low, width)

    @classmethod
    def scaled(
        cls,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity: np.ndarray,
        nodes: int = 6,
        width_factor: float = 0.5,
    ) -> RBFNetwork:
        """Centres and widths scaled from an arm's joint and velocity ranges.

        ``q`` spans ``[lower, upper]``, ``q'``, ``r`` and ``r'`` span
        ``[-velocity, velocity]``. The common width is ``width_factor`` times the
        length of the box diagonal, so that neighbouring nodes overlap.

        Args:
            lower: Joint lower limits [rad]. Shape (p,).
            upper: Joint upper limits [rad]. Shape (p,).
            velocity: Joint speed limits [rad/s]. Shape (p,).
            nodes: Number of nodes ``l``.
            width_factor: Width relative to the box diagonal.
        """
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        low = np.r_[lower, -velocity, -velocity, -velocity]
        high = np.r_[upper, velocity, velocity, velocity]
        diag = float(np.linalg.norm(high - low))
        return cls.on_diagonal(nodes, low, high, max(width_factor * diag, 1e-6))
