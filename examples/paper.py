"""Run the paper scenario through the Python API and print the metrics table.

Usage:
    python examples/paper.py [--horizon 20] [--compensate]
"""

from __future__ import annotations

import argparse
import dataclasses

import toolkit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--compensate", action="store_true", help="advance packets by e^{ST}")
    args = parser.parse_args()

    scenario = toolkit.load_scenario()  # the embedded paper scenario
    scenario = dataclasses.replace(
        scenario, sim=dataclasses.replace(scenario.sim, horizon=args.horizon)
    )
    metrics = []
    for law in scenario.controller.laws:
        record = toolkit.run_once(
            scenario.with_run(law=law, compensate=args.compensate), progress=True
        )
        metrics.append(toolkit.compute_metrics(record))
    print(toolkit.format_metrics(metrics))


if __name__ == "__main__":
    main()
