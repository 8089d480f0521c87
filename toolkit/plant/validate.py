"""Check a robot model against closed forms and the paper's Properties 1 and 2.

* :func:`compare_closed_form` — Pinocchio's M, C, g of a 2-link arm against the
  textbook closed form (``docs/paper.md``, "Plant"; the formulas are in
  :mod:`toolkit.plant.closed_form`), and the paper's printed eq. (61) against that
  exact model (the printed formula has typos; the
  difference is measured and reported, not hidden).
* :func:`check_property1` — Ṁ − 2C is skew-symmetric, with the exact Ṁ from
  RNEA derivatives (:meth:`~toolkit.plant.team.TeamPlant.mass_matrix_derivative`).
* :func:`check_property2` — B I ≤ M(q) ≤ B̄ I over configurations sampled within
  the joint limits.
* :func:`validate_robot` collects the checks into a :class:`ValidationReport`;
  :func:`format_report` prints it.

The dynamics are evaluated through :class:`~toolkit.plant.team.TeamPlant` (a
one-robot team), i.e. through the very code path the simulator uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from toolkit.errors import RobotModelError
from toolkit.plant.closed_form import Dynamics, analytic_two_link, paper_eq61
from toolkit.plant.robot import Robot
from toolkit.plant.team import TeamPlant
from toolkit.urdf_gen import ArmParameters

__all__ = [
    "CLOSED_FORM_TOLERANCE",
    "PROPERTY1_TOLERANCE",
    "Check",
    "ClosedFormComparison",
    "Dynamics",
    "Property1Result",
    "Property2Result",
    "ValidationReport",
    "analytic_two_link",
    "check_property1",
    "check_property2",
    "compare_closed_form",
    "format_report",
    "paper_eq61",
    "validate_robot",
]

#: Pass threshold of the worst relative error of M, C, g vs the closed form.
CLOSED_FORM_TOLERANCE = 1e-10
#: Pass threshold of the Property-1 residuals (Ṁ is exact, so this is round-off).
PROPERTY1_TOLERANCE = 1e-8
#: Sampling range for joints with infinite limits [rad].
_UNBOUNDED = math.pi
#: Largest sampled joint speed [rad/s].
_MAX_SPEED = 10.0
_TINY = 1e-300


def _sample_configurations(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    lo = np.clip(robot.limits.lower, -_UNBOUNDED, _UNBOUNDED)
    hi = np.clip(robot.limits.upper, -_UNBOUNDED, _UNBOUNDED)
    return rng.uniform(lo, hi, size=(n, robot.nq))


def _sample_velocities(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    vmax = np.minimum(robot.limits.velocity, _MAX_SPEED)
    return rng.uniform(-vmax, vmax, size=(n, robot.nv))


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref) / max(float(np.linalg.norm(ref)), _TINY))


#: Most samples one check may draw (its sample arrays are n_samples x nv floats).
MAX_SAMPLES = 1_000_000


def _check_samples(n_samples: int) -> None:
    if not (isinstance(n_samples, int) and 1 <= n_samples <= MAX_SAMPLES):
        raise RobotModelError(
            "n_samples", f"must be a whole number in [1, {MAX_SAMPLES}], got {n_samples!r}"
        )


@dataclass(frozen=True)
class ClosedFormComparison:
    """Pinocchio vs closed form, and printed eq. (61) vs the exact model.

    Relative error of X at one sample: ``‖X_a − X_b‖_F / max(‖X_b‖_F, tiny)``.

    Attributes:
        n_samples: Number of random states.
        m_error, c_error, g_error: Worst relative error of Pinocchio's M, C, g
            against the textbook closed form.
        eq61_m_worst, eq61_c_worst, eq61_g_worst: Worst relative error of the
            printed (61) against the exact model.
        eq61_m_median, eq61_c_median, eq61_g_median: Median of the same.
    """

    n_samples: int
    m_error: float
    c_error: float
    g_error: float
    eq61_m_worst: float
    eq61_c_worst: float
    eq61_g_worst: float
    eq61_m_median: float
    eq61_c_median: float
    eq61_g_median: float

    @property
    def worst(self) -> float:
        """Worst of the Pinocchio-vs-closed-form errors."""
        return max(self.m_error, self.c_error, self.g_error)

    @property
    def passed(self) -> bool:
        """Pinocchio matches the closed form within :data:`CLOSED_FORM_TOLERANCE`."""
        return self.worst < CLOSED_FORM_TOLERANCE


def _closed_form(
    plant: TeamPlant, robot: Robot, params: ArmParameters, n_samples: int, seed: int
) -> ClosedFormComparison:
    _check_samples(n_samples)
    if robot.nv != 2:
        raise RobotModelError(
            robot.source,
            f"robot {robot.name!r} has {robot.nv} joints; the closed form is for 2-link arms",
        )
    rng = np.random.default_rng(seed)
    Q = _sample_configurations(robot, n_samples, rng)
    V = _sample_velocities(robot, n_samples, rng)
    pin_err = np.empty((n_samples, 3))
    paper_err = np.empty((n_samples, 3))
    for k in range(n_samples):
        q, qd = Q[k], V[k]
        exact = analytic_two_link(params, q, qd, plant.gravity)
        printed = paper_eq61(params, q, qd, plant.gravity)
        computed = (plant.mass_matrix(q), plant.coriolis_matrix(q, qd), plant.gravity_vector(q))
        for i in range(3):
            pin_err[k, i] = _rel(computed[i], exact[i])
            paper_err[k, i] = _rel(printed[i], exact[i])
    worst = pin_err.max(axis=0)
    p_worst = paper_err.max(axis=0)
    p_med = np.median(paper_err, axis=0)
    return ClosedFormComparison(
        n_samples,
        float(worst[0]),
        float(worst[1]),
        float(worst[2]),
        float(p_worst[0]),
        float(p_worst[1]),
        float(p_worst[2]),
        float(p_med[0]),
        float(p_med[1]),
        float(p_med[2]),
    )


def compare_closed_form(
    robot: Robot,
    params: ArmParameters,
    n_samples: int = 1000,
    seed: int = 0,
    gravity: float = 9.8,
) -> ClosedFormComparison:
    """Compare a 2-link robot's Pinocchio dynamics with the closed forms.

    States: q uniform within the joint limits (infinite limits clipped to ±π),
    q' uniform within ±min(velocity limit, 10 rad/s).

    Args:
        robot: A 2-joint robot, e.g. ``load_robot(arm_urdf_text(params))``.
        params: The parameters the robot was generated from.
        n_samples: Number of random states.
        seed: Seed of the random generator.
        gravity: Gravity magnitude [m/s²].

    Returns:
        The comparison (worst relative errors; eq. (61) worst and median).

    Raises:
        RobotModelError: The robot or the parameters are not 2-link.
    """
    plant = TeamPlant([robot], gravity=gravity)
    return _closed_form(plant, robot, params, n_samples, seed)


class Property1Result(NamedTuple):
    """Skew-symmetry of N = Ṁ − 2C over random states.

    Attributes:
        worst_quadratic: ``max |xᵀ N x| / (‖x‖² ‖Ṁ‖_F)`` over samples (random x each).
        worst_symmetric: max ‖N + Nᵀ‖_F / ‖Ṁ‖_F over samples.
        threshold: Pass threshold of both.
        passed: Both below the threshold.
    """

    worst_quadratic: float
    worst_symmetric: float
    threshold: float
    passed: bool


def _property1(plant: TeamPlant, robot: Robot, n_samples: int, seed: int) -> Property1Result:
    _check_samples(n_samples)
    rng = np.random.default_rng(seed)
    Q = _sample_configurations(robot, n_samples, rng)
    V = _sample_velocities(robot, n_samples, rng)
    X = rng.standard_normal((n_samples, robot.nv))
    worst_quad = 0.0
    worst_sym = 0.0
    for k in range(n_samples):
        q, qd, x = Q[k], V[k], X[k]
        Md = plant.mass_matrix_derivative(q, qd)
        N = Md - 2.0 * plant.coriolis_matrix(q, qd)
        scale = max(float(np.linalg.norm(Md)), _TINY)
        worst_quad = max(worst_quad, abs(float(x @ N @ x)) / (float(x @ x) * scale))
        worst_sym = max(worst_sym, float(np.linalg.norm(N + N.T)) / scale)
    passed = worst_quad < PROPERTY1_TOLERANCE and worst_sym < PROPERTY1_TOLERANCE
    return Property1Result(worst_quad, worst_sym, PROPERTY1_TOLERANCE, passed)


def check_property1(robot: Robot, n_samples: int = 1000, seed: int = 0) -> Property1Result:
    """Property 1: xᵀ(Ṁ − 2C)x = 0 for all x.

    Ṁ is exact (RNEA derivatives, see ``TeamPlant.mass_matrix_derivative``), so
    the residuals are round-off; the threshold is :data:`PROPERTY1_TOLERANCE`.

    Args:
        robot: Any robot.
        n_samples: Number of random (q, q', x).
        seed: Seed of the random generator.

    Returns:
        Worst residuals and the verdict.
    """
    return _property1(TeamPlant([robot]), robot, n_samples, seed)


class Property2Result(NamedTuple):
    """Bounds of the mass matrix over sampled configurations.

    Attributes:
        b_lower: B = min over samples of λmin(M(q)) [kg·m²].
        b_upper: B̄ = max over samples of λmax(M(q)) [kg·m²].
        passed: B > 0.
    """

    b_lower: float
    b_upper: float
    passed: bool


def _property2(plant: TeamPlant, robot: Robot, n_samples: int, seed: int) -> Property2Result:
    _check_samples(n_samples)
    rng = np.random.default_rng(seed)
    Q = _sample_configurations(robot, n_samples, rng)
    lo, hi = math.inf, -math.inf
    for q in Q:
        eig = np.linalg.eigvalsh(plant.mass_matrix(q))
        lo = min(lo, float(eig[0]))
        hi = max(hi, float(eig[-1]))
    return Property2Result(lo, hi, lo > 0.0)


def check_property2(robot: Robot, n_samples: int = 1000, seed: int = 0) -> Property2Result:
    """Property 2: B I ≤ M(q) ≤ B̄ I, estimated over q uniform in the joint limits.

    Infinite limits are clipped to ±π. The sampled B, B̄ bracket the true bounds
    from inside (B_sampled ≥ B_true, B̄_sampled ≤ B̄_true).

    Args:
        robot: Any robot.
        n_samples: Number of random configurations.
        seed: Seed of the random generator.

    Returns:
        B, B̄ and the verdict (B > 0).
    """
    return _property2(TeamPlant([robot]), robot, n_samples, seed)


class Check(NamedTuple):
    """One row of a validation report.

    Attributes:
        name: What is checked.
        value: Measured figure.
        threshold: Pass if ``value < threshold`` (or ``> 0`` for B); ``None`` for
            an informational figure.
        passed: Verdict (``True`` for informational rows).
        note: Short explanation.
    """

    name: str
    value: float
    threshold: float | None
    passed: bool
    note: str = ""


@dataclass(frozen=True)
class ValidationReport:
    """The checks run on one robot.

    Attributes:
        robot: Robot name.
        source: Where the robot came from.
        n_samples: Samples per check.
        checks: The rows, in order.
    """

    robot: str
    source: str
    n_samples: int
    checks: tuple[Check, ...]

    @property
    def passed(self) -> bool:
        """All checks passed."""
        return all(c.passed for c in self.checks)

    def __getitem__(self, name: str) -> Check:
        """The check called ``name``."""
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)


def validate_robot(
    robot: Robot,
    params: ArmParameters | None = None,
    n_samples: int = 1000,
    seed: int = 0,
    gravity: float = 9.8,
) -> ValidationReport:
    """Run the closed-form comparison (if ``params`` given) and Properties 1, 2.

    Rows: ``closed_form.M``, ``closed_form.C``, ``closed_form.g`` (< 1e-10),
    ``eq61.M``, ``eq61.C``, ``eq61.g`` (informational, worst relative error of
    the printed (61)), ``property1.quadratic``, ``property1.symmetric``,
    ``property2.B_lower`` (> 0), ``property2.B_upper`` (informational).

    Args:
        robot: The robot.
        params: Its generating parameters, for a 2-link arm; ``None`` skips the
            closed-form rows.
        n_samples: Samples per check.
        seed: Seed of the random generator.
        gravity: Gravity magnitude [m/s²].

    Returns:
        The report.
    """
    plant = TeamPlant([robot], gravity=gravity)
    checks: list[Check] = []
    if params is not None:
        checks += _closed_form_rows(_closed_form(plant, robot, params, n_samples, seed))
    checks += _property1_rows(_property1(plant, robot, n_samples, seed))
    checks += _property2_rows(_property2(plant, robot, n_samples, seed))
    return ValidationReport(robot.name, robot.source, n_samples, tuple(checks))


def _closed_form_rows(cf: ClosedFormComparison) -> list[Check]:
    """Rows ``closed_form.*`` (pass/fail) and ``eq61.*`` (informational)."""
    checks: list[Check] = []
    for term, err in (("M", cf.m_error), ("C", cf.c_error), ("g", cf.g_error)):
        checks.append(
            Check(
                f"closed_form.{term}",
                err,
                CLOSED_FORM_TOLERANCE,
                err < CLOSED_FORM_TOLERANCE,
                "worst rel. error, Pinocchio vs textbook",
            )
        )
    for term, worst, med in (
        ("M", cf.eq61_m_worst, cf.eq61_m_median),
        ("C", cf.eq61_c_worst, cf.eq61_c_median),
        ("g", cf.eq61_g_worst, cf.eq61_g_median),
    ):
        checks.append(
            Check(
                f"eq61.{term}",
                worst,
                None,
                True,
                f"printed (61) vs exact, worst rel. error (median {med:.3g})",
            )
        )
    return checks


def _property1_rows(p1: Property1Result) -> list[Check]:
    """Rows ``property1.quadratic`` and ``property1.symmetric``."""
    return [
        Check(
            "property1.quadratic",
            p1.worst_quadratic,
            p1.threshold,
            p1.worst_quadratic < p1.threshold,
            "max |x'(dM-2C)x| / (|x|^2 |dM|)",
        ),
        Check(
            "property1.symmetric",
            p1.worst_symmetric,
            p1.threshold,
            p1.worst_symmetric < p1.threshold,
            "max |N+N'| / |dM|, N = dM-2C",
        ),
    ]


def _property2_rows(p2: Property2Result) -> list[Check]:
    """Rows ``property2.B_lower`` (pass if > 0) and ``property2.B_upper`` (informational)."""
    return [
        Check(
            "property2.B_lower",
            p2.b_lower,
            0.0,
            p2.passed,
            "min eigenvalue of M over q [kg m^2], must be > 0",
        ),
        Check("property2.B_upper", p2.b_upper, None, True, "max eigenvalue of M over q [kg m^2]"),
    ]


def format_report(report: ValidationReport) -> str:
    """Plain-text table of a report.

    Args:
        report: The report.

    Returns:
        Lines ``check  value  threshold  status  note`` and an overall verdict.
    """
    header = ("check", "value", "threshold", "status", "note")
    rows = []
    for c in report.checks:
        if c.threshold is None:
            thr, status = "-", "info"
        else:
            op = ">" if c.name == "property2.B_lower" else "<"
            thr, status = (
                f"{op} {c.threshold:.0e}" if c.threshold else f"{op} 0",
                ("pass" if c.passed else "FAIL"),
            )
        rows.append((c.name, f"{c.value:.3e}", thr, status, c.note))
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
    lines = [
        f"Validation of {report.robot} ({report.source}), {report.n_samples} samples per check",
        "  ".join(h.ljust(w) for h, w in zip(header[:4], widths, strict=True)) + "  note",
    ]
    lines.append("-" * len(lines[1]))
    for r in rows:
        lines.append(
            "  ".join(v.ljust(w) for v, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
        )
    lines.append(f"overall: {'PASS' if report.passed else 'FAIL'}")
    return "\n".join(lines)
