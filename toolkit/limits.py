"""Memory budget: how much one run, or one results file being loaded, may take.

Inputs are checked against it before anything is allocated for them: a scenario
whose record, delay buffers and observer blocks would not fit
(:func:`toolkit.scenario.budget.estimate_memory`), a results file whose members would
inflate beyond it (:meth:`toolkit.records.record.Record.load`).

The budget is the environment variable ``ELTEAM_MEMORY_BUDGET`` when it is set
(bytes, or a size such as ``"12GiB"``, ``"800MB"``), else an eighth of this
machine's physical memory (3 GiB on a 24 GiB machine), and never more than the
memory available right now. Raise it for a large study on a machine of your own,
e.g. ``ELTEAM_MEMORY_BUDGET=16GiB elteam run big.toml``.
"""

from __future__ import annotations

import os
import re

from toolkit.errors import ToolkitError

__all__ = [
    "CHUNK_NV",
    "ENV_BUDGET",
    "MAX_ROBOT_JOINTS",
    "MAX_TEAM_JOINTS",
    "available_memory",
    "budget_hint",
    "format_bytes",
    "memory_budget",
    "parse_size",
]

MAX_ROBOT_JOINTS = 128
"""Most movable joints one follower may have. Pinocchio's ``Data`` allocates four
nv x nv x nv tensors of second-order RNEA derivatives (``d2tau_dqdq``,
``d2tau_dvdv``, ``d2tau_dqdv``, ``d2tau_dadq``) whatever is computed: 32 nv³
bytes, 68 MB at 128 joints, 32 GB at 1000."""

MAX_TEAM_JOINTS = 32_768
"""Most joints over a whole team."""

CHUNK_NV = 64
"""Largest joint count of one merged plant model used for forward dynamics
(:class:`toolkit.plant.team.TeamPlant`): Pinocchio's ``Data`` of a chunk of ``c``
joints takes about 32 c³ bytes, which the memory estimate counts."""

ENV_BUDGET = "ELTEAM_MEMORY_BUDGET"
"""Environment variable that sets the memory budget."""

DEFAULT_FRACTION = 8
"""Without ``ELTEAM_MEMORY_BUDGET``, the budget is physical memory / this."""

_UNITS = {
    "": 1,
    "b": 1,
    "kb": 10**3,
    "mb": 10**6,
    "gb": 10**9,
    "tb": 10**12,
    "kib": 2**10,
    "mib": 2**20,
    "gib": 2**30,
    "tib": 2**40,
}


def parse_size(text: str) -> int:
    """Bytes of a size such as ``"3GiB"``, ``"500 MB"`` or ``"1073741824"``.

    Raises:
        ToolkitError: for anything else.
    """
    m = re.fullmatch(r"\s*([0-9]{1,15}(?:\.[0-9]{1,6})?)\s*([a-zA-Z]{0,3})\s*", str(text))
    if not m or m.group(2).lower() not in _UNITS:
        raise ToolkitError(f"{ENV_BUDGET}={text!r} is not a size; write bytes or e.g. 12GiB, 800MB")
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


def _physical_memory() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * 2**30


def available_memory() -> int:
    """Memory available to new allocations now [bytes] (``MemAvailable`` on Linux)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return _physical_memory()


def memory_budget() -> int:
    """The memory budget [bytes] (see the module docstring)."""
    raw = os.environ.get(ENV_BUDGET)
    if raw:
        return parse_size(raw)
    return min(_physical_memory() // DEFAULT_FRACTION, available_memory())


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"1.5 GiB"``, ``"300 MiB"`` or ``"12 kiB"``."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def budget_hint() -> str:
    """How to raise the budget, for error messages."""
    return f"the memory budget is {format_bytes(memory_budget())}; raise it with {ENV_BUDGET}=..."
