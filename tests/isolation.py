"""What importing a module drags in, asked of a fresh interpreter.

The follower side of a deployment must run on a machine with no robot model: these
modules are checked to load neither the plant, the simulator nor Pinocchio.
"""

from __future__ import annotations

import json
import subprocess
import sys

PLANT_SIDE = ("pinocchio", "yourdfpy", "example_robot_data")
"""Top-level packages of the plant side."""

PLANT_MODULES = ("toolkit.plant", "toolkit.sim")
"""Toolkit packages of the plant side."""

_PROBE = """
import importlib, json, sys
for name in sys.argv[1].split(","):
    importlib.import_module(name)
top, inner = json.loads(sys.argv[2])
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in top
      or m.startswith(tuple(inner)))))
"""


def loaded_by(modules: str, also: tuple[str, ...] = ()) -> list[str]:
    """The plant-side modules (and top-level packages ``also``) that importing
    ``modules`` (comma-separated) loads in a fresh ``python -P``."""
    spec = json.dumps([list(PLANT_SIDE + also), list(PLANT_MODULES)])
    out = subprocess.run(
        [sys.executable, "-P", "-c", _PROBE, modules, spec],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])
