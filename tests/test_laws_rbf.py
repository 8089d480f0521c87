"""Tests of toolkit.control.laws.rbf: the network as law constants (centres and widths),
the sizes of the weights and scratch, and the feature and output kernels, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import context

from toolkit.control.laws import rbf
from toolkit.control.rbf import RBFNetwork
from toolkit.errors import ControllerError
from toolkit.scenario import NetworkSpec


@pytest.mark.parametrize("p", [1, 2, 5])
def test_paper_constants_are_the_paper_network(p):
    consts = rbf.network_constants(context(p, NetworkSpec(nodes=7, width=1.5)))
    net = RBFNetwork.paper(p, nodes=7, width=1.5)
    assert consts.shape == (7, 4 * p + 1)
    np.testing.assert_array_equal(consts[:, :-1], net.centers)
    np.testing.assert_array_equal(consts[:, -1], 1.5)


def test_scaled_constants_follow_the_limits():
    ctx = context(2, NetworkSpec(nodes=4, centers="scaled"))
    consts = rbf.network_constants(ctx)
    net = RBFNetwork.scaled(ctx.lower, ctx.upper, ctx.velocity, nodes=4)
    np.testing.assert_array_equal(consts, np.column_stack([net.centers, net.widths]))
    assert consts.shape == (4, 9) and np.all(consts[:, -1] > 0)


def test_unknown_centres_are_refused():
    with pytest.raises(ControllerError, match="'paper' or 'scaled'"):
        rbf.network_constants(context(2, NetworkSpec(centers="grid")))


def test_sizes():
    consts = np.zeros((6, 9))
    assert rbf.weights_size(2, consts) == 12
    assert rbf.features_scratch(2, consts) == 5 * 2 + 6  # z (4 p), phi (l), X (p)


# two nodes in 2-D: centre (0, 0) width 1, centre (1, 1) width 2
CONSTS = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 2.0]])
Z = np.array([1.0, 2.0])
PHI = np.array([math.exp(-(1 + 4) / 1), math.exp(-(0 + 1) / 4)])


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_features_by_hand(python):
    fn = rbf.features.py_func if python else rbf.features
    phi = np.full(2, np.nan)
    fn(Z, CONSTS, phi)
    np.testing.assert_allclose(phi, PHI, rtol=1e-15)


def test_features_are_one_at_a_centre_and_match_the_network():
    net = RBFNetwork.paper(1)
    consts = np.column_stack([net.centers, net.widths])
    phi = np.empty(len(consts))
    rbf.features(net.centers[3].copy(), consts, phi)
    assert phi[3] == 1.0 and np.all(phi <= 1.0)
    z = np.array([0.3, -1.0, 0.2, 0.05])
    rbf.features(z, consts, phi)
    np.testing.assert_allclose(phi, net(z), rtol=1e-14)


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_output_is_w_transpose_phi_row_major(python):
    fn = rbf.output.py_func if python else rbf.output
    W = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])  # (l, p)
    phi = np.array([0.5, 0.25, 0.1])
    got = [fn(W.ravel(), phi, j, 2) for j in range(2)]
    np.testing.assert_allclose(got, [0.5 + 0.75 + 0.5, 1.0 + 1.0 + 0.6], rtol=1e-15)
    np.testing.assert_allclose(got, W.T @ phi, rtol=1e-15)
