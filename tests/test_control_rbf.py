"""Tests of toolkit.control.rbf: the Gaussian RBF network of eq. (65)-(66)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from toolkit.control.rbf import RBFNetwork
from toolkit.errors import ControllerError


def test_paper_network_centres():
    net = RBFNetwork.paper(p=2)
    assert net.nodes == 6 and net.dim == 8
    np.testing.assert_allclose(net.widths, 2.0)
    lo = np.r_[np.full(4, -5.0), np.full(4, -0.5)]
    for j in range(6):
        np.testing.assert_allclose(net.centers[j], lo + j / 5 * (-2 * lo), atol=1e-15)
    # on the diagonal of the box: every centre is lo + s (hi - lo) for one s
    s = (net.centers - lo) / (-2 * lo)
    np.testing.assert_allclose(s, s[:, :1] * np.ones((1, 8)), atol=1e-15)
    np.testing.assert_allclose(net.centers[0], lo)
    np.testing.assert_allclose(net.centers[-1], -lo)


def test_phi_at_centres_is_one():
    net = RBFNetwork.paper(p=2)
    phi = net(net.centers)  # batch of the 6 centres
    assert phi.shape == (6, 6)
    np.testing.assert_allclose(np.diag(phi), 1.0)
    # closed form between centres j and k
    d2 = ((net.centers[:, None] - net.centers[None]) ** 2).sum(-1)
    np.testing.assert_allclose(phi, np.exp(-d2 / 4.0), rtol=1e-12)


@settings(max_examples=100, deadline=None)
@given(hnp.arrays(float, (3, 8), elements=st.floats(-20, 20)))
def test_phi_values_in_unit_interval(z):
    net = RBFNetwork.paper(p=2)
    phi = net(z)
    assert phi.shape == (3, 6)
    assert np.all(phi >= 0)  # may underflow to 0 far from every centre
    assert np.all(phi <= 1.0)
    for j in range(6):
        want = np.exp(-np.sum((z - net.centers[j]) ** 2, axis=1) / 4.0)
        np.testing.assert_allclose(phi[:, j], want, rtol=1e-12, atol=1e-300)


def test_phi_positive_inside_box():
    net = RBFNetwork.paper(p=2)
    rng = np.random.default_rng(0)
    lo = np.r_[np.full(4, -5.0), np.full(4, -0.5)]
    z = lo + rng.random((200, 8)) * (-2 * lo)
    phi = net(z)
    assert np.all(phi > 0) and np.all(phi <= 1)


def test_batch_shapes():
    net = RBFNetwork.paper(p=3)
    assert net.dim == 12
    z = np.zeros(12)
    assert net(z).shape == (6,)
    assert net(np.zeros((5, 12))).shape == (5, 6)
    assert net(np.zeros((2, 4, 12))).shape == (2, 4, 6)
    # batch evaluation equals row by row
    rng = np.random.default_rng(3)
    zs = rng.normal(size=(4, 12))
    np.testing.assert_allclose(net(zs), np.stack([net(r) for r in zs]))


def test_single_node_and_custom_widths():
    net = RBFNetwork.on_diagonal(1, [0.0, 0.0], [2.0, 4.0], 1.0)
    np.testing.assert_allclose(net.centers, [[1.0, 2.0]])
    net2 = RBFNetwork(np.array([[0.0], [1.0]]), np.array([1.0, 2.0]))
    np.testing.assert_allclose(net2(np.array([1.0])), [math.exp(-1.0), 1.0])


@pytest.mark.parametrize("p", [1, 2, 6])
def test_scaled_network(p):
    rng = np.random.default_rng(p)
    lower = -rng.random(p) * 3
    upper = rng.random(p) * 3
    vel = 0.5 + rng.random(p)
    net = RBFNetwork.scaled(lower, upper, vel, nodes=7)
    assert net.dim == 4 * p and net.nodes == 7
    assert np.all(net.widths > 0) and np.all(np.isfinite(net.widths))
    np.testing.assert_allclose(net.centers[0], np.r_[lower, -vel, -vel, -vel])
    np.testing.assert_allclose(net.centers[-1], np.r_[upper, vel, vel, vel])


def test_scaled_degenerate_box_keeps_positive_width():
    net = RBFNetwork.scaled(np.zeros(2), np.zeros(2), np.zeros(2))
    assert np.all(net.widths > 0)


@pytest.mark.parametrize(
    ("centers", "widths"),
    [
        (np.zeros((0, 4)), 1.0),
        (np.zeros(4), 1.0),
        (np.array([[math.nan, 0.0]]), 1.0),
        (np.zeros((2, 2)), 0.0),
        (np.zeros((2, 2)), -1.0),
        (np.zeros((2, 2)), math.inf),
    ],
)
def test_invalid_networks(centers, widths):
    with pytest.raises(ControllerError):
        RBFNetwork(centers, widths)


def test_on_diagonal_needs_a_node():
    with pytest.raises(ControllerError):
        RBFNetwork.on_diagonal(0, [0.0], [1.0], 1.0)
