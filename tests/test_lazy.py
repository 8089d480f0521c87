"""Tests of toolkit.lazy: a package's lazy names load their module on first use."""

from __future__ import annotations

import subprocess
import sys

import pytest

from toolkit.lazy import lazy_exports


def test_a_lazy_name_comes_from_its_module_and_an_unknown_one_is_an_attribute_error():
    getattr_, dir_ = lazy_exports("pkg", {"sqrt": "math"}, {"here": 1})
    import math

    assert getattr_("sqrt") is math.sqrt
    assert dir_() == ["here", "sqrt"]
    with pytest.raises(AttributeError, match="module 'pkg' has no attribute 'cos'"):
        getattr_("cos")


def test_the_packages_load_nothing_until_a_name_is_asked_for():
    """``import toolkit`` and ``import toolkit.sim`` leave the loop and Pinocchio unloaded."""
    code = (
        "import sys, toolkit, toolkit.sim, toolkit.viz\n"
        "print(sorted(m for m in ('toolkit.sim.loop', 'pinocchio', 'toolkit.viz.figures')"
        " if m in sys.modules))\n"
        "toolkit.sim.simulate\n"
        "print('toolkit.sim.loop' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "True"]
