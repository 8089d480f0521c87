"""``elteam bench --deploy``: the transport's figures on loopback, at several rates and team sizes.

Each configuration is a real deployment (:func:`toolkit.deploy.launch.deploy`) of
the paper team grown to ``n`` arms (the topology of
:func:`toolkit.bench.teams.arm_team`) at one control rate, on the raw network
(``--raw-network``: the packets go out at once, so what is measured is the
machine and the transport, not the scenario's 0.5 s delays). From each record's
deployment figures it reports:

* **hop latency** p50/p99/max: from the instant a plant state stands for to its
  receipt, and from a follower's tick to the plant's receipt of its command;
* **packet hop** p50/p99/max: from a follower's tick to a neighbour's receipt of its
  observer packet (a tick's work before the send included);
* **transit** p50/p99/max: from the instant a follower handed an observer packet to the
  transport to its neighbour's receipt (the trip through the hub alone);
* **tick jitter** p50/p99/max: how late each tick started after its release;
* **deadline misses**: ticks that finished after the next release, or were
  skipped, as a share of the ticks due.

Nothing here asserts a time: it prints what it measured.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from toolkit.deploy.timing import REALTIME_TIMING
from toolkit.scenario import load_scenario

DEPLOY_RATES = (200.0, 500.0, 1000.0)
"""Control rates of ``elteam bench --deploy`` [Hz]."""
DEPLOY_TEAMS = (4, 8)
"""Team sizes of ``elteam bench --deploy``."""
DEPLOY_HORIZON = 4.0
"""Run length of each configuration [s]."""
BENCH_TIMING = REALTIME_TIMING
"""The deployments' timing unless told otherwise: the bench measures the deadlines."""


