"""toolkit.plant.scaling: a URDF's inertials scaled, the centres of mass kept."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.plant.scaling import scale_urdf_masses


def test_mass_scale_scales_every_inertial():
    from toolkit.urdf_gen import TABLE2, arm_urdf_text

    text = arm_urdf_text(TABLE2[0])
    scaled = scale_urdf_masses(text, 2.0)
    from toolkit.plant.robot import load_robot

    a, b = load_robot(text), load_robot(scaled)
    for ia, ib in zip(a.model.inertias[1:], b.model.inertias[1:], strict=True):
        assert ib.mass == pytest.approx(2 * ia.mass)
        assert np.allclose(ib.inertia, 2 * ia.inertia)
        assert np.allclose(ib.lever, ia.lever)
