"""The printout of ``elteam bench``: the Markdown table, targets, breakdowns, and the JSON file."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

from toolkit.bench.naive import NAIVE_ARM_STEPS
from toolkit.bench.rows import FLOOR, Row, ratio

NOTES = (
    "Times are medians over repeats, variants interleaved within each repeat; "
    "µs/step and the ratios use the timed loop only.",
    "toolkit: simulate() with Algorithm 2, the observer, the channel and recording "
    "(record_every as the scenario says: 1 for the 2-link teams, 10 for UR5); its total "
    "is the first run's (build included: one Pinocchio Data of the merged model).",
    "aba floor: 4 pinocchio.aba calls per step on the merged team model, nothing else.",
    "native aba floor: 4 calls per step of Pinocchio's C++ aba through the shim "
    "(toolkit.plant.native) in a compiled loop, nothing else. The toolkit row runs the "
    "native path (the whole block in one compiled call) unless its note says python-aba "
    "(ELTEAM_NATIVE=0, or no compiler).",
    "naive loop: per arm per RK4 stage one pinocchio.aba and one call of the law's kernel "
    "from Python; "
    "observer stepped with DistributedObserver + DelayLine; it runs fewer steps "
    f"({NAIVE_ARM_STEPS} / N), compared with the toolkit's q at the same step.",
    "MuJoCo: mjINT_RK4, timestep h, gravity -9.8 z, no contacts/damping/armature. "
    "ctrl is set once per step and held over MuJoCo's RK4 step, so the controller is "
    "sampled at 1 kHz (zero-order hold, weights by Euler) where the toolkit evaluates it at "
    "every RK4 stage: its q differs by the sampling error, hence the larger tolerance.",
    "mujoco + law per arm: observer stepped in numpy, the law's kernel called from Python "
    "once per arm per step. mujoco + compiled law, once per step: the toolkit's block "
    "observer and one compiled evaluate_at call per step.",
    "Equal work: toolkit against mujoco rk4 + compiled law, every stage (mj_forward at "
    "the four stages of the toolkit's own RK4, between its compiled stage kernels: the "
    "same q to round-off); toolkit, once per step (controller.rate = 1/step, the law "
    "held over each step) against mujoco + compiled law, once per step.",
    "toolkit, <law>: simulate() with that law instead of Algorithm 2 on the same team "
    "(e.g. a plug-in: --plugin FILE --law NAME); a different law, so no deviation check.",
)


def _fmt(x: float | None, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def format_table(rows: Sequence[Row]) -> str:
    """The benchmark table as Markdown."""
    head = (
        "| team | N | nv | variant | steps | median wall [s] | µs/step | real-time × "
        "| × floor | max \\|Δq\\| [rad] | tol | ok |"
    )
    lines = [head, "|" + "---|" * 12]
    floors = {(r.team, r.n): r.us_per_step for r in rows if r.variant == FLOOR and r.walls}
    for r in rows:
        if not r.walls:
            lines.append(
                f"| {r.team} | {r.n} | {r.nv} | {r.variant} | – | – | – | – | – | – | – | "
                f"{r.note} |"
            )
            continue
        wall = _fmt(r.wall, ".3f")
        if r.totals:
            wall += f" (total {r.totals[0]:.2f})"
        ok = {None: "", True: "yes", False: "NO"}[r.ok]
        lines.append(
            f"| {r.team} | {r.n} | {r.nv} | {r.variant} | {r.steps} | {wall} | "
            f"{_fmt(r.us_per_step, '.1f')} | {_fmt(r.rtf, '.2f')} | "
            f"{_fmt(ratio(r.us_per_step, floors.get((r.team, r.n), math.nan)), '.2f')} | "
            f"{_fmt(r.deviation, '.1e')} | {_fmt(r.tolerance, '.0e')} | {ok} |"
        )
    return "\n".join(lines)


def format_targets(items: Sequence[dict]) -> str:
    """The targets block as text."""
    lines = []
    for t in items:
        met = {None: "not measured", True: "met", False: "NOT MET"}[t["met"]]
        lines.append(f"- {t['target']}: measured {_fmt(t['measured'], '.2f')} -> {met}")
    return "\n".join(lines)


def format_end_to_end(e2e: dict) -> str:
    """The end-to-end breakdown as Markdown."""
    lines = [
        f"`{e2e['command']}`: **{e2e['total']:.2f} s** end to end "
        f"(the phases below, timed in a separate instrumented process, add up to "
        f"{e2e['phase_sum']:.2f} s).",
        "",
        "| phase | s | share |",
        "|---|---|---|",
    ]
    s = e2e["phase_sum"]
    for k, v in sorted(e2e["phases"].items(), key=lambda kv: -kv[1]):
        lines.append(f"| {k} | {v:.2f} | {100 * v / s:.0f} % |")
    if e2e.get("imports"):
        lines += [
            "",
            "Import time by package (`python -X importtime`, self times summed): "
            + ", ".join(f"{k} {v:.2f} s" for k, v in e2e["imports"]),
        ]
    return "\n".join(lines)


def format_report(result: dict) -> str:
    """The whole printout: table, targets, end-to-end breakdown, peak memory."""
    rows = result["_rows"]
    lines = [format_table(rows), ""]
    for info in result["teams"]:
        if "mujoco_model_error" in info:
            lines.append(
                f"- {info['team']} x {info['n']}: MuJoCo model from {info['mujoco_model']}, "
                f"max relative |qacc - aba| {info['mujoco_model_error']:.1e} at 20 random "
                f"states; MuJoCo law per arm vs compiled law: max |Δq| "
                f"{info['mujoco_per_arm_vs_compiled']:.1e} rad"
            )
    bad = [c for c in result["checks"] if not c["ok"]]
    lines.append(
        f"Checks: {len(result['checks']) - len(bad)} of {len(result['checks'])} within tolerance"
        + "".join(f"\n  FAILED: {c['check']}: {c['value']:.2e} > {c['tolerance']:.0e}" for c in bad)
    )
    lines += ["", "Notes:"] + [f"- {n}" for n in result["notes"]]
    lines += ["", "Targets:", format_targets(result["targets"])]
    if result["end_to_end"]:
        lines += ["", format_end_to_end(result["end_to_end"])]
    pm = result["peak_memory"]
    if pm:
        lines += [
            "",
            f"Peak memory of a {pm['arms']}-arm × {pm['horizon']:g} s run (record_every = "
            f"{pm['record_every']}, subprocess, RUSAGE_CHILDREN): {pm['peak_mib']:.0f} MiB max "
            f"RSS; {pm['rss_loop_mib']:.0f} MiB once built and stepping; the recorded arrays: "
            f"{pm['record_mib']:.0f} MiB (held twice while the record is assembled). "
            f"Run: {pm['total_s']:.0f} s, of which loop {pm['loop_s']:.0f} s.",
        ]
    return "\n".join(lines)


def save_json(result: dict, path: str | os.PathLike) -> Path:
    """Write the results (without the in-memory rows) as JSON."""
    data = {k: v for k, v in result.items() if not k.startswith("_")}
    p = Path(path)
    p.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    return p