def team_toml(n: int) -> str:
    """The scenario text of the paper team grown to ``n`` arms (``arm_team``'s topology:
    the leader feeds the first half, follower ``half + k`` hears follower ``k``, the
    second half is a ring), 0.5 s on every edge."""
    paper = load_scenario()
    lines = ['name = "deploy_bench"', "[sim]", "horizon = 20.0", "step = 0.001"]
    lines += ["record_every = 1", "gravity = 9.8", "disturbance = 0.05"]
    rates = [0.8, 0.5, 0.35, 0.25]
    for i in range(n):
        base = paper.followers[i % 4]
        q0 = ", ".join(repr(float(x)) for x in base.q0)
        lines += ["[[followers]]", f'name = "f{i + 1}"', f'robot = "{base.source}"']
        lines += [f"q0 = [{q0}]"]
    half = max(1, n // 2)
    edges = [("leader", f"f{k + 1}") for k in range(half)]
    edges += [(f"f{(k - half) % half + 1}", f"f{k + 1}") for k in range(half, n)]
    if n - half > 1:
        ring = [f"f{k + 1}" for k in range(half, n)]
        edges += [(a, b) for a, b in zip(ring, ring[1:] + ring[:1], strict=True)]
    pairs = ", ".join(f'["{a}", "{b}"]' for a, b in edges)
    lines += ["[graph]", "delay = 0.5", f"edges = [{pairs}]"]
    lines += ["[leader]", 'S = [[0, "0.1*pi", 0], ["-0.1*pi", 0, 0], [0, 0, 0]]']
    lines += ["v0 = [0, 1, 1]", 'F = [[0, "pi/6", "pi/2"], [0, "2*pi/3", 0]]']
    rate = ", ".join(repr(rates[i % 4]) for i in range(n))
    lines += ["[constraint]", 'kind = "envelope"']
    lines += [f"ka = {{ offset = 1.8, amplitude = 15.0, rate = [{rate}] }}"]
    lines += [f"kb = {{ offset = 2.2, amplitude = 15.0, rate = [{rate}] }}"]
    lines += ["[controller]", 'law = "algorithm1"', "[controller.gains.algorithm1]"]
    lines += ["k1 = 10.0", "K2 = 20.0", "alpha = 1.0", "mu = 10.0", "beta = 1.0"]
    lines += ["[controller.network]", "nodes = 6", "width = 2.0", 'centers = "paper"']
    lines += ["[observer]", 'compensate = "age"']
    return "\n".join(lines) + "\n"


def run_deploy_bench(
    rates: Sequence[float] = DEPLOY_RATES,
    teams: Sequence[int] = DEPLOY_TEAMS,
    horizon: float = DEPLOY_HORIZON,
    say: Callable[[str], None] = print,
    timing: str = BENCH_TIMING,
) -> list[dict]:
    """Deploy each (team size, rate) on loopback and collect its figures.

    ``timing`` is the deployments' :attr:`~toolkit.deploy.plan.DeployedRun.timing`.

    Returns:
        One row per configuration: ``followers``, ``rate`` [Hz], ``ticks``, ``late``
        (missed or skipped ticks), ``late_share``, and ``hop``, ``packet``, ``transit``,
        ``jitter``,
        each ``{"p50", "p99", "max"}`` [s], ``status``.
    """
    from toolkit.deploy.launch import DeployOptions, deploy
    from toolkit.deploy.plan import DeployedRun
    from toolkit.records import Record

    rows = []
    with tempfile.TemporaryDirectory(prefix="elteam-bench-deploy-") as tmp:
        for n in teams:
            path = Path(tmp) / f"team{n}.toml"
            path.write_text(team_toml(n), encoding="utf-8")
            for rate in rates:
                say(f"deploy bench: {n} followers at {rate:g} Hz, {horizon:g} s")
                run = DeployedRun(str(path), rate=rate, horizon=horizon, timing=timing)
                out = Path(tmp) / f"out{n}_{rate:g}"
                res = deploy(run, DeployOptions(out=str(out), raw_network=True, check=False))
                rec = Record.load(res.record, signals=("t",))
                rows.append(deploy_row(n, rate, horizon, rec))
    return rows


def deploy_row(n: int, rate: float, horizon: float, rec) -> dict:
    """One configuration's figures from its record (see :func:`run_deploy_bench`)."""
    d = rec.meta.extra.get("deploy", {})
    ticks = int(sum(d.get("ticks", {}).values()))
    due = n * (round(rate * horizon) + 1)
    late = int(sum(d.get("deadline_misses", {}).values())) + max(due - ticks, 0)
    return {
        "followers": n,
        "rate": float(rate),
        "ticks": ticks,
        "due": due,
        "late": late,
        "late_share": late / max(due, 1),
        "hop": d.get("hop_latency"),
        "packet": d.get("packet_age"),
        "transit": d.get("packet_transit"),
        "jitter": d.get("tick_jitter"),
        "status": str(rec.meta.status),
    }


def format_deploy_rows(rows: Sequence[dict]) -> str:
    """The rows as a table: times in ms."""

    def ms(stats: dict | None) -> str:
        if not stats or stats.get("p50") is None:
            return "-"
        return "/".join(f"{1e3 * stats[k]:.2f}" for k in ("p50", "p99", "max"))

    head = ["followers", "rate [Hz]", "late ticks", "hop p50/p99/max [ms]",
            "packet p50/p99/max [ms]", "transit p50/p99/max [ms]",
            "tick jitter p50/p99/max [ms]", "status"]  # fmt: skip
    body = [
        [
            str(r["followers"]),
            f"{r['rate']:g}",
            f"{r['late']}/{r['due']} ({r['late_share']:.2%})",
            ms(r["hop"]),
            ms(r["packet"]),
            ms(r.get("transit")),
            ms(r["jitter"]),
            r["status"],
        ]
        for r in rows
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join(fmt.format(*line) for line in [head, *body])


__all__ = [
    "BENCH_TIMING",
    "DEPLOY_HORIZON",
    "DEPLOY_RATES",
    "DEPLOY_TEAMS",
    "deploy_row",
    "format_deploy_rows",
    "run_deploy_bench",
    "team_toml",
]
