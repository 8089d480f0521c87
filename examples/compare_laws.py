"""Compare the paper's laws with the baselines and the example plug-in on one scenario.

    python examples/compare_laws.py                          # the paper scenario
    python examples/compare_laws.py --envelope-offset 0.05   # a tight envelope: the barrier acts
    python examples/compare_laws.py examples/ur5_team.toml

Runs Algorithm 1 and 2, ``pd``, ``no_barrier`` (with Algorithm 1's gains), the
plug-in ``sliding_mode``
(``examples/my_law.py``) and ``computed_torque`` three times: with a perfect
nominal model, with the paper's printed eq. (61) (Table-2 arms only) and with
every mass and inertia 20 % too large. Prints one metrics table and writes the
comparison figure (``compare.png``) to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import toolkit
from toolkit.scenario import NominalSpec
from toolkit.viz.compare import trace, write_comparison

HERE = Path(__file__).resolve().parent


def variants(scenario: toolkit.Scenario) -> list[tuple[str, toolkit.Scenario]]:
    """(label, scenario) per run. ``no_barrier`` gets Algorithm 1's gains, so that the
    two differ by the barrier terms only."""
    a1 = scenario.controller.gains_for("algorithm1")
    no_barrier = toolkit.get_law("no_barrier").make_gains(
        k1=a1.k1, K2=a1.K2, alpha=a1.alpha, mu=a1.mu
    )
    gains = {**scenario.controller.gains, "no_barrier": no_barrier}
    scenario = dataclasses.replace(
        scenario, controller=dataclasses.replace(scenario.controller, gains=gains)
    )
    runs = [(law, scenario.with_run(law=law)) for law in ("algorithm1", "algorithm2", "pd")]
    runs += [(law, scenario.with_run(law=law)) for law in ("no_barrier", "sliding_mode")]
    nominal = {
        "computed_torque": NominalSpec(),
        "computed_torque, +20 % mass": NominalSpec(mass_scale=1.2),
    }
    if all(f.kind == "robot" and f.source.startswith("follower_") for f in scenario.followers):
        nominal["computed_torque, printed eq. (61)"] = NominalSpec(printed=True)
    for label, spec in nominal.items():
        ctrl = dataclasses.replace(scenario.controller, nominal=spec)
        sc = dataclasses.replace(scenario, controller=ctrl)
        runs.append((label, sc.with_run(law="computed_torque")))
    return runs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("scenario", nargs="?", help="scenario TOML (default: the paper's)")
    p.add_argument("--compensation", choices=("scenario", "off", "on"), default="scenario")
    p.add_argument("--out", default="results/compare", help="folder of the figures")
    p.add_argument(
        "--envelope-offset", type=float, help="set the offset of both envelope curves [rad]"
    )
    args = p.parse_args()
    toolkit.load_plugin(HERE / "my_law.py")  # before anything loads the plant
    scenario = toolkit.load_scenario(args.scenario)
    if args.envelope_offset is not None:
        c = scenario.constraint
        low = dataclasses.replace(c.low, offset=args.envelope_offset)
        high = dataclasses.replace(c.high, offset=args.envelope_offset)
        scenario = dataclasses.replace(
            scenario, constraint=dataclasses.replace(c, low=low, high=high)
        )
    if args.compensation != "scenario":
        scenario = scenario.with_run(compensate=args.compensation == "on")
    rows, traces = [], []
    for label, sc in variants(scenario):
        record = toolkit.run_once(sc)
        rows.append(dataclasses.replace(toolkit.compute_metrics(record), law=label))
        traces.append(trace(record, label))
        print(f"{label}: {record.meta.status}", flush=True)
    print(toolkit.format_metrics(rows, markdown=True))
    for path in write_comparison(traces, args.out):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
