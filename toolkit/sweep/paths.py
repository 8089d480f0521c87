"""Dotted paths into a scenario's ``to_dict`` form: selection, setting and random draws."""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import ScenarioError

if TYPE_CHECKING:
    from toolkit.sweep.spec import RandomAxis


def _select(node: Any, token: str, where: str) -> list[Any]:
    if isinstance(node, list):
        if token == "*":
            return list(range(len(node)))
        if token.isdigit():
            if int(token) >= len(node):
                raise ScenarioError(where, f"index {token} out of range ({len(node)} entries)")
            return [int(token)]
        hits = [i for i, x in enumerate(node) if isinstance(x, Mapping) and x.get("name") == token]
        if not hits:
            raise ScenarioError(where, f"no entry named {token!r}; give an index, '*' or a name")
        return hits
    if isinstance(node, dict):
        if token == "*":
            return list(node)
        if token not in node:
            raise ScenarioError(where, f"no such scenario field {token!r}; fields: {sorted(node)}")
        return [token]
    raise ScenarioError(where, f"cannot go into {token!r}: the value there is not a table or list")


EDGE_PATHS = ("graph.delay", "graph.loss", "graph.send_every", "graph.send_rate")
"""Sweep paths that set one channel field on every edge (see :mod:`toolkit.scenario.channel`)."""


def _leaves(data: dict[str, Any], path: str, where: str) -> list[tuple[Any, Any]]:
    """``(container, key)`` pairs that ``path`` designates in ``data``."""
    if path in EDGE_PATHS:  # one channel field of every edge
        return [(e, path.removeprefix("graph.")) for e in data["graph"]["edges"]]
    tokens = path.split(".")
    if not all(tokens):
        raise ScenarioError(where, "not a dotted path like 'sim.disturbance'", path)
    if tokens[-1] == "mass_scale":
        if len(tokens) != 3 or tokens[0] != "followers":
            raise ScenarioError(where, "mass_scale is a follower field: followers.<sel>.mass_scale")
        return [
            (f, "mass_scale")
            for f in (data["followers"][i] for i in _select(data["followers"], tokens[1], where))
        ]
    nodes = [data]
    for pos, tok in enumerate(tokens[:-1]):
        nxt = tokens[pos + 1]
        children = []
        for n in nodes:
            kids = [n[k] for k in _select(n, tok, where)]
            if tok == "*" and isinstance(n, dict):  # keys whose value has the next field
                kids = [c for c in kids if _has(c, nxt)]
            children += kids
        if not children:
            raise ScenarioError(where, f"no scenario field matches {'.'.join(tokens[: pos + 2])}")
        nodes = children
    return [(n, k) for n in nodes for k in _select(n, tokens[-1], where)]


def _has(node: Any, token: str) -> bool:
    return isinstance(node, list) or (isinstance(node, dict) and (token == "*" or token in node))


def _apply(
    data: dict[str, Any],
    path: str,
    value: Any,
    topologies: Mapping[str, tuple],
    where: str | None = None,
) -> None:
    """Set ``path`` to ``value`` in ``data`` (in place)."""
    where = where or path
    if path == "graph.topology":
        if value not in topologies:
            raise ScenarioError(where, f"unknown topology; [topologies] has {sorted(topologies)}")
        data["graph"]["edges"] = copy.deepcopy(list(topologies[value]))
        return
    for container, key in _leaves(data, path, where):
        container[key] = copy.deepcopy(value)


def _key(axis: RandomAxis) -> int:
    return int.from_bytes(hashlib.sha256(axis.path.encode()).digest()[:4], "little")


def _draw(data: dict[str, Any], axis: RandomAxis, rng: np.random.Generator, where: str = "") -> Any:
    """Draw the axis into ``data`` (in place); return the drawn value(s)."""
    where = where or f'random."{axis.path}"'
    drawn = []
    for container, key in _leaves(data, axis.path, where):
        base = container.get(key, 1.0 if key == "mass_scale" else None)
        if axis.dist == "choice":
            new = copy.deepcopy(axis.params[int(rng.integers(len(axis.params)))])
        else:
            try:
                arr = np.asarray(base, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ScenarioError(
                    where, "a normal or uniform draw needs a numeric field", base
                ) from exc
            if axis.dist == "normal":
                arr = arr + rng.normal(0.0, axis.params[0], arr.shape)
            else:
                arr = rng.uniform(axis.params[0], axis.params[1], arr.shape)
            new = arr.tolist()
        container[key] = new
        drawn.append(new)
    return drawn[0] if len(drawn) == 1 else drawn


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()
