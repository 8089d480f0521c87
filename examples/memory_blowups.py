"""Peak memory of the small hostile inputs that once blew up, each in a capped child.

    python examples/memory_blowups.py [--tree DIR] [--cap-gib 3] [CASE ...]

Every case runs ``python -m toolkit.cli ...`` in a child process whose address
space is capped (``RLIMIT_AS``, default 3 GiB), so nothing can take the machine
down; the figure is the child's peak resident memory (``ru_maxrss`` of
``RUSAGE_CHILDREN``, one child per case). ``--tree`` runs the toolkit of another
checkout (e.g. an older version, to compare), through ``PYTHONPATH``. The inputs
are generated in a temporary folder: chain URDFs of 300 and 1000 joints (101 kB,
339 kB), a results file whose member inflates to 4 GB (3.9 MB on disk; making it
streams 4 GB through zlib, about 10 s), a 10 kB record whose time axis spans
3e6 s, scenarios with a 1e6 s delay, ``record_every = 1e30``, a 10^400 or a
5000-digit number, a 4.6 GB record, and a 170-byte sweep spec of 1e7 runs.
CASE selects cases by a substring of their label.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_RUNNER = """
import json, resource, subprocess, sys, time
cap, timeout, args = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
def lim():
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
t = time.time()
try:
    p = subprocess.run(args, preexec_fn=lim, capture_output=True, text=True, timeout=timeout)
    rc, err = p.returncode, p.stderr
