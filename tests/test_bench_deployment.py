"""toolkit.bench.deployment: the deploy benchmark's team, rows and table."""

from __future__ import annotations

import tomllib
import typing

from toolkit.bench.deployment import deploy_row, format_deploy_rows, team_toml
from toolkit.bench.teams import arm_team
from toolkit.scenario import parse_scenario


def test_team_is_arm_teams_topology():
    for n in (4, 8):
        sc = parse_scenario(tomllib.loads(team_toml(n)))
        ref = arm_team(n)
        assert [(e.source, e.target) for e in sc.edges] == [(e.source, e.target) for e in ref.edges]
        assert [f.q0 for f in sc.followers] == [f.q0 for f in ref.followers]


class _Meta:
    status = "complete"
    extra: typing.ClassVar[dict] = {
        "deploy": {
            "ticks": {"f1": 400, "f2": 398},
            "deadline_misses": {"f1": 1, "f2": 0},
            "hop_latency": {"p50": 1e-4, "p99": 5e-4, "max": 2e-3},
            "packet_age": {"p50": 2e-4, "p99": 6e-4, "max": 3e-3},
            "tick_jitter": {"p50": 5e-5, "p99": 2e-4, "max": 1e-3},
        }
    }


class _Rec:
    meta = _Meta()


def test_row_counts_skipped_ticks_as_late():
    row = deploy_row(2, 200.0, 2.0, _Rec())
    assert row["due"] == 2 * 401
    assert row["late"] == 1 + (802 - 798)
    text = format_deploy_rows([row])
    assert "5/802" in text and "0.10/0.50/2.00" in text
