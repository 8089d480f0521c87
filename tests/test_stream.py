"""The observers' side computed ahead in blocks (toolkit.sim.stream.ReferenceStream)."""

from __future__ import annotations

import numpy as np
from conftest import shortened

from toolkit.control.laws.layout import INPUT_ROWS
from toolkit.sim.assemble import assemble
from toolkit.sim.stream import ReferenceStream, _powers


def test_powers_are_repeated_products():
    E = np.array([[1.0, 0.1], [0.0, 0.9]])
    out = _powers(E, 4)
    assert out.shape == (4, 2, 2)
    np.testing.assert_array_equal(out[0], np.eye(2))
    np.testing.assert_allclose(out[3], np.linalg.matrix_power(E, 3), rtol=1e-15)


def test_blocks_are_no_longer_than_the_shortest_follower_delay(paper):
    sc = shortened(paper, 2.0)  # follower delays 0.5 s: at most 500 steps of 1 ms
    stream = ReferenceStream(assemble(sc))
    assert 0 < stream.block <= 500
    k0, B, RE, eta, v = stream.next_block(sc.sim.n_steps)
    assert (k0, B) == (0, stream.block)
    assert RE.shape == (2 * B + 1, INPUT_ROWS * 8)
    assert eta.shape == (B + 1, 4, 3) and v.shape == (B + 1, 3)
    k1, B1, *_ = stream.next_block(sc.sim.n_steps)
    assert k1 == B and min(stream.block, sc.sim.n_steps - B) == B1


def test_the_leader_state_follows_its_exosystem(paper):
    sc = shortened(paper, 0.3)
    loop = assemble(sc)
    stream = ReferenceStream(loop)
    k0, B, _, _, v = stream.next_block(sc.sim.n_steps)
    times = (k0 + np.arange(B + 1)) * sc.sim.step
    np.testing.assert_allclose(v, loop.team.leader.state(times), atol=1e-12)


def test_the_first_estimates_are_eta0_and_the_flat_output_maps_are_F(paper):
    sc = shortened(paper, 0.1)
    stream = ReferenceStream(assemble(sc))
    _, _, _, eta, _ = stream.next_block(sc.sim.n_steps)
    np.testing.assert_array_equal(eta[0], np.array(sc.observer.eta0, dtype=float))
    np.testing.assert_array_equal(stream.F_flat[0:2], sc.output_map(0))
    np.testing.assert_array_equal(stream.owner, [0, 0, 1, 1, 2, 2, 3, 3])


def test_the_stream_ends_at_the_horizon(paper):
    sc = shortened(paper, 0.05)
    stream = ReferenceStream(assemble(sc))
    done = 0
    while True:
        k0, B, *_ = stream.next_block(sc.sim.n_steps)
        assert k0 == done
        if B == 0:
            break
        done += B
    assert done == sc.sim.n_steps


def test_a_periodic_schedule_switches_without_a_list_over_the_horizon(paper):
    """The switch steps come lazily (one ahead), however many the horizon holds."""
    import dataclasses

    from toolkit.control.switching import Switching

    names = tuple(f.name for f in paper.followers)
    sw = Switching(names, paper.edges, (0.0, 0.002), (paper.edges, paper.edges), period=0.004)
    sc = dataclasses.replace(shortened(paper, 0.05), switching=sw)
    stream = ReferenceStream(assemble(sc))
    assert stream.next_switch == (2, 2) and len(stream.sinks) == 3  # delay lines per edge set
    seen = []
    while stream.k0 < sc.sim.n_steps:
        k0, *_ = stream.next_block(sc.sim.n_steps)
        seen.append((k0, stream.active))
    assert seen[:4] == [(0, 1), (2, 2), (4, 1), (6, 2)] and len(seen) == 25
