"""Tests of toolkit.control.observer with the channel, driven as ``simulate`` does.

The reading (notes, eq. 18): ``xi_i = eta_i - d_i sum_j a_ij eta_j(t - T)``,
``eta_i' = (S - I) xi_i + d_i sum_j a_ij eta_j'(t - T)``, so ``xi' = (S - I) xi``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.graph import LEADER, CommunicationGraph, Edge
from toolkit.control.leader import Exosystem
from toolkit.control.observer import LEVELS, DistributedObserver
from toolkit.sim.delay_line import DelayLine

W = 0.1 * math.pi
S = np.array([[0, W, 0], [-W, 0, 0], [0, 0, 0]])
V0 = np.array([0.0, 1.0, 1.0])
FOLLOWERS = ("f1", "f2", "f3", "f4")
PAPER_EDGES = [
    ("leader", "f1"),
    ("leader", "f2"),
    ("f1", "f3"),
    ("f2", "f4"),
    ("f3", "f4"),
    ("f4", "f3"),
]
T = 0.5


def leader() -> Exosystem:
    return Exosystem(S, V0)


def v_of(t):
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(W * t), np.cos(W * t), np.ones_like(t)], axis=-1)


def graph(delays: dict[tuple[str, str], float] | float = T) -> CommunicationGraph:
    if isinstance(delays, float):
        delays = {e: delays for e in PAPER_EDGES}
    return CommunicationGraph(FOLLOWERS, [Edge(s, t, delays[(s, t)]) for s, t in PAPER_EDGES])


@dataclass
class Run:
    t: np.ndarray  # (K,)
    est: np.ndarray  # (K, n, 4, m): eta^(k) at step times
    half: np.ndarray  # (K - 1, n, 4, m): eta^(k) at the half-step stage
    xi: np.ndarray  # (K, n, m)
    xi0: np.ndarray  # (n, m)
    h: float


def run(g: CommunicationGraph, h: float, horizon: float, compensate=False, eta0=None) -> Run:
    """Drive the observer and channel exactly as ``toolkit.sim.loop.simulate`` does."""
    lead = leader()
    obs = DistributedObserver(g, lead, compensate)
    n, m = obs.n, obs.m
    eta0 = np.zeros((n, m)) if eta0 is None else np.asarray(eta0, float)
    xi = obs.initial_innovation(eta0)
    v = lead.v0.copy()
    init = np.zeros((n, LEVELS, m))
    init[:, 0] = eta0
    channel = DelayLine(obs.follower_edges.source, obs.follower_edges.delay, h, init)
    E_lead = [lead.transition(c * h) for c in (0.0, 0.5, 1.0)]
    E_obs = [obs.propagator(c * h) for c in (0.0, 0.5, 1.0)]

    def observe(k, stage, xs, vs):
        return obs.estimate(xs, channel.read(k, stage), obs.leader_packets(vs))

    n_steps = round(horizon / h)
    est0 = observe(0, 0, xi, v)
    ests, halves, xis = [est0], [], [xi]
    for k in range(n_steps):
        channel.push(k, est0)
        xi_half, xi1 = xi @ E_obs[1].T, xi @ E_obs[2].T
        v_half, v1 = E_lead[1] @ v, E_lead[2] @ v
        halves.append(observe(k, 1, xi_half, v_half))
        est0 = observe(k, 2, xi1, v1)
        xi, v = xi1, v1
        ests.append(est0)
        xis.append(xi)
    return Run(
        np.arange(n_steps + 1) * h,
        np.array(ests),
        np.array(halves),
        np.array(xis),
        obs.initial_innovation(eta0),
        h,
    )


@pytest.fixture(scope="module")
def plain() -> Run:
    return run(graph(), h=1e-2, horizon=20.0)


@pytest.fixture(scope="module")
def compensated() -> Run:
    return run(graph(), h=1e-2, horizon=20.0, compensate=True)


def at(r: Run, t: float) -> int:
    k = round(float(t) / r.h)
    assert abs(r.t[k] - t) < 1e-9
    return k


# ----------------------------------------------------------------------- (a) innovation


def test_innovation_decays_like_e_minus_t(plain):
    A = S - np.eye(3)
    from scipy.linalg import expm

    for t in (0.0, 1.0, 3.3, 10.0, 20.0):
        k = at(plain, t)
        np.testing.assert_allclose(plain.xi[k], plain.xi0 @ expm(A * t).T, atol=1e-13)
        # e^{St} is orthogonal, so |xi_i(t)| = e^{-t} |xi_i(0)|
        np.testing.assert_allclose(
            np.linalg.norm(plain.xi[k], axis=1),
            math.exp(-t) * np.linalg.norm(plain.xi0, axis=1),
            rtol=1e-9,
            atol=1e-300,
        )


def test_innovation_recomputed_from_the_trajectory(plain):
    """xi_i = eta_i - d_i sum_j a_ij eta_j(t - T), with eta the read-out at step times."""
    g = graph()
    lag = at(plain, T)
    eta = plain.est[:, :, 0]
    for k in range(lag, len(plain.t), 37):
        t = plain.t[k]
        received = g.a_bar @ eta[k - lag] + g.leader_weight[:, None] * v_of(t - T)
        np.testing.assert_allclose(eta[k] - received, plain.xi[k], atol=1e-12)
    # and eq. (18) itself: eta_i' = (S - I) xi_i + d_i sum_j a_ij eta_j'(t - T)
    deta = plain.est[:, :, 1]
    A = S - np.eye(3)
    for k in range(lag, len(plain.t), 41):
        t = plain.t[k]
        received = g.a_bar @ deta[k - lag] + g.leader_weight[:, None] * (v_of(t - T) @ S.T)
        np.testing.assert_allclose(deta[k], plain.xi[k] @ A.T + received, atol=1e-12)


def test_initial_state():
    r = run(graph(), h=1e-2, horizon=0.0, eta0=np.full((4, 3), 0.25))
    np.testing.assert_allclose(r.est[0, :, 0], 0.25)  # eta_i(0) = eta0
    # xi_i(0) = eta0 - received history: the leader's history is v(-T)
    np.testing.assert_allclose(r.xi0[0], 0.25 - v_of(-T), atol=1e-14)
    np.testing.assert_allclose(r.xi0[2], 0.0, atol=1e-14)


# ----------------------------------------------------------------------- (b) no compensation


def test_one_hop_tracks_delayed_leader(plain):
    for t in (0.0, 0.7, 2.0, 9.0, 20.0):
        k = at(plain, t)
        # closed form: eta_1 = xi_1 + v(t - T) (d_1 = 1, only the leader edge)
        np.testing.assert_allclose(plain.est[k, 0, 0], plain.xi[k, 0] + v_of(t - T), atol=1e-12)
        np.testing.assert_allclose(plain.est[k, 1, 0], plain.xi[k, 1] + v_of(t - T), atol=1e-12)
    # for large t: eta_1 -> v(t - T), so the error does not vanish
    lag_error = 2 * math.sin(W * T / 2)  # |v(t) - v(t - T)|
    for t in (10.0, 15.0, 20.0):
        k = at(plain, t)
        err = np.linalg.norm(plain.est[k, 0, 0] - v_of(t))
        xi_norm = np.linalg.norm(plain.xi[k, 0])  # e^{-t} sqrt(2)
        assert err == pytest.approx(lag_error, abs=xi_norm + 1e-12)
        assert np.linalg.norm(plain.est[k, 0, 0] - v_of(t - T)) == pytest.approx(xi_norm)
    # bounded for all time (eq. 19), never vanishing after the transient
    err = np.linalg.norm(plain.est[:, :, 0] - v_of(plain.t)[:, None], axis=2)
    assert err.max() < 3.0
    late = plain.t > 8
    assert err[late].min() > 0.5 * lag_error


def test_two_hops_lag_more(plain):
    """f3, f4 lag about 2T or more: their steady error is larger than f1's."""
    k = at(plain, 20.0)
    errs = np.linalg.norm(plain.est[k, :, 0] - v_of(20.0), axis=1)
    assert errs[2] > 1.5 * errs[0] and errs[3] > 1.5 * errs[1]
    # the constant state of v is reproduced exactly by the averaging
    np.testing.assert_allclose(plain.est[k, :, 0, 2], 1.0, atol=1e-6)
    # steady state of f3, f4: eta = R^{-1} (average of delayed neighbours), with
    # R = e^{-ST}: eta_3 = e^{-ST} (eta_1 + eta_4) / 2, eta_4 = e^{-ST} (eta_2 + eta_3) / 2
    R = leader().transition(-T)
    v = v_of(20.0)
    e1 = R @ v
    # solve x3 = R (e1 + x4)/2, x4 = R (e1 + x3)/2 in the frame of v(t): x = M v
    big = np.block([[np.eye(3), -R / 2], [-R / 2, np.eye(3)]])
    rhs = np.r_[R @ e1 / 2, R @ e1 / 2]
    x = np.linalg.solve(big, rhs)
    np.testing.assert_allclose(plain.est[k, 2, 0], x[:3], atol=1e-6)
    np.testing.assert_allclose(plain.est[k, 3, 0], x[3:], atol=1e-6)


