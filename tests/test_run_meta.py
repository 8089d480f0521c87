"""The record's metadata read from the assembled loop (toolkit.sim.run_meta)."""

from __future__ import annotations

from conftest import shortened

from toolkit.records.meta import Fault, FaultKind, RunMeta, Status
from toolkit.sim.assemble import assemble, assemble_team
from toolkit.sim.run_meta import run_meta, run_status, team_meta, versions
from toolkit.sim.stepping import Outcome


def test_team_meta_of_a_team_equals_that_of_its_loop(paper):
    sc = shortened(paper, 0.1)
    team = assemble_team(sc)
    meta = team_meta(team)
    assert meta == team_meta(assemble(sc.with_run(law="pd"), team))
    assert meta["followers"] == ["f1", "f2", "f3", "f4"]
    assert meta["joint_offsets"] == [0, 2, 4, 6, 8]
    assert meta["edges"][0] == ["leader", "f1", 0.5]
    assert len(meta["urdf"]) == 4 and meta["urdf"][0].lstrip().startswith("<")
    assert meta["base_placements"][0] == team.placements[0].tolist()


def test_run_status():
    fault = Fault(FaultKind.PLANT, 0.1, "the plant raised")
    assert run_status(Outcome(fault, 1, 1, 0.0), "SIGINT") == Status.FAULT
    assert run_status(Outcome(None, 1, 1, 0.0), "SIGINT") == Status.INTERRUPTED
    assert run_status(Outcome(None, 1, 1, 0.0), None) == Status.COMPLETE


def test_run_meta_is_read_from_the_loop_and_fits_its_schema(paper):
    sc = shortened(paper, 0.1).with_run(law="algorithm2", compensate=True)
    loop = assemble(sc)
    meta = run_meta(loop, Outcome(None, 7, 8, 0.0), [], None, 1.5, "python-aba")
    checked = RunMeta.from_dict(meta)
    assert checked.law == "algorithm2" and checked.compensate is True
    assert checked.steps_done == 7 and checked.wall_time == 1.5
    assert checked.status == Status.COMPLETE and not checked.partial
    assert checked.law_origin == loop.law.origin
    assert checked.scenario == sc.to_dict()
    assert checked.dynamics == "python-aba"


def test_versions_name_the_numerical_packages():
    out = versions()
    assert "numpy" in out and "pin" in out
