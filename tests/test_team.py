"""Tests of toolkit.plant.team: the merged model equals the robots taken one by one."""

from __future__ import annotations

import math
import pickle

import example_robot_data
import numpy as np
import pinocchio
import pytest

from toolkit.errors import ScenarioError
from toolkit.plant import Robot, TeamPlant, line_placements, load_robot
from toolkit.urdf_gen import TABLE2, ArmParameters, arm_urdf_text

GRAVITY = 9.8


@pytest.fixture(scope="module")
def followers() -> list[Robot]:
    return [load_robot(arm_urdf_text(p)) for p in TABLE2]


@pytest.fixture(scope="module")
def mixed() -> list[Robot]:
    three = ArmParameters(
        masses=(1.0, 0.8, 0.5),
        lengths=(0.6, 0.5, 0.4),
        inertias=(0.05, 0.03, 0.01),
        name="user_arm",
    )
    return [load_robot(arm_urdf_text(TABLE2[0])), load_robot(arm_urdf_text(three))]


@pytest.fixture(scope="module")
def industrial() -> list[Robot]:
    return [load_robot(example_robot_data.load(n).urdf) for n in ("ur5", "panda")]


def own_model(robot: Robot, gravity: float = GRAVITY) -> tuple[pinocchio.Model, pinocchio.Data]:
    model = robot.model.copy()
    model.gravity = pinocchio.Motion(np.array([0.0, 0.0, -gravity]), np.zeros(3))
    return model, model.createData()


def random_state(plant: TeamPlant, rng: np.random.Generator):
    q = rng.uniform(np.maximum(plant.lower, -math.pi), np.minimum(plant.upper, math.pi))
    qd = rng.uniform(-3.0, 3.0, plant.nv)
    tau = rng.uniform(-20.0, 20.0, plant.nv)
    return q, qd, tau