# ----------------------------------------------------------------------- (c) compensation


def test_compensation_converges_to_v(compensated):
    err = np.abs(
        compensated.est[:, :, :3]
        - np.stack(
            [v_of(compensated.t) @ np.linalg.matrix_power(S, k).T for k in range(3)], axis=1
        )[:, None]
    )
    k = at(compensated, 20.0)
    # xi(20)/xi(0) = e^{-20} ~ 2e-9; the delayed chain and the f3 <-> f4 cycle
    # (loop gain 1/4 per 2T) only multiply that by a small factor
    assert err[k].max() < 1e-6
    k10 = at(compensated, 10.0)
    assert err[k10].max() < 1e-2
    assert err[k10].max() > err[k].max()


def test_compensation_beats_the_paper(plain, compensated):
    k = at(plain, 20.0)
    assert np.abs(compensated.est[k, :, 0] - v_of(20.0)).max() < 1e-6
    assert np.abs(plain.est[k, :, 0] - v_of(20.0)).max() > 0.1


def test_compensated_one_hop_closed_form(compensated):
    # leader packets are advanced: eta_1 = xi_1 + v(t)
    for t in (0.0, 1.0, 5.0):
        k = at(compensated, t)
        np.testing.assert_allclose(
            compensated.est[k, 0, 0], compensated.xi[k, 0] + v_of(t), atol=1e-12
        )


