"""Peak memory of a large run, read in a wrapper process with ``getrusage(RUSAGE_CHILDREN)``."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

from toolkit.interpreter import python_command, safe_env, toolkit_path_code

MEMORY_ARMS = 256

MEMORY_HORIZON = 20.0

MEMORY_RECORD_EVERY = 10


_MEMORY_WRAPPER = """
import resource, subprocess, sys
p = subprocess.run(
    [sys.executable, "-P", "-c", sys.argv[1]], check=True, capture_output=True, text=True
)
print(p.stdout.strip().splitlines()[-1])
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


_MEMORY_RUN = """
import dataclasses, json, time
from toolkit.bench.memory import rss_mib
from toolkit.bench.teams import arm_team
from toolkit.sim.loop import run_once
sc = arm_team({n}, {horizon})
sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, record_every={every}))
seen = []
def first_block(t, q):
    if not seen:
        seen.append(rss_mib())
t0 = time.perf_counter()
rec = run_once(sc, callback=first_block)
total = time.perf_counter() - t0
assert rec.complete, rec.meta.status
print(json.dumps({{"loop": rec.meta.wall_time, "total": total, "rss_loop_mib": seen[0]}}))
"""


def rss_mib() -> float:
    """Current resident set size of this process [MiB] (Linux ``/proc``; NaN elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def peak_memory(
    n: int = MEMORY_ARMS,
    horizon: float = MEMORY_HORIZON,
    every: int = MEMORY_RECORD_EVERY,
) -> dict:
    """Peak RSS of an ``n``-arm run in a subprocess (``getrusage(RUSAGE_CHILDREN)``).

    A wrapper process runs the simulation as its only child and reads
    ``RUSAGE_CHILDREN.ru_maxrss``.

    Returns:
        ``{"arms", "horizon", "record_every", "peak_mib", "rss_loop_mib",
        "record_mib", "loop_s", "total_s"}``: peak RSS, RSS when the first block
        of steps is done (team built, record buffers allocated), the size of the
        recorded arrays, and the run's loop and total times.
    """
    proc = subprocess.run(  # -P: nothing in the working folder is imported
        python_command(
            "-c",
            _MEMORY_WRAPPER,
            toolkit_path_code() + _MEMORY_RUN.format(n=n, horizon=horizon, every=every),
        ),
        env=safe_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    lines = proc.stdout.strip().splitlines()
    child = json.loads(lines[-2])
    peak = int(lines[-1]) / 1024.0  # KiB on Linux
    nv = 2 * n
    rows = round(horizon / 1e-3) // every + 1
    return {
        "arms": n,
        "horizon": horizon,
        "record_every": every,
        "peak_mib": peak,
        "rss_loop_mib": child["rss_loop_mib"],
        "record_mib": rows * (11 * nv + n) * 8 / 2**20,
        "loop_s": child["loop"],
        "total_s": child["total"],
    }