except subprocess.TimeoutExpired:
    rc, err = "timeout", ""
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps({"rc": rc, "rss": rss, "wall": time.time() - t, "err": err}))
"""


def chain_urdf(n: int) -> str:
    """A serial chain of n revolute joints (about 340 bytes per joint)."""
    inertia = '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
    parts = [f'<robot name="chain"><link name="l0"><inertial><mass value="1"/>{inertia}']
    parts.append("</inertial></link>")
    for k in range(1, n + 1):
        parts.append(
            f'<link name="l{k}"><inertial><origin xyz="0 0 0.05"/><mass value="0.1"/>{inertia}'
            f'</inertial></link><joint name="j{k}" type="revolute"><parent link="l{k - 1}"/>'
            f'<child link="l{k}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-1" upper="1" effort="10" velocity="2"/></joint>'
        )
    return "".join([*parts, "</robot>"])


class Inputs:
    """The hostile inputs, made once in ``work`` with the toolkit of ``tree``."""

    def __init__(self, work: Path, tree: str) -> None:
        self.work, self.tree = work, tree

    def small_record(self) -> Path:
        path = self.work / "small.npz"
        if not path.exists():
            code = (
                "import dataclasses\n"
                "from toolkit.scenario import load_scenario\n"
                "from toolkit.sim.loop import run_once\n"
                "sc = load_scenario().with_run(law='algorithm1')\n"
                "sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, horizon=0.05))\n"
                f"run_once(sc).save({str(path)!r})\n"
            )
            env = dict(os.environ, PYTHONPATH=self.tree)
            subprocess.run([sys.executable, "-c", code], check=True, env=env)
        return path

    def _members(self) -> dict[str, np.ndarray]:
        with np.load(self.small_record()) as d:
            return {k: d[k] for k in d.files}

    def stretched(self) -> Path:
        path = self.work / "stretched.npz"
        arrays = self._members()
        arrays["signal_t"] = np.linspace(0.0, 3e6, arrays["signal_t"].size)
        np.savez_compressed(path, **arrays)
        return path

    def bomb(self, member: str) -> Path:
        """The small record with ``member`` replaced by 4 GB of zeros (8 columns)."""
        path = self.work / f"bomb_{member}.npz"
        arrays = {k: v for k, v in self._members().items() if k != member}
        np.savez_compressed(path, **arrays)
        rows = 4 * 10**9 // 64
        header = {"descr": "<f8", "fortran_order": False, "shape": (rows, 8)}
        with (
            zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf,
            zf.open(f"{member}.npy", "w", force_zip64=True) as fh,
        ):
            np.lib.format.write_array_header_2_0(fh, header)
            chunk = bytes(64 * 2**20)
            left = rows * 64
            while left:
                fh.write(chunk[: min(left, len(chunk))])
                left -= min(left, len(chunk))
        return path

    def scenario(self, name: str, **sim) -> Path:
        text = (Path(self.tree) / "toolkit" / "scenarios" / "paper.toml").read_text()
        delay = sim.pop("delay", None)
        if delay is not None:
            text = re.sub(r"(?m)^delay\s*=.*$", f"delay = {delay}", text)
        for key, value in sim.items():
            text = re.sub(rf"(?m)^{key}\s*=.*$", "", text)
            text = text.replace("[sim]\n", f"[sim]\n{key} = {value}\n", 1)
        path = self.work / f"{name}.toml"
        path.write_text(text)
        return path


def cases(inp: Inputs) -> dict[str, Callable[[], list[str]]]:
    (inp.work / "chain1000.urdf").write_text(chain_urdf(1000))
    (inp.work / "chain300.urdf").write_text(chain_urdf(300))
    spec = inp.work / "huge.toml"
    spec.write_text(
        'name = "huge"\nreplicates = 1000000\n[set]\n"sim.horizon" = 0.01\n'
        '[grid]\n"sim.disturbance" = [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09]\n'
    )
    run = ["--no-figures", "--no-replay", "--quiet", "--law", "algorithm1"]
    sc = inp.scenario
    return {  # built lazily: only the selected cases make their inputs
        "validate 1000-joint URDF": lambda: ["validate", "chain1000.urdf", "--samples", "20"],
        "validate 300-joint URDF": lambda: ["validate", "chain300.urdf", "--samples", "20"],
        "replay: member inflating to 4 GB, unused": lambda: [
            "replay", str(inp.bomb("signal_zbomb")), "--html", "b.html"],
        "replay: q inflating to 4 GB": lambda: [
            "replay", str(inp.bomb("signal_q")), "--html", "q.html"],
        "replay: 10 kB record spanning 3e6 s": lambda: [
            "replay", str(inp.stretched()), "--html", "s.html"],
        "replay --fps 1e9": lambda: [
            "replay", str(inp.small_record()), "--html", "f.html", "--fps", "1e9"],
        "run: delay 1e6 s, horizon 0.2 s": lambda: [
            "run", str(sc("delay", horizon=0.2, delay="1e6")), "--out", "o1", *run],
        "run: record_every = 1e30": lambda: [
            "run", str(sc("every", horizon=0.2, record_every=10**30)), "--out", "o2", *run],
        "run: a 10^400 number": lambda: [
            "run", str(sc("bigint", horizon=0.2, gravity=10**400)), "--out", "o3", *run],
        "run: a 5000-digit number": lambda: [
            "run", str(sc("digits", horizon=0.2, gravity="9" * 5000)), "--out", "o4", *run],
        "run: a 4.6 GB record (5000 s at 1 kHz)": lambda: [
            "run", str(sc("bigrec", horizon=5000.0, record_every=1)), "--out", "o5", *run],
        "sweep: 170-byte spec of 1e7 runs": lambda: [
            "sweep", str(spec), "--workers", "0", "--out", "sw", "--quiet", "--no-figures"],
    }  # fmt: skip


def measure(tree: str, args: list[str], cap: int, work: Path, timeout: float = 90.0) -> dict:
    cmd = [sys.executable, "-c", _RUNNER, str(cap), str(timeout)]
    cmd += [sys.executable, "-m", "toolkit.cli", *args]
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=work)
    res = json.loads(out.stdout)
    lines = [ln for ln in res["err"].strip().splitlines() if ln.strip()]
    tb = any(ln.startswith("Traceback") for ln in lines)
    res["summary"] = ("TRACEBACK: " if tb else "") + (lines[-1][:150] if lines else "")
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", default=str(ROOT), help="checkout whose toolkit runs")
    p.add_argument("--cap-gib", type=float, default=3.0, help="address-space cap [GiB]")
    p.add_argument("case", nargs="*", help="substrings of the case labels to run")
    a = p.parse_args()
    cap = int(a.cap_gib * 2**30)
    with tempfile.TemporaryDirectory(prefix="elteam-blowups-") as tmp:
        work = Path(tmp)
        inp = Inputs(work, str(Path(a.tree).resolve()))
        all_cases = cases(inp)
        for label, make in all_cases.items():
            if a.case and not any(c in label for c in a.case):
                continue
            r = measure(inp.tree, make(), cap, work)
            print(
                f"{label:42s} rc={r['rc']!s:8s} peak {r['rss']:6.0f} MiB "
                f"{r['wall']:6.1f} s  {r['summary']}",
                flush=True,
            )
    print(f"cap {a.cap_gib:g} GiB of address space; load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