# ----------------------------------------------------------------------- (d) derivatives


def kinks(t: np.ndarray, h: float, period: float = T) -> np.ndarray:
    """Samples whose central-difference stencil touches a multiple of T (derivative jumps)."""
    phase = np.abs(t / period - np.round(t / period)) * period
    return phase < 1.5 * h


def test_derivative_levels_match_finite_differences():
    h = 1e-3
    r = run(graph(), h=h, horizon=3.0)
    ok = ~kinks(r.t, h)
    ok[[0, -1]] = False
    inner = np.flatnonzero(ok[1:-1]) + 1
    for level in (0, 1, 2):
        x = r.est[:, :, level]
        fd = (x[inner + 1] - x[inner - 1]) / (2 * h)
        np.testing.assert_allclose(fd, r.est[inner, :, level + 1], atol=1e-5)
    # half-step read-outs lie on the same trajectory: compare with a run at h / 2.
    # Exception: the interval just before a kink at t = kT, where the channel's
    # Hermite interpolant uses the right-hand derivative at the kink (O(h) there).
    fine = run(graph(), h=h / 2, horizon=3.0)
    t_half = r.t[:-1] + h / 2
    smooth = ~kinks(t_half, h)
    np.testing.assert_allclose(r.half[smooth, :, :3], fine.est[1:-1:2][smooth, :, :3], atol=1e-9)
    assert smooth.mean() > 0.98


def test_compensated_derivatives_match_finite_differences():
    h = 1e-3
    r = run(graph(), h=h, horizon=2.0, compensate=True)
    ok = ~kinks(r.t, h)
    inner = np.flatnonzero(ok[1:-1]) + 1
    for level in (0, 1):
        x = r.est[:, :, level]
        fd = (x[inner + 1] - x[inner - 1]) / (2 * h)
        np.testing.assert_allclose(fd, r.est[inner, :, level + 1], atol=1e-5)


# ----------------------------------------------------------------------- (e) zero delays


def test_zero_delay_graph_closed_form():
    g = graph(0.0)
    r = run(g, h=1e-2, horizon=8.0)
    # eta = (I - a_bar)^{-1} (xi + leader_weight v): the delayed formulas with T = 0
    solve = np.linalg.inv(np.eye(4) - g.a_bar)
    for k in range(0, len(r.t), 53):
        t = r.t[k]
        want = solve @ (r.xi[k] + g.leader_weight[:, None] * v_of(t))
        np.testing.assert_allclose(r.est[k, :, 0], want, atol=1e-12)
        # eq. (18) with T = 0
        received = g.a_bar @ r.est[k, :, 1] + g.leader_weight[:, None] * (v_of(t) @ S.T)
        np.testing.assert_allclose(
            r.est[k, :, 1], r.xi[k] @ (S - np.eye(3)).T + received, atol=1e-12
        )
    k = at(r, 8.0)
    assert np.abs(r.est[k, :, 0] - v_of(8.0)).max() < 5e-3
    # with zero delays compensation is the identity
    rc = run(g, h=1e-2, horizon=8.0, compensate=True)
    np.testing.assert_allclose(rc.est, r.est, atol=1e-13)


