"""Sweep throughput: runs per minute on the local process pool (1 and 2 workers) and on a
2-worker loopback Dask cluster, the scaling efficiency, and the per-run overhead.

    python examples/sweep_throughput.py [--runs 24] [--horizon 20]

Each engine is warmed up first (imports, compilation) with a short sweep, then a
timed sweep of ``--runs`` paper runs (each with its own initial-state noise) is
run on it. Figures:

* runs/min = runs / wall time of the timed sweep (first submission to last row);
* efficiency = (runs/min on N workers) / (N x runs/min on 1 worker);
* per-run overhead = (N x wall time - sum of the time spent inside the workers) / runs,
  i.e. what a run costs besides its own computation (scheduling, pickling the
  task and the result, writing its row), as a fraction of the mean in-worker time;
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

from toolkit.sweep import RunTask, _Table, local_dask_cluster, parse_sweep, process_pool, run_sweep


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


def measure(label: str, executor, workers: int, runs: int, horizon: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(
            spec(2 * workers, 0.2, "warmup"), Path(tmp) / "w", executor=executor, figures=False
        )
        res = run_sweep(
            spec(runs, horizon, "timed"), Path(tmp) / "t", executor=executor, figures=False
        )
        from toolkit.sweep import read_table

        rows = read_table(res.table)
    worker = sum(r["worker_time"] for r in rows)
    loop = sum(r["wall_time"] for r in rows)
    n = len(rows)
    over = (workers * res.elapsed - worker) / n
    out = {
        "label": label,
        "workers": workers,
        "runs": n,
        "rate": 60 * n / res.elapsed,
        "run_worker": worker / n,
        "run_loop": loop / n,
        "overhead": over,
        "overhead_frac": over / (worker / n),
    }
    print(
        f"{label:<22} {out['rate']:7.1f} runs/min   in-worker {out['run_worker']:.3f} s/run "
        f"(loop {out['run_loop']:.3f} s)   overhead {over * 1e3:6.1f} ms/run "
        f"= {100 * out['overhead_frac']:4.1f} %"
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
                r = measure(f"process pool, {n}", pool, n, args.runs, args.horizon)
            trials.setdefault(r["label"], []).append(r)
        with local_dask_cluster(2) as cluster, Client(cluster) as client:
            r = measure("dask local, 2", client, 2, args.runs, args.horizon)
        trials.setdefault(r["label"], []).append(r)
    print(f"-- median over {args.repeat} trials")
    best = {}
    for label, rs in trials.items():
        rate = statistics.median(r["rate"] for r in rs)
        frac = statistics.median(r["overhead_frac"] for r in rs)
        over = statistics.median(r["overhead"] for r in rs)
        best[label] = (rs[0]["workers"], rate)
        print(
            f"{label:<22} {rate:7.1f} runs/min   overhead {over * 1e3:6.1f} ms/run "
            f"= {100 * frac:4.1f} % of a run's in-worker time"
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
    with tempfile.TemporaryDirectory() as tmp:
        cols = [f"c{i}" for i in range(22)]
        table = _Table(Path(tmp) / "runs.csv", cols)
        t = time.perf_counter()
        for k in range(200):
            table.write({c: k * 0.123456789 for c in cols})
        table.close()
        print(f"row write + fsync : {(time.perf_counter() - t) / 200 * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
