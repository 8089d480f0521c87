"""toolkit.deploy.planning: each follower's plan is the simulator's own law data."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from toolkit.deploy.plan import DeployedRun, deploy_scenario, read_plan
from toolkit.deploy.planning import make_plans, write_plan
from toolkit.errors import DeployError
from toolkit.sim.assemble import assemble


def test_plans_hold_the_assembled_law_data():
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    loop = assemble(sc)
    plans = make_plans(sc, loop)
    assert [p.name for p in plans] == [f.name for f in sc.followers]
    for i, (plan, fl) in enumerate(zip(plans, loop.follower_laws, strict=True)):
        assert plan.index == i and plan.p == fl.p == 2
        np.testing.assert_array_equal(plan.gain_matrix, fl.gain_matrix)
        np.testing.assert_array_equal(plan.consts, fl.consts)
        assert plan.n_state == fl.n_state
        np.testing.assert_array_equal(plan.effort, loop.team.plant.effort_limit[2 * i : 2 * i + 2])
        # the paper's envelope: ka = 1.8 + 15 e^{-lambda_i t}
        assert plan.envelope[0, 0] == 1.8 and plan.envelope[1, 0] == 15.0


def test_a_plan_file_is_private_and_reads_back(tmp_path):
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    plan = make_plans(sc)[1]
    path = write_plan(plan, tmp_path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    back = read_plan(path)
    assert back.name == plan.name and back.law == plan.law
    np.testing.assert_array_equal(back.consts, plan.consts)


def test_a_plan_that_lies_about_its_sizes_is_refused(tmp_path):
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    text = make_plans(sc)[0].to_json().replace('"p": 2', '"p": 3')
    path = tmp_path / "bad.plan.json"
    path.write_text(text)
    with pytest.raises(DeployError, match="not a follower plan"):
        read_plan(path)