def assert_matches_per_robot(plant: TeamPlant, n_states: int = 50, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    scale = 1.0 / (1.0 - plant.disturbance)
    own = [own_model(r, plant.gravity) for r in plant.robots]
    for _ in range(n_states):
        q, qd, tau = random_state(plant, rng)
        qdd = plant.acceleration(q, qd, tau)
        M = plant.mass_matrix(q)
        C = plant.coriolis_matrix(q, qd)
        g = plant.gravity_vector(q)
        assert qdd.shape == (plant.nv,) and M.shape == (plant.nv, plant.nv)
        np.testing.assert_array_equal(M, M.T)
        for (model, data), s in zip(own, plant.slices, strict=True):
            ref = pinocchio.aba(model, data, q[s], qd[s], tau[s] * scale)
            np.testing.assert_allclose(qdd[s], ref, rtol=0, atol=1e-12 * max(1, abs(ref).max()))
            Mi = pinocchio.crba(model, data, q[s])
            Mi = np.triu(Mi) + np.triu(Mi, 1).T
            np.testing.assert_allclose(M[s, s], Mi, rtol=0, atol=1e-12)
            Ci = pinocchio.computeCoriolisMatrix(model, data, q[s], qd[s])
            np.testing.assert_allclose(C[s, s], Ci, rtol=0, atol=1e-12)
            gi = pinocchio.computeGeneralizedGravity(model, data, q[s])
            np.testing.assert_allclose(g[s], gi, rtol=0, atol=1e-12)
        # block-diagonal: nothing couples two robots
        mask = np.ones_like(M, dtype=bool)
        for s in plant.slices:
            mask[s, s] = False
        assert np.all(M[mask] == 0.0) and np.all(C[mask] == 0.0)


def test_followers_team_equals_per_arm(followers: list[Robot]) -> None:
    plant = TeamPlant(followers)
    assert plant.n_robots == 4 and plant.nq == plant.nv == 8
    assert plant.slices == tuple(slice(2 * k, 2 * k + 2) for k in range(4))
    assert plant.joint_names[:2] == ("follower_1/joint_1", "follower_1/joint_2")
    assert_matches_per_robot(plant, n_states=100)


def test_disturbance_scaling(followers: list[Robot]) -> None:
    plant = TeamPlant(followers, disturbance=0.05)
    assert_matches_per_robot(plant, n_states=20, seed=1)
    # (1 - f)(M q'' + C q' + g) = tau, i.e. M q'' + C q' + g = tau + w with w = f (...)
    rng = np.random.default_rng(2)
    q, qd, tau = random_state(plant, rng)
    qdd = plant.acceleration(q, qd, tau)
    lhs = plant.mass_matrix(q) @ qdd + plant.coriolis_matrix(q, qd) @ qd + plant.gravity_vector(q)
    w = plant.disturbance_torque(tau)
    np.testing.assert_allclose(lhs, tau + w, atol=1e-10)
    np.testing.assert_allclose(w, 0.05 * lhs, atol=1e-10)
    np.testing.assert_allclose(plant.inverse_dynamics(q, qd, qdd), tau, atol=1e-10)


def test_mixed_team(mixed: list[Robot]) -> None:
    plant = TeamPlant(mixed, gravity=9.81)
    assert plant.nv == 5 and plant.slices == (slice(0, 2), slice(2, 5))
    assert_matches_per_robot(plant, n_states=50, seed=3)


def test_industrial_team(industrial: list[Robot]) -> None:
    plant = TeamPlant(industrial)
    assert plant.nv == 15 and plant.slices == (slice(0, 6), slice(6, 15))
    assert_matches_per_robot(plant, n_states=20, seed=4)


def test_base_placements_move_frames_not_dynamics(followers: list[Robot]) -> None:
    Rz = np.eye(4)
    c, s = math.cos(0.7), math.sin(0.7)
    Rz[:2, :2] = [[c, -s], [s, c]]
    Rz[:3, 3] = [1.0, 2.0, 3.0]
    placements = [np.eye(4), Rz]
    plant = TeamPlant(followers[:2], placements)
    assert_matches_per_robot(plant, n_states=10, seed=5)
    np.testing.assert_array_equal(plant.base_placements[1], Rz)
    model = plant.model
    data = model.createData()
    pinocchio.framesForwardKinematics(model, data, np.zeros(plant.nq))
    tip = data.oMf[model.getFrameId("follower_2/tip")].translation
    l1, l2 = TABLE2[1].lengths
    np.testing.assert_allclose(tip, Rz[:3, :3] @ [l1 + l2, 0, 0] + Rz[:3, 3], atol=1e-12)


def test_default_placements_are_a_line(followers: list[Robot]) -> None:
    plant = TeamPlant(followers)
    for k, T in enumerate(plant.base_placements):
        np.testing.assert_array_equal(T, line_placements(4)[k])
    assert plant.base_placements[3][1, 3] == 1.5


def test_saturate_and_limits(followers: list[Robot]) -> None:
    plant = TeamPlant(followers)
    assert plant.effort_limit.shape == (8,) and np.all(plant.effort_limit == 50.0)
    assert plant.velocity_limit.shape == (8,) and plant.lower.shape == plant.upper.shape == (8,)
    tau = np.linspace(-100, 100, 8)
    sat = plant.saturate(tau)
    np.testing.assert_array_equal(sat, np.clip(tau, -50, 50))
    assert sat is not tau
    with pytest.raises(ValueError):
        plant.effort_limit[0] = 1.0


def test_split(followers: list[Robot]) -> None:
    plant = TeamPlant(followers)
    x = np.arange(8.0)
    parts = plant.split(x)
    assert [p.tolist() for p in parts] == [[0, 1], [2, 3], [4, 5], [6, 7]]


def test_acceleration_does_not_alias(followers: list[Robot]) -> None:
    plant = TeamPlant(followers)
    q = np.zeros(8)
    a1 = plant.acceleration(q, q, q)
    a1_copy = a1.copy()
    plant.acceleration(q + 1.0, q, np.ones(8))
    np.testing.assert_array_equal(a1, a1_copy)


def test_mass_matrix_derivative_matches_central_difference(industrial: list[Robot]) -> None:
    plant = TeamPlant(industrial)
    rng = np.random.default_rng(6)
    eps = 1e-6
    for _ in range(5):
        q, qd, _ = random_state(plant, rng)
        Md = plant.mass_matrix_derivative(q, qd)
        fd = (plant.mass_matrix(q + eps * qd) - plant.mass_matrix(q - eps * qd)) / (2 * eps)
        np.testing.assert_allclose(Md, fd, atol=1e-7 * max(1.0, abs(Md).max()))
        C = plant.coriolis_matrix(q, qd)
        np.testing.assert_allclose(Md, C + C.T, atol=1e-12 * max(1.0, abs(Md).max()))


def test_pickle_round_trip(followers: list[Robot]) -> None:
    plant = TeamPlant(followers, gravity=9.81, disturbance=0.05)
    back = pickle.loads(pickle.dumps(plant))
    q = np.linspace(-1, 1, 8)
    np.testing.assert_array_equal(back.acceleration(q, q, q), plant.acceleration(q, q, q))
    assert back.gravity == 9.81 and back.disturbance == 0.05


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"gravity": -1.0}, "TeamPlant.gravity"),
        ({"gravity": float("inf")}, "TeamPlant.gravity"),
        ({"disturbance": 1.0}, "TeamPlant.disturbance"),
        ({"disturbance": -0.1}, "TeamPlant.disturbance"),
        ({"base_placements": [np.eye(4)]}, "TeamPlant.base_placements"),
        ({"base_placements": [np.eye(4), np.eye(3)]}, "TeamPlant.base_placements[1]"),
        ({"base_placements": [np.eye(4), 2 * np.eye(4)]}, "TeamPlant.base_placements[1]"),
        (
            {"base_placements": [np.eye(4), np.diag([1.0, 1.0, -1.0, 1.0])]},
            "TeamPlant.base_placements[1]",
        ),
    ],
)
def test_invalid_arguments(followers: list[Robot], kwargs: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        TeamPlant(followers[:2], **kwargs)
    assert info.value.field == field


def test_invalid_robots(followers: list[Robot]) -> None:
    with pytest.raises(ScenarioError, match="at least one"):
        TeamPlant([])
    with pytest.raises(ScenarioError, match="duplicate robot name"):
        TeamPlant([followers[0], followers[0]])
    with pytest.raises(ScenarioError, match="must be a Robot"):
        TeamPlant(["follower_1.urdf"])  # type: ignore[list-item]


@pytest.mark.parametrize(
    ("sizes", "threads", "groups", "split"),
    [
        ((2, 2, 2, 2), 1, [(0, 4)], 0),
        ((2, 2, 2, 2), 2, [(0, 2), (2, 4)], 1),
        ((6, 2, 2, 2), 2, [(0, 1), (1, 4)], 1),  # the first half: at least half the joints
        ((2,), 2, [(0, 1)], 0),  # one robot: one thread
        ((20, 20, 20, 20), 2, [(0, 1), (1, 2), (2, 3), (3, 4)], 2),  # chunks of <= 32
    ],
)
def test_native_groups_cut_the_team_in_two_halves_of_chunks(sizes, threads, groups, split):
    from types import SimpleNamespace

    from toolkit.plant.team import native_groups

    robots = [SimpleNamespace(nv=n) for n in sizes]
    assert native_groups(robots, threads) == (groups, split)
