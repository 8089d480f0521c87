"""toolkit.deploy.plan: importing it loads neither the plant, the simulator nor Pinocchio."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import json, sys
import toolkit.deploy.plan
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in
      ("pinocchio", "yourdfpy", "example_robot_data")
      or m.startswith(("toolkit.plant", "toolkit.sim")))))
"""


def test_importing_it_loads_no_plant():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
