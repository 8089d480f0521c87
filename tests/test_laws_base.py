"""Tests of toolkit.control.laws.base: the Law and LawGains declarations, gain fields and
their validation, and a law's data for one follower."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import context

from toolkit.control.laws import Law, LawGains, Signal, gain, get_law, law_kernel
from toolkit.control.laws.base import (
    MAX_PER_JOINT,
    NAME_PATTERN,
    RESERVED_SIGNALS,
    FollowerLaw,
    fits_joints,
)
from toolkit.errors import ControllerError, GainError

# ----------------------------------------------------------------------- moved from test_laws


@pytest.mark.parametrize(
    ("law", "kw"),
    [
        ("algorithm1", {"k1": -1.0}),
        ("algorithm1", {"k1": 0.0}),
        ("algorithm1", {"k1": math.nan}),
        ("algorithm1", {"K2": -20.0}),
        ("algorithm1", {"K2": (20.0, math.nan)}),
        ("algorithm1", {"K2": (20.0, 0.0)}),
        ("algorithm1", {"alpha": math.inf}),
        ("algorithm1", {"mu": -0.1}),
        ("algorithm1", {"beta": 0.0}),
        ("algorithm2", {"iota": -80.0}),
        ("algorithm2", {"delta": 0.0}),
        ("sign", {"iota": math.nan}),
        ("pd", {"kp": -1.0}),
        ("computed_torque", {"kd": 0.0}),
        ("no_barrier", {"K2": True}),
        ("algorithm1", {"k1": "10"}),
        ("algorithm1", {"alpha": None}),
        ("algorithm1", {"K2": ()}),
    ],
)
def test_bad_gains_name_the_law_field_and_value(law, kw):
    ((field, value),) = kw.items()
    with pytest.raises(GainError) as info:
        get_law(law).make_gains(**kw)
    err = info.value
    assert (err.law, err.field) == (law, field)
    assert err.value is value or err.value == value
    assert str(err).startswith(f"{law}: gain {field} = {repr(value)[:4]}")


def test_zero_leakage_and_iota_allowed():
    get_law("algorithm1").make_gains(mu=0.0)
    get_law("algorithm2").make_gains(iota=0.0)


def test_numpy_scalars_and_arrays_are_plain_gains():
    g = get_law("algorithm1").make_gains(k1=np.float32(10.0), K2=np.array([20.0, 30.0]), mu=0)
    assert type(g.k1) is float and g.K2 == (20.0, 30.0)
    np.testing.assert_array_equal(g.matrix(2)[1], [20.0, 30.0])
    with pytest.raises(GainError, match="3 joints"):
        g.matrix(3)


def test_unknown_gain_and_law():
    with pytest.raises(ControllerError, match="no gain 'kappa'"):
        get_law("algorithm1").make_gains(kappa=1.0)
    with pytest.raises(ControllerError, match="unknown law 'algorithm3'"):
        get_law("algorithm3")


def test_describe_lists_units_defaults_and_bounds():
    info = {g.name: g for g in get_law("algorithm2").gains.describe()}
    assert info["iota"].unit == "N·m" and info["iota"].default == 80.0
    assert info["iota"].bounds == ">= 0" and info["k1"].bounds == "> 0"


@dataclasses.dataclass(frozen=True)
class _G(LawGains):
    k: float = gain(1.0, "-", "a gain")


@law_kernel
def _kernel(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    for j in range(q.shape[0]):
        tau[j] = -gains[0, j] * (q[j] - ref[0, j])


def test_a_law_declaration_is_checked():
    with pytest.raises(ControllerError, match="law name"):
        Law("Bad Name", _G, _kernel)
    with pytest.raises(ControllerError, match="not compiled for LAW_SIGNATURE"):
        Law("plain", _G, _kernel.py_func)
    with pytest.raises(ControllerError, match="deriving from LawGains"):
        Law("nogains", dict, _kernel)
    with pytest.raises(ControllerError, match="signal name 'tau'"):
        Law("clash", _G, _kernel, signals=(Signal("tau", "N·m", "x"),))
    Law("decl_ok", _G, _kernel)
    with pytest.raises(ControllerError, match="already belongs to law 'decl_ok'"):
        Law("decl_other", _G, _kernel)


def test_gain_fields_must_carry_units():
    @dataclasses.dataclass(frozen=True)
    class Bare(LawGains):
        k: float = 1.0

    with pytest.raises(ControllerError, match="declare every gain"):
        Bare()


# ----------------------------------------------------------------------- gain fields


@dataclasses.dataclass(frozen=True)
class _Bounded(LawGains):
    a: float = gain(1.0, "N·m", "strictly positive")
    b: float = gain(0.0, "-", "non-negative", strict=False)
    c: float = gain(0.5, "-", "a fraction", minimum=0.0, strict=False, maximum=1.0)


def test_bounds_strict_inclusive_and_maximum():
    assert _Bounded(a=1e-12, b=0.0, c=1.0) == _Bounded(1e-12, 0.0, 1.0)
    for kw, words in [
        ({"a": 0.0}, "> 0"),
        ({"b": -1e-12}, ">= 0"),
        ({"c": 1.0 + 1e-12}, ">= 0, <= 1"),
        ({"a": math.inf}, "finite"),
        ({"c": True}, "must be a number [-]"),
    ]:
        with pytest.raises(GainError, match=words.replace("[", r"\[").replace("]", r"\]")):
            _Bounded(**kw)
    assert [g.bounds for g in _Bounded.describe()] == ["> 0", ">= 0", ">= 0, <= 1"]


def test_rows_are_field_order():
    assert _Bounded.rows("c", "a") == (2, 0)
    with pytest.raises(ControllerError, match="no gain 'd'"):
        _Bounded.rows("d")


def test_matrix_broadcasts_numbers_and_one_entry_lists():
    g = _Bounded(a=(2.0,), b=(1.0, 3.0, 5.0), c=0.25)
    np.testing.assert_array_equal(g.matrix(3), [[2.0] * 3, [1.0, 3.0, 5.0], [0.25] * 3])
    assert g.matrix(3).shape == (3, 3)
    with pytest.raises(GainError, match="3 entries for 2 joints") as info:
        g.matrix(2)
    assert info.value.field == "b"
    assert g.to_dict() == {"a": [2.0], "b": [1.0, 3.0, 5.0], "c": 0.25}


def test_per_joint_lists_are_bounded():
    _Bounded(a=(1.0,) * MAX_PER_JOINT)
    with pytest.raises(GainError, match=f"1..{MAX_PER_JOINT}"):
        _Bounded(a=(1.0,) * (MAX_PER_JOINT + 1))


@pytest.mark.parametrize(
    ("value", "p", "fits"),
    [(3.0, 7, True), ((3.0,), 7, True), ((1.0, 2.0), 2, True), ((1.0, 2.0), 3, False)],
)
def test_fits_joints(value, p, fits):
    assert fits_joints(value, p) is fits


def test_gain_errors_are_value_errors_naming_law_field_and_value():
    with pytest.raises(ValueError) as info:
        get_law("pd").make_gains(kd=-2.0)
    err = info.value
    assert isinstance(err, GainError) and (err.law, err.field, err.value) == ("pd", "kd", -2.0)


# ----------------------------------------------------------------------- the declaration


@dataclasses.dataclass(frozen=True)
class _H(LawGains):
    k: float = gain(2.0, "-", "a gain")


@law_kernel
def _k(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    for j in range(q.shape[0]):
        tau[j] = -gains[0, j] * (q[j] - ref[0, j])


def fresh_gains() -> type[LawGains]:
    """A new gains class (a Law binds its gains class to its name)."""

    @dataclasses.dataclass(frozen=True)
    class G(_H):
        pass

    return G


def test_names_and_signals():
    assert NAME_PATTERN.match("a" * 40) and not NAME_PATTERN.match("a" * 41)
    assert not NAME_PATTERN.match("1abc") and not NAME_PATTERN.match("Abc")
    assert {"q", "tau", "eta", "v", "t", "W_norm", "q_leader"} <= RESERVED_SIGNALS
    law = Law("base_sig", fresh_gains(), _k, signals=(("s1", "rad", "one"), Signal("s2", "-", "x")))
    assert law.signal_names == ("Z1", "Z2", "r", "s1", "s2") and law.n_diag == 5
    assert all(isinstance(s, Signal) for s in law.signals)
    with pytest.raises(ControllerError, match="unique"):
        Law("base_dup", fresh_gains(), _k, signals=(Signal("s", "-", "a"), Signal("s", "-", "b")))
    with pytest.raises(ControllerError, match="signal name 'eta'"):
        Law("base_eta", fresh_gains(), _k, signals=(Signal("eta", "-", "a"),))


def test_make_gains_replaces_defaults_and_checks():
    law = Law("base_make", fresh_gains(), _k)
    assert law.make_gains().k == 2.0 and law.make_gains(k=3.0).k == 3.0
    with pytest.raises(GainError) as info:
        law.make_gains(k=0.0)
    assert info.value.law == "base_make"  # the gains class now names its law
    assert law.reference is _k.py_func


def test_for_follower_sizes_and_checks():
    def consts(ctx):
        return np.ones((ctx.p, 3))

    law = Law(
        "base_sizes", fresh_gains(), _k, constants=consts,
        state_size=lambda p, c: p * c.shape[1], scratch_size=lambda p, c: 7,
    )  # fmt: skip
    fl = law.for_follower(law.make_gains(k=(1.0, 2.0, 3.0)), context(3))
    assert isinstance(fl, FollowerLaw) and (fl.p, fl.n_state, fl.n_scratch) == (3, 9, 7)
    np.testing.assert_array_equal(fl.gain_matrix, [[1.0, 2.0, 3.0]])
    assert fl.consts.shape == (3, 3) and fl.consts.flags.c_contiguous
    with pytest.raises(ControllerError, match="expected"):
        law.for_follower(get_law("pd").gains(), context(3))
    with pytest.raises(GainError):
        law.for_follower(law.make_gains(k=(1.0, 2.0)), context(3))


@pytest.mark.parametrize(
    ("kw", "words"),
    [
        ({"constants": lambda ctx: np.full((1, 1), np.nan)}, "finite 2-D"),
        ({"constants": lambda ctx: np.ones(3)}, "finite 2-D"),
        ({"state_size": lambda p, c: -1}, "not a size"),
        ({"scratch_size": lambda p, c: True}, "not a size"),
        ({"state_size": lambda p, c: 2.0}, "not a size"),
    ],
)
def test_bad_sizes_from_a_law_are_refused(kw, words):
    law = Law("base_bad", fresh_gains(), _k, **kw)
    with pytest.raises(ControllerError, match=words):
        law.for_follower(law.gains(), context(2))


def test_non_callable_hooks_are_refused():
    with pytest.raises(ControllerError, match="state_size must be callable"):
        Law("base_hook", fresh_gains(), _k, state_size=4)
