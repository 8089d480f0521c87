"""toolkit.deploy.flags: the agents' shared flags, and a parser that loads nothing heavy."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from toolkit.deploy.flags import ROLES, run_flags, transport_flags

_PROBE = """
import json, sys
from toolkit.cli import make_parser
make_parser()
print(json.dumps(sorted(m for m in sys.modules
      if m.split(".")[0] in ("numba", "pinocchio", "zenoh", "scipy", "matplotlib")
      or m.startswith(("toolkit.control", "toolkit.plant", "toolkit.sim", "toolkit.scenario")))))
"""


def test_building_the_elteam_parser_loads_no_law_plant_or_transport():
    out = subprocess.run([sys.executable, "-P", "-c", _PROBE], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_the_flags_parse_as_an_agent_reads_them():
    p = argparse.ArgumentParser()
    run_flags(p)
    transport_flags(p)
    args = p.parse_args(["--rate", "500", "--connect", "tcp/127.0.0.1:7447",
                         "--connect", "tcp/127.0.0.1:7448", "--mode", "client"])  # fmt: skip
    assert args.rate == 500.0 and args.mode == "client" and args.listen == []
    assert args.connect == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    assert "hub" in ROLES and "follower:NAME" in ROLES
