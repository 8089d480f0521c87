"""Your own arm: write a 3-link URDF from physical parameters and run a team of it.

The arm is described by :class:`toolkit.urdf_gen.ArmParameters` (masses, lengths,
inertias, limits) and written with :func:`toolkit.urdf_gen.arm_urdf_text`. Three
copies of it follow a posture leader on a chain with a 0.1 s delay. The script
writes ``my_arm.urdf`` and ``my_arm.toml`` into the output folder (so
``elteam run OUT/my_arm.toml`` reruns it), then runs the scenario through the
API and prints the metrics table.

Usage:
    python examples/own_arm.py [--out results/own_arm] [--horizon 10] [--no-replay]
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import toolkit
from toolkit.urdf_gen import ArmParameters, arm_urdf_text

ARM = ArmParameters(
    masses=(2.0, 1.5, 1.0),  # [kg]
    lengths=(0.5, 0.4, 0.3),  # [m]
    inertias=(0.05, 0.03, 0.01),  # about each link's centre of mass [kg m^2]
    effort_limit=(40.0, 25.0, 10.0),  # [N m]
    velocity_limit=5.0,  # [rad/s]
    name="my_arm",
)

SCENARIO = """\
# Three copies of my_arm (written by examples/own_arm.py) on a chain.
name = "own_arm"

[sim]
horizon = {horizon}
step = 0.001
record_every = 10
disturbance = 0.05

[[followers]]
name = "a1"
urdf = "my_arm.urdf"
q0 = [0.8, -0.6, 0.4]

[[followers]]
name = "a2"
urdf = "my_arm.urdf"
q0 = [1.0, -0.9, 0.6]

[[followers]]
name = "a3"
urdf = "my_arm.urdf"
q0 = [0.6, -0.3, 0.2]

[graph]
delay = 0.1
edges = [["leader", "a1"], ["a1", "a2"], ["a2", "a3"]]

[leader.posture]
amplitude = 0.3
omega = 0.8
phase = [0.0, 0.0, "pi"]
margin = 0.1

[constraint]
kind = "envelope"
ka = {{ offset = 0.1, amplitude = 0.3, rate = 0.5 }}
kb = {{ offset = 0.1, amplitude = 0.3, rate = 0.5 }}

[controller]
laws = ["algorithm1", "algorithm2"]

# lambda_min(M) = 0.009 kg m^2 (the third link): K2 / lambda_min * step < 2.8
[controller.gains.algorithm1]
k1 = 20.0
K2 = [20.0, 10.0, 4.0]
alpha = 20.0
mu = 0.01

[controller.gains.algorithm2]
k1 = 20.0
K2 = [20.0, 10.0, 4.0]
alpha = 20.0
iota = 2.0
delta = 0.5

[controller.network]
centers = "scaled"

[observer]
compensate = true
"""


def write_inputs(out: Path, horizon: float = 10.0) -> Path:
    """Write ``my_arm.urdf`` and ``my_arm.toml`` into ``out``; return the scenario path."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "my_arm.urdf").write_text(arm_urdf_text(ARM), encoding="utf-8")
    path = out / "my_arm.toml"
    path.write_text(SCENARIO.format(horizon=horizon), encoding="utf-8")
    tomllib.loads(path.read_text(encoding="utf-8"))  # fail early on a typo
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/own_arm", help="output folder")
    parser.add_argument("--horizon", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--no-replay", action="store_true", help="skip the meshcat replay")
    args = parser.parse_args()

    out = Path(args.out)
    scenario = toolkit.load_scenario(write_inputs(out, args.horizon))
    summary = toolkit.run_scenario(
        scenario, toolkit.RunOptions(out, figures=False, replay=not args.no_replay, progress=True)
    )
    print(toolkit.format_metrics([r.metrics for r in summary.runs]))
    raise SystemExit(0 if summary.ok else 1)


if __name__ == "__main__":
    main()
