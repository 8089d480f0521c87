"""Loading a scenario: the file (size cap, TOML), then every section in turn, then the
whole-scenario checks (graph, switching, sizes, memory)."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from toolkit.control.graph import CommunicationGraph
from toolkit.errors import ScenarioError, ToolkitError
from toolkit.scenario.constraint import _parse_constraint
from toolkit.scenario.controller import _parse_controller
from toolkit.scenario.followers import _check_package_dirs, _parse_followers
from toolkit.scenario.graph import _parse_edges, _switching
from toolkit.scenario.leader import _check_output_maps, _parse_leader
from toolkit.scenario.limits import MAX_SCENARIO_BYTES, _check_sizes
from toolkit.scenario.model import Scenario
from toolkit.scenario.observer import _parse_observer
from toolkit.scenario.sim import _parse_metrics, _parse_sim
from toolkit.scenario.values import _known, _str, _table
from toolkit.sim.budget import check_memory
from toolkit.sim.sensors import parse_rate


def load_scenario(
    path: str | Path | None = None, trusted_dirs: Sequence[str | os.PathLike[str]] = ()
) -> Scenario:
    """Read and validate a scenario TOML file; ``None`` gives the paper scenario.

    Args:
        path: The TOML file.
        trusted_dirs: Folders outside the scenario's own folder that its
            ``package_dirs`` may name (e.g. from ``--package-dir``).

    Raises:
        ScenarioError: naming the offending field.
    """
    if path is None:
        text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
        return parse_scenario(tomllib.loads(text), base_dir=".")
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "no such scenario file")
    size = path.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(
            str(path), f"{size} bytes, larger than a scenario file may be ({MAX_SCENARIO_BYTES})"
        )
    return parse_scenario(
        read_toml(path), base_dir=str(path.resolve().parent), trusted_dirs=trusted_dirs
    )


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; any failure is one :class:`ScenarioError` naming the file.

    Besides syntax errors this covers what Python's parser raises on hostile
    input: a whole number of more than 4300 digits (``ValueError``) and nesting
    too deep for the recursive parser (``RecursionError``).
    """
    try:
        return tomllib.loads(path.read_text("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(path), f"not valid TOML: {exc}") from exc
    except RecursionError as exc:
        raise ScenarioError(str(path), "not valid TOML: nested too deeply") from exc
    except ValueError as exc:  # int("9" * 5000): beyond Python's integer string limit
        raise ScenarioError(str(path), f"not valid TOML: a number is too long ({exc})") from exc


def parse_scenario(
    data: Mapping[str, Any],
    base_dir: str = ".",
    trusted_dirs: Sequence[str | os.PathLike[str]] = (),
) -> Scenario:
    """Validate a scenario given as plain data (the parsed TOML).

    Args:
        data: The scenario.
        base_dir: Folder relative paths resolve against (the scenario file's).
        trusted_dirs: Folders outside ``base_dir`` that ``package_dirs`` may name.
            A replay embeds mesh files from the package roots into a page that
            may be shared, so a scenario (possibly a stranger's) may name only
            folders inside its own folder, or these.

    Raises:
        ScenarioError: naming the offending field; also for errors of the
            graph, leader, constraint and gains, re-raised with their field.
    """
    _known(
        data,
        "",
        {
            "name",
            "description",
            "followers",
            "graph",
            "leader",
            "constraint",
            "controller",
            "observer",
            "sim",
            "metrics",
            "package_dirs",
        },
    )
    name = _str(data.get("name", "scenario"), "name")
    sim = _parse_sim(_table(data, "sim", required=False))
    followers = _parse_followers(data.get("followers"), data.get("package_dirs", []))
    _check_package_dirs(data, followers, base_dir, trusted_dirs)
    edges, channel, entries, period = _parse_edges(_table(data, "graph"), sim.step, len(followers))
    leader, followers = _parse_leader(_table(data, "leader"), followers)
    m = len(leader.v0)
    followers = _check_output_maps(followers, leader, m)
    try:
        CommunicationGraph([f.name for f in followers], edges)
    except ToolkitError as exc:
        raise ScenarioError("graph", str(exc)) from exc
    switching = _switching([f.name for f in followers], edges, entries, period)
    constraint = _parse_constraint(_table(data, "constraint"))
    controller = _parse_controller(_table(data, "controller"))
    if controller.rate is not None:
        parse_rate(controller.rate, sim.step)  # at most 1/step, a whole number of steps
    observer = _parse_observer(
        _table(data, "observer", required=False),
        len(followers),
        m,
        leader.v0 if leader.posture is not None else 0.0,
    )
    _check_sizes(followers, controller)
    metrics = _parse_metrics(_table(data, "metrics", required=False), sim.horizon)
    scenario = Scenario(
        name,
        followers,
        edges,
        leader,
        constraint,
        controller,
        observer,
        sim,
        base_dir,
        metrics,
        channel,
        switching,
    )
    check_memory(scenario)  # record, delay lines, observer blocks, plant data
    return scenario
