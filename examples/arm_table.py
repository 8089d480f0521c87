"""Every example-robot-data arm, first try: ``elteam new`` + ``gains = "auto"``.

For each arm, a team of 4 on a ring with a 0.2 s delay on every edge (the
scenario ``toolkit.new_scenario`` writes: fingers, grippers and other limbs
locked, a posture leader, auto gains), run under Algorithms 1 and 2 with delay
compensation. A run passes with 0 barrier violations, RMS Z1 <= 1e-2 rad and
max |q - q_leader| <= 5e-2 rad over the second half of the horizon.

    python examples/arm_table.py                 # 10 s, writes the table into docs/robots.md
    python examples/arm_table.py --horizon 4 --arms ur5 panda --no-write

The table goes between the ``arm-table`` markers of docs/robots.md.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from toolkit.errors import ToolkitError
from toolkit.records.metrics import compute_metrics, markdown_table
from toolkit.scenario import parse_scenario
from toolkit.sim.assemble import assemble, assemble_team
from toolkit.sim.generate import new_scenario
from toolkit.sim.loop import simulate

ARMS = (
    "ur3_robot.urdf",
    "ur5",
    "ur10",
    "ur5_limited",
    "ur10_limited",
    "panda",
    "kinova",
    "z1",
    "b1_z1",
    "anymal_kinova",
    "xarm7",
    "so100",
    "so101",
    "talos_arm",
    "baxter",
    "tiago",
    "tiago_pro",
    "bravo7_gripper",
    "bravo7_no_ee",
)
"""The arms (example-robot-data names; ``ur3_robot.urdf`` is the UR3's own URDF,
since the name ``ur3`` loads a UR5)."""
LAWS = ("algorithm1", "algorithm2")
RMS_Z1 = 1e-2
LEADER = 5e-2
START, END = "<!-- arm-table:start -->", "<!-- arm-table:end -->"


def _source(arm: str) -> str:
    """The ``--robot`` argument of an arm (a file inside example-robot-data for a URDF)."""
    if not arm.endswith(".urdf"):
        return arm
    from example_robot_data.robots_loader import getModelPath

    sub = f"ur_description/urdf/{arm}"
    return str(Path(getModelPath(sub)) / sub)


def run_arm(arm: str, horizon: float, gains: dict | None = None) -> list[list[str]]:
    """The table rows of one arm: one per law, or one saying why it did not load.
    ``gains``: a ``[controller.gains]`` table to run instead of ``"auto"``."""
    try:
        data = tomllib.loads(new_scenario(_source(arm), horizon=horizon))
        sc = parse_scenario(data)
        team = assemble_team(sc)
        if gains is not None:
            data["controller"]["gains"] = _fit(gains, team.robots[0].nv)
            sc = parse_scenario(data)
    except ToolkitError as exc:
        reason = str(exc).split(":", 1)[-1].strip().split(";")[0][:90]
        return [[arm, "-", "-", "refused by validate", "-", "-", "-", "-", "-", reason]]
    rows = []
    robot = team.robots[0]
    for law in LAWS:
        loop = assemble(sc.with_run(law=law, compensate=True), team)
        t0 = time.perf_counter()
        record = simulate(loop)
        wall = time.perf_counter() - t0
        m = compute_metrics(record)
        lead = float(np.nanmax(m.leader_error_steady))
        ok = (
            m.status == "complete"
            and m.barrier_violations == 0
            and m.rms_z1_steady <= RMS_Z1
            and lead <= LEADER
        )
        fault = record.meta.fault
        rows.append(
            [
                arm,
                str(robot.nv),
                law,
                "converges" if ok else ("fault" if fault else "misses the targets"),
                str(m.barrier_violations),
                f"{m.rms_z1_steady:.2g}",
                f"{lead:.2g}",
                *_figures(loop),
                fault.message if fault else f"{wall:.1f} s",
            ]
        )
        print(" | ".join(rows[-1]), flush=True)
    return rows


def _fit(gains: dict, nv: int) -> dict:
    """``gains`` with each per-joint list cut or padded (last entry repeated) to ``nv``."""

    def fit(v):
        return (v[:nv] + [v[-1]] * (nv - len(v))) if isinstance(v, list) else v

    return {law: {k: fit(v) for k, v in table.items()} for law, table in gains.items()}


def _figures(loop) -> list[str]:
    """λmin(M) and the step figure of the run (from the auto design, else the checks)."""
    if loop.auto_gains is not None:
        auto = loop.auto_gains
        return [f"{auto.figures[0].lambda_min:.2g}", f"{max(auto.stability):.2f}"]
    steps = [f.value for f in loop.checks if f.kind == "step"]
    lam = loop.team.model_figures()[0][0].lambda_min
    return [f"{lam:.2g}", f"{max(steps):.2f}" if steps else "below 2"]


def table(arms, horizon: float, gains: dict | None = None) -> str:
    """The markdown table of ``arms``."""
    header = [
        "arm",
        "DoF",
        "law",
        "first try",
        "violations",
        f"RMS Z1 t≥{horizon / 2:g} s [rad]",
        f"max |q − q_leader| t≥{horizon / 2:g} s [rad]",
        "λmin(M) [kg·m²]",
        "h·λmax(M⁻¹K)",
        "sim wall / note",
    ]
    rows = [row for arm in arms for row in run_arm(arm, horizon, gains)]
    return markdown_table(header, rows)


def write(doc: Path, text: str, horizon: float) -> None:
    """Put ``text`` between the markers of ``doc``."""
    body = doc.read_text()
    head, rest = body.split(START, 1)
    _, tail = rest.split(END, 1)
    note = (
        f"Produced by `python examples/arm_table.py` (horizon {horizon:g} s, step 1 ms, "
        "4 followers on a ring, 0.2 s delay, compensation on).\n\n"
    )
    doc.write_text(f"{head}{START}\n{note}{text}\n{END}{tail}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--arms", nargs="+", default=list(ARMS))
    parser.add_argument("--doc", default=str(Path(__file__).parent.parent / "docs" / "robots.md"))
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--gains",
        metavar="SCENARIO",
        help="run the [controller.gains] of this scenario instead of auto (implies --no-write)",
    )
    args = parser.parse_args(argv)
    gains = None
    if args.gains:
        gains = tomllib.loads(Path(args.gains).read_text())["controller"]["gains"]
    text = table(args.arms, args.horizon, gains)
    if not args.no_write and gains is None:
        write(Path(args.doc), text, args.horizon)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
