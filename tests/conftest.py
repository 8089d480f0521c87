"""Shared fixtures and helpers: short variants of the paper scenario, the paper's plain
data, one law evaluation by hand, and a row of metrics."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from importlib import resources
from typing import NamedTuple

import numpy as np
import pytest

from toolkit.control.graph import Edge
from toolkit.control.laws import FollowerContext, get_law
from toolkit.control.rbf import RBFNetwork
from toolkit.records.metrics import Metrics
from toolkit.scenario import NetworkSpec, Scenario, load_scenario


@pytest.fixture(scope="module")
def paper_data() -> dict:
    """The embedded paper scenario as plain data (the parsed TOML), fresh per module."""
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    return tomllib.loads(text)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    """The embedded paper scenario, loaded once per module."""
    return load_scenario()


def mutate(data: dict, path: str, value=None, delete: bool = False) -> dict:
    """A deep copy of ``data`` with the entry at ``path`` ("a/0/b") set or deleted."""
    d = copy.deepcopy(data)
    keys = [int(k) if k.isdigit() else k for k in path.split("/")]
    node = d
    for k in keys[:-1]:
        node = node[k]
    if delete:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


# ----------------------------------------------------------------------- one law, by hand

P = 2
"""Joints of the follower the law helpers evaluate."""
PAPER_NET = NetworkSpec()


def context(p: int = P, network: NetworkSpec = PAPER_NET) -> FollowerContext:
    """A follower of ``p`` joints: limits ±pi rad, 3 rad/s, 50 N·m."""
    ones = np.ones(p)
    return FollowerContext(0, "f", p, -np.pi * ones, np.pi * ones, 3 * ones, 50 * ones, network)


class Out(NamedTuple):
    tau: np.ndarray
    dstate: np.ndarray
    diag: np.ndarray
    work: np.ndarray


def call(name, q, qd, ref, env, *, state=None, nominal=None, python=False, **gains) -> Out:
    """Evaluate a law for one follower (compiled, or its py_func reference)."""
    law = get_law(name)
    fl = law.for_follower(law.make_gains(**gains), context(len(q)))
    state = np.zeros(fl.n_state) if state is None else np.asarray(state, float)
    nominal = np.zeros((0, len(q))) if nominal is None else nominal
    p = len(q)
    out = Out(np.zeros(p), np.zeros(fl.n_state), np.zeros((law.n_diag, p)), np.zeros(fl.n_scratch))
    fn = law.reference if python else law.kernel
    fn(0.3, q, qd, ref, env, fl.gain_matrix, fl.consts, state, nominal, *out)
    return out


def sample(seed: int = 0):
    """Random ``q``, ``q'`` and ``ref`` (4, P) of one follower."""
    rng = np.random.default_rng(seed)
    q, qd = rng.uniform(-1, 1, P), rng.uniform(-1, 1, P)
    ref = np.vstack([q + rng.uniform(-0.5, 0.5, P), rng.uniform(-1, 1, (3, P))])
    return q, qd, ref


def env_rows(ka=1.5, kb=2.0, dka=-0.3, dkb=-0.4, ddka=0.1, ddkb=0.2) -> np.ndarray:
    """An envelope block (6, P), the same on every joint."""
    return np.array([[x] * P for x in (ka, kb, dka, dkb, ddka, ddkb)], dtype=float)


def by_hand(k1, beta, q, qd, ref, env):
    """Z1, r, Z2, X of eq. (14)-(17), per joint."""
    ka, kb, dka, dkb = env[0], env[1], env[2], env[3]
    Z1 = q - ref[0]
    kbar = np.sqrt(beta + (dka / ka) ** 2 + (dkb / kb) ** 2)
    r = ref[1] - (k1 + kbar) * Z1
    k = np.where(Z1 > 0, kb, ka)
    return Z1, r, qd - r, 1.0 / (k**2 - Z1**2)


def paper_phi(z: np.ndarray) -> np.ndarray:
    """The paper network's features at ``z`` (4 P,)."""
    return RBFNetwork.paper(P)(z)


# ----------------------------------------------------------------------- metrics


def paper_metrics(law: str, comp: bool = False, **kw) -> Metrics:
    """A row of metrics like the paper scenario's, with ``kw`` replaced."""
    base = dict(
        law=law, compensate=comp, status="complete",
        transient_start=3.0, settled_start=5.0, steady_start=10.0,
        max_z1_transient=[0.067, 0.035], max_z2_transient=[0.9, 0.44],
        max_tau_transient=[18.0, 8.8], leader_error_settled=[0.34, 0.97],
        torque_tv_settled=66.7, rms_z1_steady=0.0325, leader_error_steady=[0.27, 0.97],
        rms_leader_error_steady=0.3, observer_error_steady=0.5, barrier_violations=0,
        min_barrier_margin=1.75, min_relative_margin=0.5, duration=20.0, wall_time=0.4,
    )  # fmt: skip
    base.update(kw)
    return Metrics(**base)


# ----------------------------------------------------------------------- the paper scenario


#: The paper team's graph with zero-delay edges (one of them in a cycle) and one delay that is not
#: a whole number of steps: the edge cases of the delay lines.
ZERO_AND_FRACTIONAL_EDGES = (
    Edge("leader", "f1", 0.0),
    Edge("leader", "f2", 0.0123),
    Edge("f1", "f3", 0.0),
    Edge("f2", "f4", 0.2),
    Edge("f3", "f4", 0.0),
    Edge("f4", "f3", 0.0),
)


def shortened(scenario: Scenario, horizon: float, step: float | None = None, **sim) -> Scenario:
    """The scenario with another horizon (and step or other sim fields)."""
    fields = {"horizon": horizon, **sim}
    if step is not None:
        fields["step"] = step
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, **fields))


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The embedded paper scenario."""
    return load_scenario()


def native_or_skip() -> None:
    """Skip the calling test unless this process runs the native path (the shim is built)."""
    from toolkit.plant.native import NATIVE, dynamics_path
    from toolkit.plant.native.library import path_reason

    if dynamics_path() != NATIVE:
        pytest.skip(f"the native path is off here ({path_reason()})")


@pytest.fixture
def on_path(monkeypatch):
    """Switch the process to a path for one run: ``on_path("0")`` is the Python ``aba``."""
    import toolkit.plant.native.library as library

    def switch(mode: str) -> None:
        monkeypatch.setenv(library.ENV_NATIVE, mode)
        library.reset()

    yield switch
    library.reset()


@pytest.fixture(scope="module")
def server():
    """A meshcat replay server for the module's tests (skipped where it cannot start)."""
    from toolkit.viz.replay import ReplayError, ReplayServer

    try:
        srv = ReplayServer.start()
    except ReplayError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"the meshcat server cannot start here: {exc}")
    yield srv
    srv.stop()
