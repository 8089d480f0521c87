"""The compiled stage and its layout: one compiled (and cached) stage for every law."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from toolkit.control.laws import get_law
from toolkit.control.laws.layout import (
    FOLLOWER_COLS,
    HEADER,
    OK,
    FollowerSlots,
    decode_fault,
    pack_layout,
    record_width,
)
from toolkit.control.laws.native import law_address
from toolkit.sim import kernels

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_law.py"

CACHE_PROBE = """
import dataclasses, json, sys
import toolkit
toolkit.load_plugin(sys.argv[1])
from toolkit.sim import kernels
sc = toolkit.load_scenario()
sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, horizon=0.01))
for law in ("sliding_mode", "algorithm2", "computed_torque"):
    assert toolkit.run_once(sc.with_run(law=law)).meta.status == "complete"
stats = {f.__name__: sum(f.stats.cache_misses.values()) for f in
         (kernels.stage, kernels.advance, kernels.finish)}
print(json.dumps(stats))
"""


def test_the_stage_is_compiled_once_for_every_law_and_cached():
    """A new process with a plug-in law and two built-ins loads the stage from the
    disk cache: the law is data (an address), not part of the stage's type."""
    run = [sys.executable, "-c", CACHE_PROBE, str(EXAMPLE)]
    subprocess.run(run, check=True, capture_output=True, timeout=600)  # fills the cache
    out = subprocess.run(run, check=True, capture_output=True, text=True, timeout=600)
    misses = json.loads(out.stdout.strip().splitlines()[-1])
    assert misses == {"stage": 0, "advance": 0, "finish": 0}


def test_fault_codes_decode():
    nv = 8
    assert OK == -1
    assert decode_fault(3, nv) == ("barrier", 3)
    assert decode_fault(-2 - 5, nv) == ("non_finite", 5)
    assert decode_fault(-2 - nv - 7, nv) == ("saturation", 7)


def test_the_work_regions_and_follower_blocks_do_not_overlap():
    law = get_law("algorithm1")
    rng = np.random.default_rng(0)
    slots = [
        FollowerSlots(0, 2, rng.random((5, 2)), rng.random((6, 9)), 12, 16),
        FollowerSlots(2, 3, rng.random((5, 3)), rng.random((4, 13)), 12, 19),
    ]
    packed = pack_layout(
        slots,
        [0, 20],
        law_address=law_address(law.kernel),
        barrier=True,
        n_diag=3,
        nominal=True,
        effort=np.ones(5),
        h=1e-3,
        scale=1.0,
        max_saturation=np.inf,
    )
    w = packed.work
    assert packed.m == 2 * 5 + 24
    starts = [w.x, w.xs, w.k, w.tau_aba, w.tau_cmd, w.tau_sat, w.tau_tv, w.diag, w.nominal]
    starts += [w.scratch, w.sat_time, w.state_norm, w.clock, w.params, w.size]
    lengths = [packed.m, packed.m, 4 * packed.m, 5, 5, 5, 5, 15, 2 * 3 + 3 * 4, 19, 5, 2, 1]
    lengths.append(packed.fparams.size)
    assert all(b - a == n for a, b, n in zip(starts[:-1], starts[1:], lengths, strict=True))
    ip = packed.iparams
    assert len(ip) == HEADER + 2 * FOLLOWER_COLS
    # each follower's gains and constants are where the table says, in the float params
    for i, s in enumerate(slots):
        row = ip[HEADER + i * FOLLOWER_COLS :]
        g0, ng, c0, cr, cc = row[4], row[5], row[6], row[7], row[8]
        buf = kernels.StageBuffers(packed)  # the parameters are the work array's last region
        np.testing.assert_array_equal(buf.work[g0 : g0 + ng * s.p], s.gains.ravel())
        np.testing.assert_array_equal(buf.work[c0 : c0 + cr * cc], s.consts.ravel())
    assert packed.nominal == ((0, w.nominal, 2), (1, w.nominal + 6, 3))
    assert record_width(5, 2, 1) == 12 * 5 + 2
    assert ip[HEADER + 13] == ip[HEADER + FOLLOWER_COLS + 13] == w.scratch  # one shared scratch


def test_equal_gains_and_constants_are_stored_once():
    law = get_law("algorithm2")
    gains, consts = np.ones((6, 2)), np.full((6, 9), 0.5)
    slots = [FollowerSlots(2 * i, 2, gains, consts, 12, 16) for i in range(4)]
    kw = {"law_address": law_address(law.kernel), "barrier": True, "n_diag": 3}
    kw |= {"nominal": False, "effort": np.ones(8), "h": 1e-3, "scale": 1.0}
    packed = pack_layout(slots, [0, 20, 40, 60], max_saturation=np.inf, **kw)
    assert packed.fparams.size == 3 + 8 + gains.size + consts.size
    rows = packed.iparams[HEADER:].reshape(4, FOLLOWER_COLS)
    assert len(set(rows[:, 4])) == 1 and len(set(rows[:, 6])) == 1
