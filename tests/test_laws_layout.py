"""Tests of toolkit.control.laws.layout: the row constants, the integer table and work
regions pack_layout builds (its column arithmetic), record widths and fault codes."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.control.laws import layout as lay

P_OF = (2, 3, 1)
"""Joints of the three followers of the packed team."""


def slots(nominal_rows=True):
    rng = np.random.default_rng(0)
    out, j0 = [], 0
    for i, p in enumerate(P_OF):
        gains = rng.random((4, p))
        consts = rng.random((3 + i, 2 * p + 1))
        out.append(lay.FollowerSlots(j0, p, gains, consts, n_state=3 * p, n_scratch=10 + i))
        j0 += p
    return out


def packed(nominal=True, team_address=0, n_diag=4):
    return lay.pack_layout(
        slots(),
        [0, 10 * 2, 10 * 5],
        law_address=123456,
        team_address=team_address,
        barrier=True,
        n_diag=n_diag,
        nominal=nominal,
        effort=np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        h=1e-3,
        scale=1.25,
        max_saturation=0.5,
    )


def test_the_rows_a_law_reads():
    assert (lay.Q_R, lay.DQ_R, lay.DDQ_R, lay.DDDQ_R) == (0, 1, 2, 3) and lay.REF_ROWS == 4
    env_rows = (lay.KA, lay.KB, lay.DKA, lay.DKB, lay.DDKA, lay.DDKB)
    assert env_rows == tuple(range(6)) and lay.ENV_ROWS == 6
    assert lay.INPUT_ROWS == 10
    assert (lay.D_Z1, lay.D_Z2, lay.D_R) == (0, 1, 2) and lay.STANDARD_SIGNALS == ("Z1", "Z2", "r")
    assert [lay.nominal_h_row(p) for p in (1, 2, 7)] == [1, 2, 7]


def test_the_header():
    pk = packed()
    ip, nv, n_state = pk.iparams, sum(P_OF), 3 * sum(P_OF)
    assert ip.dtype == np.int64 and len(ip) == lay.HEADER + 3 * lay.FOLLOWER_COLS
    assert (ip[lay.H_N], ip[lay.H_NV], ip[lay.H_M]) == (3, nv, 2 * nv + n_state)
    assert pk.m == 2 * nv + n_state and pk.input_width == 10 * nv
    assert (ip[lay.H_LAW], ip[lay.H_BARRIER], ip[lay.H_NDIAG], ip[lay.H_TEAM]) == (123456, 1, 4, 0)
    w = pk.work
    assert ip[lay.H_SIZE] == w.size
    heads = (lay.H_XS, lay.H_K, lay.H_TAU_ABA, lay.H_TAU_CMD, lay.H_TAU_SAT, lay.H_TAU_TV)
    heads += (lay.H_SAT_TIME,)
    fields = (w.xs, w.k, w.tau_aba, w.tau_cmd, w.tau_sat, w.tau_tv, w.sat_time)
    assert [ip[h] for h in heads] == list(fields)
    assert (ip[lay.H_STATE_NORM], ip[lay.H_CLOCK], ip[lay.H_PARAMS]) == (
        w.state_norm, w.clock, w.params
    )  # fmt: skip
    assert packed(team_address=99).iparams[lay.H_TEAM] == 99


@pytest.mark.parametrize("nominal", [True, False])
def test_the_work_regions_are_contiguous_with_their_lengths(nominal):
    pk = packed(nominal=nominal)
    w, m, nv, n = pk.work, pk.m, sum(P_OF), len(P_OF)
    n_nominal = sum((p + 1) * p for p in P_OF) if nominal else 0
    lengths = {
        "x": m, "xs": m, "k": 4 * m, "tau_aba": nv, "tau_cmd": nv, "tau_sat": nv,
        "tau_tv": nv, "diag": 4 * nv, "nominal": n_nominal, "scratch": 12, "sat_time": nv,
        "state_norm": n, "clock": 1,
    }  # fmt: skip
    offset = 0
    for name, length in lengths.items():
        assert getattr(w, name) == offset, name
        offset += length
    assert w.params == offset
    assert w.size == w.params + pk.fparams.size


def test_each_followers_row():
    pk = packed()
    w, rows = pk.work, pk.iparams[lay.HEADER :].reshape(3, lay.FOLLOWER_COLS)
    j0 = np.cumsum((0, *P_OF[:-1]))
    nom = np.cumsum((0, *((p + 1) * p for p in P_OF[:-1])))
    state = np.cumsum((0, *(3 * p for p in P_OF[:-1])))
    for i, (p, s) in enumerate(zip(P_OF, slots(), strict=True)):
        r = rows[i]
        assert (r[lay.F_J0], r[lay.F_P]) == (j0[i], p)
        assert (r[lay.F_STATE], r[lay.F_NSTATE]) == (state[i], 3 * p)
        assert r[lay.F_NGAINS] == 4
        assert (r[lay.F_CROWS], r[lay.F_CCOLS]) == s.consts.shape
        assert r[lay.F_INPUT] == [0, 20, 50][i]
        assert r[lay.F_DIAG] == w.diag + 4 * j0[i]
        assert (r[lay.F_NOMINAL], r[lay.F_NROWS]) == (w.nominal + nom[i], p + 1)
        assert (r[lay.F_SCRATCH], r[lay.F_NSCRATCH]) == (w.scratch, 10 + i)
        # gains and constants are in the parameters, at work offsets
        g0, c0 = r[lay.F_GAINS] - w.params, r[lay.F_CONSTS] - w.params
        np.testing.assert_array_equal(pk.fparams[g0 : g0 + s.gains.size], s.gains.ravel())
        np.testing.assert_array_equal(pk.fparams[c0 : c0 + s.consts.size], s.consts.ravel())
    assert pk.nominal == tuple((i, w.nominal + nom[i], p) for i, p in enumerate(P_OF))


def test_without_nominal_blocks():
    pk = packed(nominal=False)
    rows = pk.iparams[lay.HEADER :].reshape(3, lay.FOLLOWER_COLS)
    assert np.all(rows[:, lay.F_NROWS] == 0) and pk.nominal == ()


def test_the_parameters_begin_with_step_scale_saturation_and_efforts():
    fp = packed().fparams
    assert (lay.P_H, lay.P_SCALE, lay.P_MAX_SAT, lay.P_HEADER) == (0, 1, 2, 3)
    np.testing.assert_array_equal(fp[:3], [1e-3, 1.25, 0.5])
    np.testing.assert_array_equal(fp[3 : 3 + 6], [1, 2, 3, 4, 5, 6])
    gains = sum(4 * p for p in P_OF)
    consts = sum((3 + i) * (2 * p + 1) for i, p in enumerate(P_OF))
    assert fp.size == 3 + 6 + gains + consts  # all different: none shared


def test_record_width():
    assert len(lay.PER_JOINT_SIGNALS) == 11
    assert lay.record_width(6, 3, 0) == 11 * 6 + 3
    assert lay.record_width(6, 3, 2) == 13 * 6 + 3
    assert lay.PER_JOINT_SIGNALS[lay.R_Z1] == "Z1" and lay.PER_JOINT_SIGNALS[lay.R_KB] == "kb"


@pytest.mark.parametrize("nv", [1, 4, 9])
def test_fault_codes_round_trip(nv):
    for joint in range(nv):
        assert lay.decode_fault(joint, nv) == ("barrier", joint)
        assert lay.decode_fault(-2 - joint, nv) == ("non_finite", joint)
        assert lay.decode_fault(-2 - nv - joint, nv) == ("saturation", joint)
    assert lay.OK == -1
