"""The paper's records are those of the code before laws became plug-ins.

``tests/data/paper_q_golden.npz`` holds q every 0.5 s of the embedded paper
scenario (20 s) under Algorithm 1, Algorithm 2 and the sign variant, with
delay compensation off and on, as the pre-plug-in code computed it (its
``note`` says which commit). The laws rewritten as kernels must reproduce it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import shortened

from toolkit.sim.loop import run_once

GOLDEN = Path(__file__).parent / "data" / "paper_q_golden.npz"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def test_the_golden_file_says_where_it_comes_from(golden):
    assert "pre-plug-in code" in str(golden["note"])
    assert golden["t"][0] == 0.0 and golden["t"][-1] == 20.0 and len(golden["t"]) == 41


@pytest.mark.parametrize("law", ["algorithm1", "algorithm2", "sign"])
@pytest.mark.parametrize("comp", [False, True])
def test_paper_records_are_unchanged(paper, golden, law, comp):
    rec = run_once(paper.with_run(law=law, compensate=comp))
    assert rec.meta.status == "complete"
    rows = np.searchsorted(rec.t, golden["t"] - 1e-9)
    np.testing.assert_allclose(rec.t[rows], golden["t"], atol=1e-12)
    want = golden[f"{law}_{'comp' if comp else 'plain'}"]
    np.testing.assert_allclose(rec["q"][rows], want, rtol=0, atol=1e-9)


IDEAL = Path(__file__).parent / "data" / "channel_ideal_golden.npz"


@pytest.mark.parametrize("law", ["algorithm1", "algorithm2"])
@pytest.mark.parametrize("comp", [False, True])
def test_the_ideal_channel_gives_the_records_of_before_timestamped_packets(paper, law, comp):
    """Constant delay, no loss, a packet every step, continuous control: the
    interpolating channel of before, to 1e-12 in every recorded signal."""
    with np.load(IDEAL, allow_pickle=False) as data:
        want = {k: data[k] for k in data.files}
    assert "c6febcc" in str(want["note"])
    rec = run_once(shortened(paper, 4.0).with_run(law=law, compensate=comp))
    key = f"{law}_{'comp' if comp else 'plain'}"
    assert not rec.meta.extra["channel"]["packets"]
    for name in ("q", "qd", "tau", "eta", "v"):
        got = np.asarray(rec[name])[::20]
        np.testing.assert_allclose(got, want[f"{key}_{name}"], rtol=0, atol=1e-12, err_msg=name)
