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
from toolkit.files import InputFileError, check_regular_file, read_regular_file
from toolkit.scenario.budget import check_memory, check_sizes
from toolkit.scenario.caps import MAX_SCENARIO_BYTES
from toolkit.scenario.constraint import parse_constraint
from toolkit.scenario.controller import parse_controller
from toolkit.scenario.followers import check_package_dirs, parse_followers
from toolkit.scenario.graph import build_switching, parse_edges
from toolkit.scenario.leader import check_output_maps, parse_leader
from toolkit.scenario.model import Scenario
from toolkit.scenario.observer import parse_observer
from toolkit.scenario.sensor import parse_rate
from toolkit.scenario.sim import parse_metrics, parse_sim
from toolkit.scenario.values import known_keys, string, subtable, visible_name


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
    return parse_scenario(
        read_toml(path), base_dir=str(path.resolve().parent), trusted_dirs=trusted_dirs
    )


def read_toml(
    path: str | os.PathLike[str], cap: int = MAX_SCENARIO_BYTES, what: str = "scenario file"
) -> dict[str, Any]:
    """Parse a TOML file of at most ``cap`` bytes; any failure is one :class:`ScenarioError`
    naming the file.

    The size is checked before anything is read. Besides syntax errors this covers
    what Python's parser raises on hostile input: a whole number of more than 4300
    digits (``ValueError``) and nesting too deep for the recursive parser
    (``RecursionError``).

    Args:
        path: The file.
        cap: Largest accepted size [bytes].
        what: What the file is, for the messages (``"no such scenario file"``,
            ``"... larger than a scenario file may be"``).
    """
    path = Path(path)
    try:
        size = check_regular_file(path).st_size
        if size > cap:
            raise ScenarioError(str(path), f"{size} bytes, larger than a {what} may be ({cap})")
        raw = read_regular_file(path, cap)
    except (FileNotFoundError, InputFileError) as exc:
        missing = what if what.endswith(" file") else f"{what} file"
        if isinstance(exc, FileNotFoundError):
            raise ScenarioError(str(path), f"no such {missing}") from None
        if path.is_dir():
            raise ScenarioError(str(path), f"no such {missing}: it {exc.problem}") from None
        raise ScenarioError(str(path), f"{exc.problem}; give the path of a {what}") from None
    except OSError as exc:
        raise ScenarioError(str(path), f"cannot read the {what} ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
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
    known_keys(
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
    name = visible_name(string(data.get("name", "scenario"), "name"), "name")
    sim = parse_sim(subtable(data, "sim", required=False))
    followers = parse_followers(data.get("followers"), data.get("package_dirs", []))
    check_package_dirs(data, followers, base_dir, trusted_dirs)
    edges, channel, entries, period = parse_edges(
        subtable(data, "graph"), sim.step, len(followers), base_dir, sim.horizon
    )
    leader, followers = parse_leader(subtable(data, "leader"), followers)
    m = len(leader.v0)
    followers = check_output_maps(followers, leader, m)
    try:
        CommunicationGraph([f.name for f in followers], edges)
    except ToolkitError as exc:
        raise ScenarioError("graph", str(exc)) from exc
    switching = build_switching([f.name for f in followers], edges, entries, period)
    constraint = parse_constraint(subtable(data, "constraint"))
    controller = parse_controller(subtable(data, "controller"))
    if controller.rate is not None:
        # at most 1/step, a whole number of steps, one period within the horizon
        parse_rate(controller.rate, sim.step, horizon=sim.horizon)
    observer = parse_observer(
        subtable(data, "observer", required=False),
        len(followers),
        m,
        leader.v0 if leader.posture is not None else 0.0,
    )
    check_sizes(followers, controller)
    metrics = parse_metrics(subtable(data, "metrics", required=False), sim.horizon)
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
