"""The compiled laws equal the numpy reference laws to round-off."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control import compiled
from toolkit.control.constraint import EnvelopeValues
from toolkit.control.laws import LAWS, PAPER_GAINS, ControlLaw, Measurement, Reference
from toolkit.control.network import RBFNetwork


def _team(law: str, counts=(2, 3, 2)):
    laws = [ControlLaw(law, PAPER_GAINS[law], RBFNetwork.paper(p, nodes=5 + p), p) for p in counts]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    return laws, offsets


def _inputs(rng, nv, n_weights):
    q, qd = rng.normal(size=nv), rng.normal(size=nv)
    q_r, dq_r, ddq_r = q + rng.uniform(-0.5, 0.5, nv), rng.normal(size=nv), rng.normal(size=nv)
    ka, kb = rng.uniform(1.0, 3.0, nv), rng.uniform(1.0, 3.0, nv)
    dk = rng.normal(size=(4, nv))
    RE = np.vstack([q_r, dq_r, ddq_r, ka, kb, dk])
    W = rng.normal(size=n_weights)
    return q, qd, RE, W


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_compiled_matches_reference(law, seed):
    rng = np.random.default_rng(seed)
    laws, off = _team(law)
    packed = compiled.pack(laws, off)
    nv = int(off[-1])
    q, qd, RE, W = _inputs(rng, nv, packed.n_weights)
    tau, dW = np.empty(nv), np.empty(packed.n_weights)
    Z1, Z2, r = np.empty(nv), np.empty(nv), np.empty(nv)
    code = compiled.evaluate(
        q,
        qd,
        W,
        RE,
        packed.layout,
        packed.gains,
        packed.K2,
        packed.centers,
        packed.widths,
        tau,
        dW,
        Z1,
        Z2,
        r,
        *compiled.work_arrays(packed),
    )
    assert code == -1
    for i, ref_law in enumerate(laws):
        j = slice(off[i], off[i + 1])
        p, nodes = ref_law.p, ref_law.network.nodes
        w0 = packed.layout[i, compiled.I_WOFF]
        Wi = W[w0 : w0 + nodes * p].reshape(1, nodes, p)
        env = EnvelopeValues(*(RE[k, j][None] for k in range(3, 9)))
        out = ref_law(
            Measurement(q[j][None], qd[j][None]),
            Reference(RE[0, j][None], RE[1, j][None], RE[2, j][None]),
            env,
            Wi,
        )
        np.testing.assert_allclose(tau[j], out.tau[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            dW[w0 : w0 + nodes * p], out.W_dot[0].ravel(), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(Z2[j], out.Z2[0], rtol=1e-12, atol=1e-12)


def test_barrier_crossing_returns_the_joint():
    laws, off = _team("algorithm1")
    packed = compiled.pack(laws, off)
    nv = int(off[-1])
    q, qd, RE, W = _inputs(np.random.default_rng(0), nv, packed.n_weights)
    RE[0, 4] = q[4] - RE[4, 4]  # Z1 = kb exactly on joint 4
    bufs = [np.empty(nv), np.empty(packed.n_weights), np.empty(nv), np.empty(nv), np.empty(nv)]
    code = compiled.evaluate(
        q,
        qd,
        W,
        RE,
        packed.layout,
        packed.gains,
        packed.K2,
        packed.centers,
        packed.widths,
        *bufs,
        *compiled.work_arrays(packed),
    )
    assert code == 4
