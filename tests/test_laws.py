"""Tests of toolkit.control.laws: Algorithm 1, Algorithm 2 and the sign variant."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.constraint import (
    EnvelopeValues,
    ErrorEnvelope,
    ExpCurve,
    OutputBounds,
    barrier_gain_rate,
)
from toolkit.control.laws import (
    LAWS,
    PAPER_GAINS,
    BarrierReached,
    ControlLaw,
    Gains,
    Measurement,
    Reference,
    group_by_joint_count,
)
from toolkit.control.network import RBFNetwork
from toolkit.errors import ControllerError

P = 2


@dataclass(frozen=True)
class SpyNetwork(RBFNetwork):
    """The paper network that also records its inputs z = [q, q', r, r']."""

    seen: list = field(default_factory=list, compare=False)

    def __call__(self, z):
        self.seen.append(np.array(z))
        return super().__call__(z)


def spy(p: int = P) -> SpyNetwork:
    base = RBFNetwork.paper(p)
    return SpyNetwork(base.centers, base.widths)


def envelope_values(g: int, ka=1.5, kb=2.0, dka=-0.3, dkb=-0.4, ddka=0.1, ddkb=0.2):
    def full(x):
        return np.full((g, P), float(x))

    return EnvelopeValues(full(ka), full(kb), full(dka), full(dkb), full(ddka), full(ddkb))


def sample(g: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    meas = Measurement(rng.uniform(-1, 1, (g, P)), rng.uniform(-1, 1, (g, P)))
    ref = Reference(
        meas.q + rng.uniform(-0.5, 0.5, (g, P)),
        rng.uniform(-1, 1, (g, P)),
        rng.uniform(-1, 1, (g, P)),
    )
    return meas, ref


def by_hand(gains: Gains, meas, ref, env):
    """Z1, r, Z2, X of eq. (14)-(17), per joint."""
    Z1 = meas.q - ref.q_r
    kbar, _ = barrier_gain_rate(env, gains.beta)
    r = ref.dq_r - (gains.k1 + kbar) * Z1
    Z2 = meas.qd - r
    k = np.where(Z1 > 0, env.kb, env.ka)
    X = 1.0 / (k**2 - Z1**2)
    return Z1, r, Z2, X


# ----------------------------------------------------------------------- torques


def test_algorithm1_zero_weights_by_hand():
    gains = PAPER_GAINS["algorithm1"]
    law = ControlLaw("algorithm1", gains, RBFNetwork.paper(P), P)
    meas, ref = sample(3)
    env = envelope_values(3)
    W = np.zeros(law.weights_shape(3))
    out = law(meas, ref, env, W)
    Z1, r, Z2, X = by_hand(gains, meas, ref, env)
    np.testing.assert_allclose(out.Z1, Z1)
    np.testing.assert_allclose(out.r, r)
    np.testing.assert_allclose(out.Z2, Z2)
    np.testing.assert_allclose(out.tau, -20.0 * Z2 - X * Z1, rtol=1e-12)
    # W' = alpha (phi Z2^T - mu W) = alpha phi Z2^T at W = 0
    phi = law.network(np.concatenate([meas.q, meas.qd, out.r, spy_dr(gains, meas, ref, env)], -1))
    np.testing.assert_allclose(out.W_dot, gains.alpha * phi[:, :, None] * Z2[:, None, :])


def spy_dr(gains, meas, ref, env):
    Z1 = meas.q - ref.q_r
    kbar, dkbar = barrier_gain_rate(env, gains.beta)
    return ref.ddq_r - (gains.k1 + kbar) * (meas.qd - ref.dq_r) - dkbar * Z1


def test_x_uses_kb_for_positive_and_ka_for_negative_z1():
    gains = Gains(k1=1.0, K2=1.0)
    law = ControlLaw("algorithm1", gains, RBFNetwork.paper(P), P)
    meas = Measurement(np.array([[0.5, -0.5]]), np.zeros((1, P)))
    ref = Reference(np.zeros((1, P)), np.zeros((1, P)), np.zeros((1, P)))
    env = EnvelopeValues(*(np.full((1, P), x) for x in (1.0, 2.0, 0.0, 0.0, 0.0, 0.0)))
    out = law(meas, ref, env, np.zeros(law.weights_shape(1)))
    X = np.array([1 / (2.0**2 - 0.25), 1 / (1.0**2 - 0.25)])
    kbar = 1.0  # sqrt(beta) with constant envelopes
    Z2 = meas.qd - (0 - (1.0 + kbar) * meas.q)
    np.testing.assert_allclose(out.tau, -Z2 - X * meas.q)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(-3, 3), st.floats(0.01, 3))
def test_weights_enter_as_minus_w_transpose_phi(seed, wscale, mu):
    gains = Gains(k1=5.0, K2=(3.0, 7.0), alpha=0.7, mu=mu)
    net = spy()
    law = ControlLaw("algorithm1", gains, net, P)
    meas, ref = sample(2, seed)
    env = envelope_values(2)
    rng = np.random.default_rng(seed + 1)
    W = wscale * rng.normal(size=law.weights_shape(2))
    out = law(meas, ref, env, W)
    phi = RBFNetwork.paper(P)(net.seen[-1])
    Z1, _, Z2, X = by_hand(gains, meas, ref, env)
    want = -np.array([3.0, 7.0]) * Z2 - X * Z1 - np.einsum("glp,gl->gp", W, phi)
    np.testing.assert_allclose(out.tau, want, rtol=1e-10, atol=1e-12)
    # W' = alpha (phi Z2^T - mu W)  (eq. 21)
    np.testing.assert_allclose(
        out.W_dot, 0.7 * (phi[:, :, None] * Z2[:, None, :] - mu * W), rtol=1e-10, atol=1e-12
    )


def test_algorithm2_saturation_and_no_leakage():
    gains = Gains(k1=20.0, K2=20.0, alpha=2.0, mu=10.0, iota=80.0, delta=0.5)  # mu ignored
    net = spy()
    a1 = ControlLaw("algorithm1", gains, net, P)
    a2 = ControlLaw("algorithm2", gains, net, P)
    meas, ref = sample(4, seed=5)
    env = envelope_values(4)
    W = np.random.default_rng(9).normal(size=a1.weights_shape(4))
    o1, o2 = a1(meas, ref, env, W), a2(meas, ref, env, W)
    sat = np.clip(o2.Z2 / 0.5, -1, 1)
    np.testing.assert_allclose(o2.tau, o1.tau - 80.0 * sat, rtol=1e-12)
    phi = RBFNetwork.paper(P)(net.seen[-1])
    # Algorithm 2: W' = alpha phi Z2^T, no leakage mu (eq. 48)
    np.testing.assert_allclose(o2.W_dot, 2.0 * phi[:, :, None] * o2.Z2[:, None, :])
    assert a2.mu == 0.0


def test_sat_inside_and_outside_boundary_layer():
    gains = Gains(k1=1.0, K2=1.0, iota=10.0, delta=0.5)
    law = ControlLaw("algorithm2", gains, RBFNetwork.paper(P), P)
    ref = Reference(np.zeros((1, P)), np.zeros((1, P)), np.zeros((1, P)))
    env = EnvelopeValues(*(np.full((1, P), x) for x in (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)))
    meas = Measurement(np.zeros((1, P)), np.array([[0.2, -3.0]]))  # Z1 = 0, Z2 = q'
    out = law(meas, ref, env, np.zeros(law.weights_shape(1)))
    np.testing.assert_allclose(out.tau, [[-0.2 - 10 * 0.4, 3.0 + 10.0]])


def test_sign_variant():
    gains = PAPER_GAINS["sign"]
    a1 = ControlLaw("algorithm1", gains, RBFNetwork.paper(P), P)
    sg = ControlLaw("sign", gains, RBFNetwork.paper(P), P)
    meas, ref = sample(3, seed=2)
    env = envelope_values(3)
    W = np.random.default_rng(4).normal(size=a1.weights_shape(3))
    o1, o2 = a1(meas, ref, env, W), sg(meas, ref, env, W)
    np.testing.assert_allclose(o2.tau, o1.tau - 80.0 * np.sign(o2.Z2), rtol=1e-12)
    np.testing.assert_allclose(o2.W_dot, o1.W_dot)  # W' as Algorithm 1 (with leakage)
    assert sg.mu == 10.0


def test_paper_gains_table():
    assert PAPER_GAINS["algorithm1"] == Gains(k1=10, K2=20, alpha=1, mu=10, beta=1)
    a2 = PAPER_GAINS["algorithm2"]
    assert (a2.k1, a2.mu, a2.iota, a2.delta) == (20, 0, 80, 0.5)
    sg = PAPER_GAINS["sign"]
    assert (sg.k1, sg.mu, sg.iota) == (20, 10, 80)
    assert set(PAPER_GAINS) == set(LAWS)


# ----------------------------------------------------------------------- barrier


@pytest.mark.parametrize(
    ("q", "hit"), [(2.0, (0, 1)), (2.5, (0, 1)), (-1.5, (0, 1)), (-9.0, (0, 1))]
)
def test_barrier_reached(q, hit):
    law = ControlLaw("algorithm1", PAPER_GAINS["algorithm1"], RBFNetwork.paper(P), P)
    meas = Measurement(np.array([[0.0, q], [0.0, 0.0]]), np.zeros((2, P)))
    ref = Reference(np.zeros((2, P)), np.zeros((2, P)), np.zeros((2, P)))
    env = envelope_values(2, ka=1.5, kb=2.0)
    with pytest.raises(BarrierReached) as info:
        law(meas, ref, env, np.zeros(law.weights_shape(2)))
    c = info.value.crossing
    assert (c.follower, c.joint) == hit
    assert c.z1 == q and c.lower == -1.5 and c.upper == 2.0


def test_just_inside_barrier_is_fine():
    law = ControlLaw("algorithm1", PAPER_GAINS["algorithm1"], RBFNetwork.paper(P), P)
    meas = Measurement(np.array([[1.999, -1.499]]), np.zeros((1, P)))
    ref = Reference(np.zeros((1, P)), np.zeros((1, P)), np.zeros((1, P)))
    out = law(meas, ref, envelope_values(1, ka=1.5, kb=2.0), np.zeros(law.weights_shape(1)))
    assert np.all(np.isfinite(out.tau))
    assert out.tau[0, 0] < -100 and out.tau[0, 1] > 100  # X grows near the barrier


# ----------------------------------------------------------------------- r' consistency


def trajectory(t):
    """A smooth trajectory: q, q' of the follower and q_r, q_r', q_r'' of the reference."""
    q = np.array([[0.3 * math.sin(1.3 * t) + 0.1, -0.2 * math.cos(0.7 * t)]])
    qd = np.array([[0.39 * math.cos(1.3 * t), 0.14 * math.sin(0.7 * t)]])
    qr = np.array([[0.5 * math.cos(0.4 * t), 0.2 * math.sin(0.9 * t) + 0.05 * t]])
    dqr = np.array([[-0.2 * math.sin(0.4 * t), 0.18 * math.cos(0.9 * t) + 0.05]])
    ddqr = np.array([[-0.08 * math.cos(0.4 * t), -0.162 * math.sin(0.9 * t)]])
    return Measurement(q, qd), Reference(qr, dqr, ddqr)


@pytest.mark.parametrize("law_name", LAWS)
@pytest.mark.parametrize("kind", ["envelope", "bounds"])
def test_dr_is_the_time_derivative_of_r(law_name, kind):
    if kind == "envelope":
        envelope = ErrorEnvelope(
            ExpCurve(np.full(P, 1.8), 15.0, np.full(P, 0.8)),
            ExpCurve(np.full(P, 2.2), 15.0, np.full(P, 0.5)),
        )
    else:
        envelope = OutputBounds(
            ExpCurve(np.full(P, -2.0), -5.0, np.full(P, 0.6)),
            ExpCurve(np.full(P, 2.5), 4.0, np.full(P, 0.3)),
        )
    net = spy()
    law = ControlLaw(law_name, PAPER_GAINS[law_name], net, P)
    W = np.zeros(law.weights_shape(1))

    def eval_at(t):
        meas, ref = trajectory(t)
        env = envelope.evaluate(t, ref.q_r[0], ref.dq_r[0], ref.ddq_r[0])
        env = EnvelopeValues(*(x[None] for x in env))
        out = law(meas, ref, env, W)
        z = net.seen[-1][0]
        return meas, out, z

    eps = 1e-5
    for t in (0.05, 0.8, 2.0, 5.5, 11.0):
        meas, out, z = eval_at(t)
        # z = [q, q', r, r']
        np.testing.assert_allclose(z[:P], meas.q[0])
        np.testing.assert_allclose(z[P : 2 * P], meas.qd[0])
        np.testing.assert_allclose(z[2 * P : 3 * P], out.r[0])
        r_plus = eval_at(t + eps)[1].r[0]
        r_minus = eval_at(t - eps)[1].r[0]
        fd = (r_plus - r_minus) / (2 * eps)
        np.testing.assert_allclose(z[3 * P :], fd, rtol=1e-6, atol=1e-6)


# ----------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kw",
    [
        {"k1": -1.0},
        {"k1": 0.0},
        {"k1": math.nan},
        {"K2": -20.0},
        {"K2": (20.0, math.nan)},
        {"K2": (20.0, 0.0)},
        {"alpha": -1.0},
        {"alpha": math.inf},
        {"mu": -0.1},
        {"mu": math.nan},
        {"beta": 0.0},
        {"iota": -80.0},
        {"delta": 0.0},
        {"delta": math.nan},
    ],
)
def test_invalid_gains(kw):
    with pytest.raises(ControllerError):
        Gains(**kw)


@pytest.mark.parametrize(
    "kw", [{"k1": True}, {"k1": "10"}, {"K2": "abc"}, {"K2": (1.0, "x")}, {"alpha": None}]
)
def test_gains_of_wrong_type(kw):
    with pytest.raises(ControllerError):
        Gains(**kw)


def test_zero_leakage_and_iota_allowed():
    Gains(mu=0.0, iota=0.0)


def test_numpy_scalar_gains_accepted():
    g = Gains(k1=np.float32(10.0), K2=np.array([20.0, 30.0]), alpha=np.int64(1), mu=np.float64(0))
    law = ControlLaw("algorithm1", g, RBFNetwork.paper(P), P)
    np.testing.assert_array_equal(law.K2, [20.0, 30.0])


def test_unknown_law_and_network_mismatch():
    with pytest.raises(ControllerError, match="unknown"):
        ControlLaw("algorithm3", Gains(), RBFNetwork.paper(P), P)
    with pytest.raises(ControllerError, match="R\\^8"):
        ControlLaw("algorithm1", Gains(), RBFNetwork.paper(P), 3)


# ----------------------------------------------------------------------- locality


@pytest.mark.parametrize("law_name", LAWS)
def test_locality(law_name):
    law = ControlLaw(law_name, PAPER_GAINS[law_name], RBFNetwork.paper(P), P)
    g = 4
    meas, ref = sample(g, seed=11)
    env = envelope_values(g)
    W = np.random.default_rng(12).normal(size=law.weights_shape(g))
    base = law(meas, ref, env, W)
    j = 2
    rng = np.random.default_rng(13)

    def bump(x):
        x = x.copy()
        x[j] += rng.uniform(0.05, 0.2, size=x[j].shape)
        return x

    meas2 = Measurement(bump(meas.q), bump(meas.qd))
    ref2 = Reference(bump(ref.q_r), bump(ref.dq_r), bump(ref.ddq_r))
    env2 = EnvelopeValues(*(bump(x) for x in env))
    W2 = bump(W)
    moved = law(meas2, ref2, env2, W2)
    others = [i for i in range(g) if i != j]
    for a, b in zip(base, moved, strict=True):
        np.testing.assert_array_equal(a[others], b[others])
        assert not np.array_equal(a[j], b[j])


def test_group_by_joint_count():
    groups = group_by_joint_count([2, 3, 2, 6, 3])
    assert list(groups) == [2, 3, 6]
    np.testing.assert_array_equal(groups[2], [0, 2])
    np.testing.assert_array_equal(groups[3], [1, 4])
    np.testing.assert_array_equal(groups[6], [3])
