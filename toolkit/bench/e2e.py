"""``elteam run`` end to end: its wall time from the shell, and a phase-by-phase breakdown.

The breakdown runs in an instrumented child process (``_E2E_CHILD``), and the
import times come from ``python -X importtime``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from toolkit.interpreter import python_command, safe_env, toolkit_path_code
from toolkit.scenario import load_scenario


def _elteam_command() -> list[str]:
    exe = Path(sys.executable).with_name("elteam")
    return [str(exe)] if exe.is_file() else python_command("-m", "toolkit.cli")


_E2E_CHILD = """
import json, sys, time
t0 = time.perf_counter()
import toolkit.cli, toolkit.run
t1 = time.perf_counter()
import toolkit.viz.figures, toolkit.viz.replay
t2 = time.perf_counter()
from toolkit.bench.e2e import e2e_phases
phases = e2e_phases(sys.argv[1])
phases = {"import toolkit + pinocchio/numba/scipy": t1 - t0,
          "import matplotlib/meshcat (figures, replay)": t2 - t1, **phases}
print(json.dumps(phases))
"""


def e2e_phases(out_dir: str) -> dict[str, float]:
    """What ``elteam run --law algorithm1`` does on the paper scenario, phase by phase [s]."""
    from toolkit.files import write_text
    from toolkit.outputs import replay_job
    from toolkit.records.metrics import compute_metrics, format_metrics
    from toolkit.sim.loop import run_once
    from toolkit.viz.figures import write_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ph: dict[str, float] = {}
    t = time.perf_counter()
    sc = load_scenario().with_run(law="algorithm1")
    ph["load scenario"] = time.perf_counter() - t
    t = time.perf_counter()
    rec = run_once(sc)
    total = time.perf_counter() - t
    ph["simulate: setup (build, numba cache load)"] = total - rec.meta.wall_time
    ph["simulate: step loop (20 000 steps)"] = rec.meta.wall_time
    folder = out / "paper_algorithm1"
    folder.mkdir(exist_ok=True)
    t = time.perf_counter()
    rec.save(out / "paper_algorithm1.npz")
    ph["record save (.npz)"] = time.perf_counter() - t
    t = time.perf_counter()
    write_figures(rec, folder)
    ph["figures (matplotlib)"] = time.perf_counter() - t
    t = time.perf_counter()
    replay_job(rec, folder / "replay.html", ())
    ph["replay.html (meshcat)"] = time.perf_counter() - t
    t = time.perf_counter()
    m = compute_metrics(rec)
    format_metrics([m])
    write_text(out / "metrics.json", json.dumps(m.to_dict(), allow_nan=True))
    ph["metrics + report"] = time.perf_counter() - t
    return ph


def _top_imports(stderr: str, count: int = 8) -> list[tuple[str, float]]:
    """Import time per top-level package from ``-X importtime`` output [s].

    Sums each module's *self* time into its root package (``scipy.linalg`` ->
    ``scipy``), so a package is charged for its own modules wherever they were
    imported from.
    """
    totals: dict[str, float] = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:"):
            continue
        parts = line[len("import time:") :].split("|")
        try:
            own = float(parts[0])
        except (ValueError, IndexError):
            continue
        pkg = parts[2].strip().split(".")[0].lstrip("_") or "?"
        totals[pkg] = totals.get(pkg, 0.0) + own * 1e-6
    return sorted(totals.items(), key=lambda kv: -kv[1])[:count]


def end_to_end(say: Callable[[str], None] = print) -> dict:
    """Time ``elteam run --law algorithm1`` (paper scenario) from the shell, with a breakdown.

    Returns:
        ``{"command", "total", "phases", "phase_sum", "startup", "imports"}`` (seconds).
    """
    env = safe_env({**os.environ, "MPLBACKEND": "Agg"})  # children: no working-folder imports
    tmp = Path(tempfile.mkdtemp(prefix="elteam-bench-"))
    try:
        cmd = [*_elteam_command(), "run", "--law", "algorithm1", "--out", str(tmp / "run")]
        say("  end to end: " + " ".join(cmd[-5:]))
        t = time.perf_counter()
        proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
        total = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"elteam run failed ({proc.returncode}): {proc.stderr[-2000:]}")
        t = time.perf_counter()
        subprocess.run(python_command("-c", "pass"), env=env, check=True)
        startup = time.perf_counter() - t
        say("  end to end: breakdown")
        proc = subprocess.run(
            python_command("-c", toolkit_path_code() + _E2E_CHILD, str(tmp / "phases")),
            cwd=tmp,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        phases = {"python start-up": startup, **json.loads(proc.stdout.strip().splitlines()[-1])}
        proc = subprocess.run(
            python_command(
                "-X",
                "importtime",
                "-c",
                toolkit_path_code()
                + "import toolkit.cli, toolkit.run, toolkit.viz.figures, toolkit.viz.replay",
            ),
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        imports = _top_imports(proc.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "command": "elteam run --law algorithm1 (paper scenario, figures and replay on)",
        "total": total,
        "phases": phases,
        "phase_sum": sum(phases.values()),
        "imports": imports,
    }