def test_zero_delay_cycle_inside_a_delayed_graph():
    delays = {e: T for e in PAPER_EDGES}
    delays[("f3", "f4")] = 0.0
    delays[("f4", "f3")] = 0.0
    g = graph(delays)
    r = run(g, h=1e-2, horizon=6.0)
    lag = at(r, T)
    eta = r.est[:, :, 0]
    a_delayed = g.a_bar.copy()
    a_delayed[2, 3] = a_delayed[3, 2] = 0.0
    a_zero = g.a_bar - a_delayed
    for k in range(lag, len(r.t), 29):
        t = r.t[k]
        received = (
            a_delayed @ eta[k - lag] + a_zero @ eta[k] + g.leader_weight[:, None] * v_of(t - T)
        )
        np.testing.assert_allclose(eta[k] - received, r.xi[k], atol=1e-12)
    # same as the fully delayed graph for the one-hop followers
    full = run(graph(), h=1e-2, horizon=6.0)
    np.testing.assert_allclose(r.est[:, :2], full.est[:, :2], atol=1e-13)


@settings(max_examples=15, deadline=None)
@given(
    st.lists(st.sampled_from([0.0, 0.02, 0.05, 0.3]), min_size=6, max_size=6),
    st.floats(-1, 1),
)
def test_mixed_delays_innovation_identity(delay_list, e0):
    """For any delays (whole steps), xi recomputed from the trajectory is e^{(S-I)t} xi(0)."""
    h = 1e-2
    delays = dict(zip(PAPER_EDGES, delay_list, strict=True))
    g = graph(delays)
    r = run(g, h=h, horizon=2.0, eta0=np.full((4, 3), e0))
    eta = r.est[:, :, 0]
    n = 4
    for k in range(0, len(r.t), 17):
        t = r.t[k]
        got = eta[k].copy()
        for i in range(n):
            for j in range(n + 1):
                if not g.adjacency[i, j]:
                    continue
                d = g.delays[i, j]
                lagk = round(float(d) / h)
                if j == n:
                    pkt = v_of(t - d)
                elif k - lagk >= 0:
                    pkt = eta[k - lagk, j]
                else:
                    pkt = np.full(3, e0)  # history before 0
                got[i] -= g.d[i] * pkt
        np.testing.assert_allclose(got, r.xi[k], atol=1e-12)


def test_locality_of_readout():
    """Follower i's read-out depends on xi_i and its incoming packets only."""
    g = CommunicationGraph(
        FOLLOWERS,
        [Edge(LEADER, "f1", T), Edge("f1", "f2", T), Edge("f2", "f3", T), Edge(LEADER, "f4", T)],
    )
    obs = DistributedObserver(g, leader())
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(4, 3))
    fpk = rng.normal(size=(len(obs.follower_edges.target), LEVELS, 3))
    lpk = obs.leader_packets(v_of(1.0))
    base = obs.estimate(xi, fpk, lpk)
    xi2 = xi.copy()
    xi2[1] += 1.0
    moved = obs.estimate(xi2, fpk, lpk)
    np.testing.assert_array_equal(moved[[0, 2, 3]], base[[0, 2, 3]])
    assert not np.allclose(moved[1], base[1])


# --------------------------------------------------------------------------- no delayed edge


def _wide_team(n: int, shape: str) -> dict:
    """A scenario dict of n 2-link followers: a star from the leader, or a zero-delay chain."""
    names = [f"f{i + 1}" for i in range(n)]
    if shape == "star":
        edges = [["leader", x, 0.1] for x in names]
    else:
        edges = [["leader", names[0]], *([a, b] for a, b in itertools.pairwise(names))]
    curve = {"offset": 0.2, "amplitude": 0.5, "rate": 0.5}
    return {
        "name": "wide",
        "sim": {"horizon": 0.02, "step": 0.001},
        "followers": [{"name": x, "robot": "follower_1", "q0": [0.5, 0.3]} for x in names],
        "graph": {"delay": 0.0, "edges": edges},
        "leader": {"posture": {"amplitude": 0.1, "omega": 0.5}},
        "constraint": {"kind": "envelope", "ka": curve, "kb": curve},
        "controller": {"laws": ["algorithm1"]},
    }


@pytest.mark.parametrize("n", [31, 32, 100])
@pytest.mark.parametrize("shape", ["star", "zero_delay_chain"])
def test_teams_without_a_delayed_follower_edge_run_on_the_sparse_path(n, shape, monkeypatch):
    """No delayed follower-to-follower edge: the sparse scatter (n >= 32) has E = 0."""
    from toolkit.control import observer as observer_module
    from toolkit.scenario import parse_scenario
    from toolkit.sim.loop import run_once

    scenario = parse_scenario(_wide_team(n, shape))
    sparse = run_once(scenario)
    assert sparse.meta.status == "complete"
    monkeypatch.setattr(observer_module, "SPARSE_FROM", 10**9)  # the dense reference
    dense = run_once(scenario)
    for name in ("eta", "q", "Z1"):
        np.testing.assert_allclose(sparse[name], dense[name], rtol=1e-12, atol=1e-12)
