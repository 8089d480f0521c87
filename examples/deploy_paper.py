"""Deploy the paper team as separate processes and compare it with its simulation.

The same scenario the simulator runs (``toolkit.load_scenario()``, Algorithm 1
with age compensation) is deployed on this machine: a recorder, the plant, the
leader and one process per follower, talking over Eclipse Zenoh through the
scenario's link models (``pip install -e '.[deploy]'``). The deployment's record
is then checked against its *traced twin*: the simulation of the same scenario
with the packet timing the deployment measured. It prints the deployment's
timing (ticks, late ticks, jitter, hop latency) and the table of how far the
deployed and simulated trajectories are apart.

Usage:
    python examples/deploy_paper.py [--horizon 5] [--out deploy]
"""

from __future__ import annotations

import argparse

from toolkit.deploy.launch import DeployOptions, deploy, summary_line
from toolkit.deploy.plan import DeployedRun
from toolkit.records.compare import format_comparison


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=5.0, help="run length [s]")
    parser.add_argument("--out", default="deploy", help="folder of the records")
    args = parser.parse_args()

    result = deploy(
        DeployedRun(compensate="age", horizon=args.horizon),
        DeployOptions(out=args.out, log=print),
    )
    print(f"deployment: {result.record} ({result.status})")
    print(summary_line(result.summary))
    if result.comparison is None:  # a fault, or a trace too thin to replay
        print(f"no comparison: {result.fault or result.check_error}")
        return 1 if result.status == "fault" else 0
    print(f"traced twin: {result.twin}")
    print(format_comparison(result.comparison))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
