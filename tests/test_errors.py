"""toolkit.errors: one root, ValueError where it fits, the offending values carried and shown."""

from __future__ import annotations

import inspect

import pytest

import toolkit.errors as errors
from toolkit.errors import (
    ConstraintError,
    GainError,
    GraphError,
    LeaderError,
    OutputError,
    PluginError,
    RobotModelError,
    RobotOptionError,
    ScenarioError,
    SimulationFault,
    ToolkitError,
)

CLASSES = [
    c
    for _, c in inspect.getmembers(errors, inspect.isclass)
    if c.__module__ == errors.__name__ and issubclass(c, Exception)
]


def test_every_error_derives_from_toolkit_error():
    assert len(CLASSES) >= 12
    assert all(issubclass(c, ToolkitError) for c in CLASSES)


@pytest.mark.parametrize("cls", [c for c in CLASSES if c not in (ToolkitError, SimulationFault)])
def test_bad_input_errors_are_value_errors(cls):
    """Callers catching ValueError catch every bad-input error (a fault is not one)."""
    assert issubclass(cls, ValueError)


def test_a_scenario_error_names_the_field_and_shows_the_value():
    exc = ScenarioError("graph.edges[2].delay", "must be >= 0", -0.5)
    assert (exc.field, exc.value) == ("graph.edges[2].delay", -0.5)
    assert str(exc) == "graph.edges[2].delay: must be >= 0 (got -0.5)"
    assert str(ScenarioError("sim.step", "is missing")) == "sim.step: is missing"


def test_a_huge_offending_value_is_shown_short_and_kept_whole():
    rows = list(range(10**6))
    exc = ScenarioError("followers", "too many", rows)
    assert exc.value is rows
    assert len(str(exc)) < 140 and "..." in str(exc)


def test_a_gain_error_names_law_gain_and_value():
    exc = GainError("algorithm1", "k1", -2.0, "must be > 0")
    assert (exc.law, exc.field, exc.value) == ("algorithm1", "k1", -2.0)
    assert str(exc) == "algorithm1: gain k1 = -2.0: must be > 0"


def test_robot_errors_name_the_source_and_the_option():
    exc = RobotOptionError("ur5", "joints", "unknown joint", "elbow", ("a", "b"))
    assert isinstance(exc, RobotModelError)
    assert (exc.source, exc.option, exc.value) == ("ur5", "joints", "elbow")
    assert exc.choices == ("a", "b")
    assert str(exc) == "ur5: unknown joint"
    assert str(RobotModelError("arm.urdf", "no movable joint")) == "arm.urdf: no movable joint"


def test_the_other_errors_carry_their_values():
    assert GraphError("f3 unreachable", ("f3",)).unreachable == ("f3",)
    assert LeaderError("unstable", [1.0, -2.0]).eigenvalues == [1.0, -2.0]
    c = ConstraintError("Z1(0) outside", follower=1, joint=0, time=0.0)
    assert (c.follower, c.joint, c.time) == (1, 0, 0.0)
    p = PluginError("my_law.py", "imports the plant")
    assert (p.source, str(p)) == ("my_law.py", "my_law.py: imports the plant")
    o = OutputError("results", "is a file")
    assert (o.path, str(o)) == ("results", "results: is a file")


def test_a_simulation_fault_carries_when_and_where():
    f = SimulationFault("barrier", 3.25, "f2 joint 1: |Z1| reached its barrier", 1, 0)
    assert (f.kind, f.time, f.follower, f.joint) == ("barrier", 3.25, 1, 0)
    assert "f2 joint 1" in str(f)
    assert not isinstance(f, ValueError)


def test_moved_errors_are_the_same_class_where_they_were():
    import toolkit.plant.robot
    import toolkit.viz.replay

    assert toolkit.plant.robot.RobotOptionError is RobotOptionError
    assert toolkit.viz.replay.ReplayError is errors.ReplayError


def _all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _all_subclasses(sub)


def test_every_error_survives_pickling_with_its_attributes():
    """An error raised in a sweep worker reaches the parent intact."""
    import pickle

    import toolkit  # noqa: F401  (registers the subclasses defined outside errors.py)
    from toolkit import errors

    samples = [
        errors.ScenarioError("graph.delay", "must be >= 0", value=-1.0),
        errors.GainError("algorithm1", "K1", -2.0, "must be positive"),
        errors.RobotOptionError("ur5", "lock", "no such joint", value="j9", choices=("a", "b")),
        errors.SimulationFault("barrier", 1.5, "crossed", follower=2, joint=1),
        errors.OutputError("out", "is a file"),
    ]
    for error in samples:
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is type(error)
        assert str(back) == str(error)
        assert back.__dict__ == error.__dict__
    kinds = set(_all_subclasses(errors.ToolkitError))
    assert len(kinds) >= 15
    for kind in kinds:  # every kind, whatever its constructor takes
        error = kind.__new__(kind)
        Exception.__init__(error, "message")
        error.extra = 3
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is kind and str(back) == "message" and back.extra == 3
