"""Tests of toolkit.control.leader: Assumption 3, closed-form state, sinusoid leaders."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.leader import Exosystem, sinusoid_leader
from toolkit.errors import LeaderError

W = 0.1 * math.pi
PAPER_S = np.array([[0, W, 0], [-W, 0, 0], [0, 0, 0]])
PAPER_V0 = np.array([0.0, 1.0, 1.0])
PAPER_F = np.array([[0, math.pi / 6, math.pi / 2], [0, 2 * math.pi / 3, 0]])


def closed_form(t):
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(W * t), np.cos(W * t), np.ones_like(t)], axis=-1)


# ----------------------------------------------------------------------- Assumption 3


@pytest.mark.parametrize(
    "S",
    [
        [[0.1]],
        [[-0.1]],
        [[0.0, 1.0], [1.0, 0.0]],  # eigenvalues +-1
        [[0.01, 1.0], [-1.0, 0.01]],  # slowly growing oscillator
        [[0.0, 1.0], [0.0, 0.0]],  # Jordan block: v grows linearly
        [[0.0, 0.0], [0.0, 0.0]],  # repeated zero eigenvalue
        # two oscillators of the same frequency: repeated +-i
        [[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0]],
        # resonant Jordan block of an oscillator: unbounded t sin t
        [[0, 1, 1, 0], [-1, 0, 0, 1], [0, 0, 0, 1], [0, 0, -1, 0]],
    ],
)
def test_assumption3_refused(S):
    S = np.array(S, dtype=float)
    with pytest.raises(LeaderError) as info:
        Exosystem(S, np.ones(S.shape[0]))
    assert info.value.eigenvalues is not None


@pytest.mark.parametrize(
    ("S", "v0"),
    [
        (np.ones((2, 3)), np.ones(2)),
        (np.eye(2) * 0, np.ones(3)),
        (np.array([[0.0, math.nan], [0.0, 0.0]]), np.ones(2)),
        (PAPER_S, np.array([0.0, math.inf, 1.0])),
    ],
)
def test_bad_shapes_and_values(S, v0):
    with pytest.raises(LeaderError):
        Exosystem(S, v0)


def test_paper_leader_accepted():
    leader = Exosystem(PAPER_S, PAPER_V0)
    assert leader.m == 3
    np.testing.assert_allclose(np.sort(leader.eigenvalues.imag), [-W, 0.0, W], atol=1e-12)
    np.testing.assert_allclose(leader.eigenvalues.real, 0.0, atol=1e-12)


def test_non_normal_oscillator_accepted():
    # eigenvalues +-2i, simple, S not skew-symmetric: v bounded, accepted
    leader = Exosystem(np.array([[0.0, 4.0], [-1.0, 0.0]]), np.array([1.0, 0.0]))
    v = leader.state(np.linspace(0, 20, 50))
    assert np.abs(v).max() < 2.0 + 1e-9


# ----------------------------------------------------------------------- state(t)


def test_state_closed_form_paper():
    leader = Exosystem(PAPER_S, PAPER_V0)
    t = np.linspace(-3.0, 40.0, 97)
    np.testing.assert_allclose(leader.state(t), closed_form(t), atol=1e-12)
    np.testing.assert_allclose(leader.state(2.5), closed_form(2.5), atol=1e-13)
    assert leader.state(2.5).shape == (3,)
    assert leader.state(t).shape == (97, 3)
    # q_leader = [pi/6 cos wt + pi/2, 2 pi/3 cos wt]
    q = leader.state(t) @ PAPER_F.T
    np.testing.assert_allclose(q[:, 0], math.pi / 6 * np.cos(W * t) + math.pi / 2, atol=1e-12)
    np.testing.assert_allclose(q[:, 1], 2 * math.pi / 3 * np.cos(W * t), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50))
def test_transition_semigroup(t1, t2):
    leader = Exosystem(PAPER_S, PAPER_V0)
    np.testing.assert_allclose(
        leader.transition(t1) @ leader.transition(t2), leader.transition(t1 + t2), atol=1e-10
    )
    # S is skew: e^{St} is orthogonal, |v| is conserved
    assert np.linalg.norm(leader.state(t1)) == pytest.approx(math.sqrt(2), abs=1e-10)


def test_state_arrays_read_only():
    leader = Exosystem(PAPER_S, PAPER_V0)
    with pytest.raises(ValueError):
        leader.S[0, 0] = 1.0
    with pytest.raises(ValueError):
        leader.v0[0] = 1.0


# ----------------------------------------------------------------------- sinusoid_leader


def evaluate(leader: Exosystem, F: np.ndarray, t: np.ndarray) -> np.ndarray:
    return leader.state(t) @ F.T


def test_paper_leader_from_sinusoids():
    # q1 = pi/6 sin(wt + pi/2) + pi/2 = pi/6 cos wt + pi/2, q2 = 2pi/3 cos wt
    leader, F = sinusoid_leader(
        [math.pi / 6, 2 * math.pi / 3], W, [math.pi / 2, math.pi / 2], [math.pi / 2, 0.0]
    )
    assert leader.m == 3
    np.testing.assert_allclose(leader.S, PAPER_S, atol=1e-15)
    np.testing.assert_allclose(leader.v0, PAPER_V0)
    np.testing.assert_allclose(F, PAPER_F, atol=1e-15)


joint = st.tuples(
    st.floats(-3, 3).filter(lambda a: abs(a) > 1e-3),  # amplitude
    st.sampled_from([0.0, 0.2, 0.5, 1.0, 2.0, 3.7]),  # frequency (distinct values)
    st.floats(-math.pi, math.pi),  # phase
    st.floats(-2, 2),  # bias
)


@settings(max_examples=100, deadline=None)
@given(st.lists(joint, min_size=1, max_size=5))
def test_sinusoid_leader_reproduces(joints):
    amp, omega, phase, bias = (np.array(x) for x in zip(*joints, strict=True))
    leader, F = sinusoid_leader(amp, omega, phase, bias)
    assert F.shape == (len(joints), leader.m)
    # simple eigenvalues on the imaginary axis (Exosystem validated them); one pair
    # per distinct non-zero frequency, one constant state at most
    n_freq = len({w for w in omega if w > 0})
    assert leader.m in (2 * n_freq, 2 * n_freq + 1)
    t = np.linspace(0.0, 12.0, 41)
    expected = amp * np.sin(np.outer(t, omega) + phase) + bias
    np.testing.assert_allclose(evaluate(leader, F, t), expected, atol=1e-9)


def test_shared_frequency_gives_simple_eigenvalues():
    leader, F = sinusoid_leader([1.0, 2.0, 0.5], [0.7, 0.7, 0.7], [0.0, 1.0, -2.0], 0.0)
    assert leader.m == 2  # one oscillator pair shared by all three joints
    eig = np.sort_complex(leader.eigenvalues)
    np.testing.assert_allclose(eig, [-0.7j, 0.7j], atol=1e-12)
    t = np.linspace(0, 10, 23)
    phases = np.array([0.0, 1.0, -2.0])
    expected = np.array([1.0, 2.0, 0.5]) * np.sin(0.7 * t[:, None] + phases)
    np.testing.assert_allclose(evaluate(leader, F, t), expected, atol=1e-10)


def test_scalar_omega_broadcast_and_bias_only():
    leader, F = sinusoid_leader([0.0, 0.0], 1.0, [0.0, 0.0], [0.3, -0.4])
    assert leader.m == 1
    np.testing.assert_allclose(evaluate(leader, F, np.array([0.0, 5.0])), [[0.3, -0.4]] * 2)


@pytest.mark.parametrize(
    "args",
    [
        ([1.0], [-1.0], [0.0], [0.0]),
        ([1.0], [math.nan], [0.0], [0.0]),
        ([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]),
    ],
)
def test_sinusoid_leader_refusals(args):
    with pytest.raises(LeaderError):
        sinusoid_leader(*args)
