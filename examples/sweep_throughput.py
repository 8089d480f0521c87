"""Sweep throughput: runs per minute on the local process pool (1 and 2 workers) and on a
2-worker loopback Dask cluster, the scaling efficiency, and the per-run overhead.

    python examples/sweep_throughput.py [--runs 24] [--horizon 20]

Each engine is warmed up first (imports, compilation) with a short sweep, then a
timed sweep of ``--runs`` paper runs (each with its own initial-state noise) is
run on it. Figures:

* runs/min overall = runs / wall time of the timed sweep (first submission to last
  row), and steady = the rate between the N-th and the N-th-from-last row (N
  workers), without the start and the final drain;
* efficiency = (steady runs/min on N workers) / (N x steady runs/min on 1 worker);
* per-run overhead = what a run costs besides its own computation: the round trip
  of a run submitted alone minus its time inside the worker (pickling the task and
  the result, scheduling, transfer), plus expanding its scenario and writing and
  fsyncing its row in the parent; also as a fraction of the in-worker time;
* pickling: size and time of one task (scenario as plain data) with pickle and
  with cloudpickle (what Dask uses); row: time to append and fsync one CSV row.
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import tempfile
import time
from pathlib import Path

from toolkit.sweep import (
    RunTask,
    SweepOptions,
    local_dask_cluster,
    parse_sweep,
    process_pool,
    run_sweep,
    run_task,
)
from toolkit.sweep.table import RunTable

PROBES = 8
"""Runs submitted one at a time to probe the per-run overhead."""


def spec(runs: int, horizon: float, name: str):
    """``runs`` paper runs (Algorithm 2, T = 0.5 s), each with its own q0 noise."""
    return parse_sweep(
        {
            "name": name,
            "seed": 1,
            "replicates": runs,
            "set": {"sim.horizon": horizon, "sim.record_every": 10, "controller.law": "algorithm2"},
            "random": {"followers.*.q0": {"normal": 0.05}},
        }
    )


def measure(label: str, executor, workers: int, runs: int, horizon: float, submit) -> dict:
    """Warm the engine up, time ``runs`` runs on it, then probe the per-run overhead.

    Throughput is taken in the steady state: between the ``workers``-th and the
    ``workers``-th-from-last row, so that neither the start nor the final drain
    (workers idle because nothing is left to run) counts. The overhead is probed
    with runs submitted one at a time: round trip minus the time inside the worker
    (pickling the task and the result, scheduling, transfer), plus expanding the
    run's scenario and writing its row, both measured in this process.
    """
    stamps: list[tuple[float, dict]] = []
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(
            spec(2 * workers, 0.2, "warmup"),
            Path(tmp) / "w",
            SweepOptions(executor=executor, figures=False),
        )
        res = run_sweep(
            spec(runs, horizon, "timed"),
            Path(tmp) / "t",
            SweepOptions(
                executor=executor,
                figures=False,
                on_row=lambda row: stamps.append((time.perf_counter(), row)),
            ),
        )
    n = len(stamps)
    worker = sum(r["worker_time"] for _, r in stamps) / n
    loop = sum(r["wall_time"] for _, r in stamps) / n
    mid = stamps[workers : n - workers + 1]
    steady = (len(mid) - 1) / (mid[-1][0] - mid[0][0])  # runs/s
    s = spec(PROBES, horizon, "probe")
    trip = []
    for plan in s.runs():
        task = RunTask(plan.run_id, plan.data, s.base_dir, s.metrics)
        t = time.perf_counter()
        row = submit(task)
        trip.append((time.perf_counter() - t - row["worker_time"], row["worker_time"]))
    latency = statistics.median(x for x, _ in trip)
    compute = statistics.median(w for _, w in trip)
    out = {
        "label": label,
        "workers": workers,
        "runs": n,
        "rate": 60 * n / res.elapsed,
        "steady_rate": 60 * steady,
        "run_worker": worker,
        "run_loop": loop,
        "latency": latency,
        "compute": compute,
        "row": stamps[-1][1],
    }
    print(
        f"{label:<16} {out['rate']:6.1f} runs/min overall, {out['steady_rate']:6.1f} steady; "
        f"in-worker {worker:.3f} s/run (loop {loop:.3f} s); round-trip overhead "
        f"{latency * 1e3:5.1f} ms/run"
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="timed runs per engine")
    ap.add_argument("--horizon", type=float, default=20.0, help="simulated time per run [s]")
    ap.add_argument("--repeat", type=int, default=3, help="trials per engine (median)")
    args = ap.parse_args()
    print(
        f"{args.runs} runs of {args.horizon:g} s per engine; CPUs {os.cpu_count()}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )

    from distributed import Client

    trials: dict[str, list[dict]] = {}
    for k in range(args.repeat):  # interleaved, so that a burst of other load hits all
        print(f"-- trial {k + 1} of {args.repeat}")
        for n in (1, 2):
            with process_pool(n) as pool:
                r = measure(
                    f"process pool, {n}",
                    pool,
                    n,
                    args.runs,
                    args.horizon,
                    lambda t, pool=pool: pool.submit(run_task, t).result(),
                )
            trials.setdefault(r["label"], []).append(r)
        with local_dask_cluster(2) as cluster, Client(cluster) as client:
            r = measure(
                "dask local, 2",
                client,
                2,
                args.runs,
                args.horizon,
                lambda t, c=client: c.submit(run_task, t, pure=False).result(),
            )
        trials.setdefault(r["label"], []).append(r)
    # what the parent does per run: expand it, and write its row
    s = spec(200, args.horizon, "expand")
    t = time.perf_counter()
    plans = list(s.runs())
    expand = (time.perf_counter() - t) / len(plans)
    with tempfile.TemporaryDirectory() as tmp:
        table = RunTable(Path(tmp) / "runs.csv", s.columns)
        row = trials["process pool, 1"][0]["row"]
        t = time.perf_counter()
        for _ in range(200):
            table.write(row)
        table.close()
        write = (time.perf_counter() - t) / 200
    print(
        f"-- median over {args.repeat} trials; parent per run: expand {expand * 1e3:.2f} ms, "
        f"row write + fsync {write * 1e3:.2f} ms"
    )
    best = {}
    for label, rs in trials.items():
        rate = statistics.median(r["steady_rate"] for r in rs)
        over = statistics.median(r["latency"] for r in rs) + expand + write
        compute = statistics.median(r["compute"] for r in rs)
        best[label] = (rs[0]["workers"], rate)
        print(
            f"{label:<16} {rate:6.1f} runs/min (steady)   overhead {over * 1e3:5.1f} ms/run "
            f"= {100 * over / compute:4.2f} % of a run's in-worker time ({compute:.3f} s)"
        )
    one = best["process pool, 1"][1]
    for label, (n, rate) in best.items():
        if n > 1:
            print(f"scaling efficiency, {label:<16}: {100 * rate / (n * one):5.1f} % of {n}x")

    task = next(iter(spec(1, args.horizon, "p").runs()))
    task = RunTask(task.run_id, task.data, ".", spec(1, 1.0, "p").metrics)
    import cloudpickle

    for name, dumps in (("pickle", pickle.dumps), ("cloudpickle", cloudpickle.dumps)):
        t = time.perf_counter()
        for _ in range(1000):
            blob = dumps(task)
        dt = (time.perf_counter() - t) / 1000
        print(f"task {name:<11}: {len(blob)} bytes, {dt * 1e6:.0f} us (dumps)")


if __name__ == "__main__":
    main()
