"""The ``toolkit.sweep`` package: its public names, and ``small``, the spec the sweep tests share.

The tests of each part are in ``test_sweep_<module>.py``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import toolkit.sweep as sweep

ROOT = Path(__file__).resolve().parents[1]


def small(horizon: float = 0.3, **extra) -> dict:
    """8 runs: 2 delays x 2 laws x 2 replicates of initial-state noise."""
    spec = {
        "name": "small",
        "base": "paper",
        "seed": 7,
        "replicates": 2,
        "set": {"sim.horizon": horizon},
        "grid": {"graph.delay": [0.0, 0.5], "controller.law": ["algorithm1", "algorithm2"]},
        "random": {"followers.*.q0": {"normal": 0.05}},
    }
    spec.update(extra)
    return spec


def test_every_public_name_is_there():
    for name in sweep.__all__:
        assert getattr(sweep, name) is not None, name
    assert callable(sweep.run_sweep) and callable(sweep.parse_sweep)


def test_mass_scaling_is_the_plant_sides_and_loaded_only_when_asked_for():
    from toolkit.plant.scaling import scale_urdf_masses

    assert sweep.scale_urdf_masses is scale_urdf_masses
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sweep.nope
    code = "import sys, toolkit.sweep; print('pinocchio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stderr
