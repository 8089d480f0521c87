"""Closed forms of a planar 2-link arm: the textbook model and the paper's printed eq. (61).

* :func:`analytic_two_link` — the exact M, C, g of a 2-link arm in a vertical plane
  (``docs/paper.md``, "Plant").
* :func:`paper_eq61` — the paper's eq. (61) exactly as printed, typos included.

:mod:`toolkit.plant.validate` compares Pinocchio against the first and measures how
far the second is from it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from toolkit.errors import RobotModelError
from toolkit.urdf_gen import ArmParameters

__all__ = ["Dynamics", "analytic_two_link", "paper_eq61"]


class Dynamics(NamedTuple):
    """Joint-space dynamics terms at one state.

    Attributes:
        M: Mass matrix [kg·m²]. Shape (nv, nv).
        C: Coriolis matrix [kg·m²/s]. Shape (nv, nv).
        g: Gravity torque [N·m]. Shape (nv,).
    """

    M: np.ndarray
    C: np.ndarray
    g: np.ndarray


def _two_link_params(params: ArmParameters) -> tuple[float, ...]:
    if params.n_links != 2:
        raise RobotModelError(
            params.name,
            f"the closed form is for 2-link arms, these parameters have "
            f"{params.n_links} links; use check_property1/2 for other arms",
        )
    m1, m2 = params.masses
    l1, l2 = params.lengths
    J1, J2 = params.inertias
    c1, c2 = params.com_distances
    return m1, m2, l1, l2, J1, J2, c1, c2


def analytic_two_link(
    params: ArmParameters, q: np.ndarray, qd: np.ndarray, gravity: float = 9.8
) -> Dynamics:
    """Textbook closed form of a planar 2-link arm in a vertical plane.

    With c_i the centre-of-mass distances (``l_i / 2`` for Table 2)::

        a = J1 + m1 c1² + J2 + m2 (l1² + c2²),  b = m2 l1 c2,  d = J2 + m2 c2²
        M = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]]
        C = [[-b sin q2 q2', -b sin q2 (q1' + q2')], [b sin q2 q1', 0]]
        g = [(m1 c1 + m2 l1) g cos q1 + m2 c2 g cos(q1+q2),  m2 c2 g cos(q1+q2)]

    Args:
        params: 2-link arm parameters.
        q: Joint positions [rad]. Shape (2,).
        qd: Joint velocities [rad/s]. Shape (2,).
        gravity: Gravity magnitude [m/s²].

    Returns:
        (M, C, g).
    """
    m1, m2, l1, _l2, J1, J2, c1, c2 = _two_link_params(params)
    q1, q2 = float(q[0]), float(q[1])
    qd1, qd2 = float(qd[0]), float(qd[1])
    a = J1 + m1 * c1**2 + J2 + m2 * (l1**2 + c2**2)
    b = m2 * l1 * c2
    d = J2 + m2 * c2**2
    cos2, sin2 = math.cos(q2), math.sin(q2)
    M = np.array([[a + 2 * b * cos2, d + b * cos2], [d + b * cos2, d]])
    C = np.array([[-b * sin2 * qd2, -b * sin2 * (qd1 + qd2)], [b * sin2 * qd1, 0.0]])
    c12 = math.cos(q1 + q2)
    g = np.array(
        [
            (m1 * c1 + m2 * l1) * gravity * math.cos(q1) + m2 * c2 * gravity * c12,
            m2 * c2 * gravity * c12,
        ]
    )
    return Dynamics(M, C, g)


def paper_eq61(
    params: ArmParameters, q: np.ndarray, qd: np.ndarray, gravity: float = 9.8
) -> Dynamics:
    """The paper's printed eq. (61), literally.

    Ξ1 = J1 + m2 l1², Ξ2 = 0.25 m2 l2² + J2 (printed as a second "Ξ1"),
    Ξ3 = 0.5 m2 l1 l2, Ξ4 = (0.5 m1 + m2) l1, Ξ5 = 0.5 m2 l2²;
    g1 = Ξ4 cos(q1') + Ξ5 g cos(q1 + q2) — cosine of the joint *velocity*, as
    printed, and Ξ4 without g —, g2 = Ξ5 g cos(q1 + q2). M and C have the
    textbook structure with a = Ξ1 + Ξ2, b = Ξ3, d = Ξ2.

    Args:
        params: 2-link arm parameters (l1, l2 are the link lengths).
        q: Joint positions [rad]. Shape (2,).
        qd: Joint velocities [rad/s]. Shape (2,).
        gravity: g [m/s²].

    Returns:
        (M, C, g) as printed.
    """
    m1, m2, l1, l2, J1, J2, _c1, _c2 = _two_link_params(params)
    q1, q2 = float(q[0]), float(q[1])
    qd1, qd2 = float(qd[0]), float(qd[1])
    xi1 = J1 + m2 * l1**2
    xi2 = 0.25 * m2 * l2**2 + J2
    xi3 = 0.5 * m2 * l1 * l2
    xi4 = (0.5 * m1 + m2) * l1
    xi5 = 0.5 * m2 * l2**2
    cos2, sin2 = math.cos(q2), math.sin(q2)
    M = np.array([[xi1 + xi2 + 2 * xi3 * cos2, xi2 + xi3 * cos2], [xi2 + xi3 * cos2, xi2]])
    C = np.array([[-xi3 * sin2 * qd2, -xi3 * sin2 * (qd1 + qd2)], [xi3 * sin2 * qd1, 0.0]])
    c12 = math.cos(q1 + q2)
    g = np.array([xi4 * math.cos(qd1) + xi5 * gravity * c12, xi5 * gravity * c12])
    return Dynamics(M, C, g)
