"""A model-based law's nominal terms in compiled code.

:class:`~toolkit.plant.nominal.NominalModel` evaluates ``M_n(q)`` and
``h_n(q, q') = C_n q' + g_n`` at every stage the law sees and writes them where the law
reads them (its nominal blocks in the work array). On the Python path it calls
``pinocchio.crba`` and ``pinocchio.nonLinearEffects`` and numpy; compiled code calls
:func:`nominal_fill` instead, with the numbers of a :class:`NativeNominal`
(:meth:`~toolkit.plant.nominal.NominalModel.native`): the shim's ``elteam_nominal``
(Pinocchio's C++ ``crba`` and ``nonLinearEffects``, on the nominal models' own handle,
one model per follower) and the paper's printed eq. (61) for the followers whose
nominal model it is. The terms are Pinocchio's bits (the same C++ functions, called
on the same numbers); eq. (61) is the Python function's arithmetic in its order.

The handle and the function are plain integers at run time, so the kernels stay
cacheable on disk, and a run without a nominal model passes :func:`no_nominal` (the
same types: one compiled version serves both).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from toolkit.plant.native.kernel import call_aba

PRINTED_COLUMNS = 6
"""Columns of :attr:`NativeNominal.printed`: ``m1, m2, l1, l2, J1, J2``."""


class NativeNominal(NamedTuple):
    """The nominal terms as compiled code reads them (one argument: numba takes a
    ``NamedTuple`` of arrays and scalars and caches the code compiled for it).

    Shapes: ``r`` joints of the followers whose nominal model is a Pinocchio model,
    ``b`` entries of their ``M`` blocks (``sum p²``), ``P`` followers on eq. (61).
    """

    address: int
    """Address of the shim's ``elteam_nominal`` (0 when there is no handle)."""
    handle: int
    """The nominal models' handle in the shim, one model per follower (0: none)."""
    gather: np.ndarray
    """Team joint of each of the handle's joints. Shape (r,), int64."""
    q: np.ndarray
    """Scratch: the handle's ``q`` [rad]. Shape (r,)."""
    qd: np.ndarray
    """Scratch: the handle's ``q'`` [rad/s]. Shape (r,)."""
    m: np.ndarray
    """Scratch: each model's ``M``, row-major, one after the other. Shape (b,)."""
    h: np.ndarray
    """Scratch: the handle's ``h`` [N·m]. Shape (r,)."""
    dst_m: np.ndarray
    """Work-array entry of each ``M`` entry written. Shape (s,), int64."""
    src_m: np.ndarray
    """Its entry of :attr:`m` (upper triangle). Shape (s,), int64."""
    dst_h: np.ndarray
    """Work-array entry of each ``h`` entry written. Shape (r,), int64."""
    src_h: np.ndarray
    """Its entry of :attr:`h`. Shape (r,), int64."""
    printed: np.ndarray
    """Eq. (61)'s parameters per follower (:data:`PRINTED_COLUMNS`). Shape (P, 6)."""
    printed_j0: np.ndarray
    """Each such follower's first team joint. Shape (P,), int64."""
    printed_start: np.ndarray
    """Where its nominal block starts in the work array. Shape (P,), int64."""
    gravity: float
    """g [m/s²], as eq. (61) takes it."""


def no_nominal() -> NativeNominal:
    """The :class:`NativeNominal` of a run without a nominal model: nothing to fill."""

    def ints():
        return np.zeros(0, dtype=np.int64)

    f = np.zeros(0)
    scratch = (f, f.copy(), f.copy(), f.copy())
    return NativeNominal(0, 0, ints(), *scratch, ints(), ints(), ints(), ints(),
                         np.zeros((0, PRINTED_COLUMNS)), ints(), ints(), 0.0)  # fmt: skip


@njit(cache=True)
def has_terms(nom):
    """True when ``nom`` has terms to fill (not :func:`no_nominal`)."""
    return nom.handle != 0 or nom.printed.shape[0] > 0


@njit(cache=True)
def printed_eq61(params, gravity, q1, q2, qd1, qd2, out):
    """The paper's eq. (61) as printed, into ``out``: ``M`` row-major, then ``h``.

    The arithmetic of :func:`toolkit.plant.closed_form.paper_eq61` and of
    ``h = C q' + g``, in its order (see there for what "as printed" means).

    Args:
        params: ``m1, m2, l1, l2, J1, J2`` [kg], [m], [kg·m²]. Shape (6,).
        gravity: g [m/s²].
        q1, q2: Joint positions [rad].
        qd1, qd2: Joint velocities [rad/s].
        out: Out: ``M11, M12, M21, M22, h1, h2``. Shape (6,).
    """
    m1, m2, l1, l2, J1, J2 = params[0], params[1], params[2], params[3], params[4], params[5]
    xi1 = J1 + m2 * l1**2
    xi2 = 0.25 * m2 * l2**2 + J2
    xi3 = 0.5 * m2 * l1 * l2
    xi4 = (0.5 * m1 + m2) * l1
    xi5 = 0.5 * m2 * l2**2
    cos2, sin2 = math.cos(q2), math.sin(q2)
    out[0] = xi1 + xi2 + 2 * xi3 * cos2
    out[1] = xi2 + xi3 * cos2
    out[2] = xi2 + xi3 * cos2
    out[3] = xi2
    c11 = -xi3 * sin2 * qd2
    c12 = -xi3 * sin2 * (qd1 + qd2)
    c21 = xi3 * sin2 * qd1
    cq12 = math.cos(q1 + q2)
    g1 = xi4 * math.cos(qd1) + xi5 * gravity * cq12
    g2 = xi5 * gravity * cq12
    out[4] = (c11 * qd1 + c12 * qd2) + g1
    out[5] = (c21 * qd1 + 0.0 * qd2) + g2


@njit(cache=True)
def nominal_fill(nom, q, qd, work):
    """Evaluate the nominal terms at ``(q, q')`` into the laws' nominal blocks of ``work``.

    Args:
        nom: The terms' numbers (:class:`NativeNominal`).
        q, qd: The team's stage state [rad], [rad/s]. Shape (nv,).
        work: The stage's work array (written).

    Returns:
        0, or the shim's nonzero code when Pinocchio failed.
    """
    if nom.handle != 0:
        g, nq, nqd = nom.gather, nom.q, nom.qd
        for k in range(g.shape[0]):
            nq[k] = q[g[k]]
            nqd[k] = qd[g[k]]
        code = call_aba(nom.address, nom.handle, nq, nqd, nom.m, nom.h)
        if code != 0:
            return code
        m, dst, src = nom.m, nom.dst_m, nom.src_m
        for k in range(dst.shape[0]):
            work[dst[k]] = m[src[k]]
        h, dst, src = nom.h, nom.dst_h, nom.src_h
        for k in range(dst.shape[0]):
            work[dst[k]] = h[src[k]]
    printed = nom.printed
    if printed.shape[0]:
        out = np.empty(PRINTED_COLUMNS)
        for p in range(printed.shape[0]):
            j0 = nom.printed_j0[p]
            printed_eq61(printed[p], nom.gravity, q[j0], q[j0 + 1], qd[j0], qd[j0 + 1], out)
            start = nom.printed_start[p]
            for c in range(PRINTED_COLUMNS):
                work[start + c] = out[c]
    return 0


__all__ = [
    "PRINTED_COLUMNS",
    "NativeNominal",
    "has_terms",
    "no_nominal",
    "nominal_fill",
    "printed_eq61",
]
