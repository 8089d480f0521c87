"""How long the agents of a deployment wait for each other: the timing choices.

A lockstep deployment trades two goods. Waiting for every message of a tick keeps
the deployment on its traced twin's trajectory; keeping every deadline keeps the
loop real-time. :data:`TIMINGS` is the table of choices (``elteam deploy --timing``,
:attr:`toolkit.deploy.plan.DeployedRun.timing`). This module imports nothing but the
standard library, so that the command-line flags can offer its keys.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_TIMING", "TIMINGS", "Waits"]


@dataclass(frozen=True)
class Waits:
    """How long the lockstep agents wait for each other's messages [control periods].

    Attributes:
        command: The plant, for a tick's commands from every live follower.
        first: The plant, for the run's first tick (every process wakes at once).
        state: A follower, for the plant's state of its tick.
    """

    command: float
    first: float
    state: float


TIMINGS: dict[str, Waits] = {
    "agreement": Waits(command=2.0, first=3.0, state=1.5),
    "real-time": Waits(command=0.75, first=0.75, state=0.5),
}
"""The deployment's timing choices (:attr:`toolkit.deploy.plan.DeployedRun.timing`).

``"agreement"`` (the default) waits long enough that a loaded machine still runs
each tick on its own state and commands: the deployment then follows its traced
twin to round-off, and an overloaded one runs late as a whole. ``"real-time"``
keeps the deadlines instead: a message that misses its short wait is left to the
next tick (the plant holds the previous command, the follower uses the last state),
so fewer ticks run late and the trajectory departs from the twin's by what the
misses did."""

DEFAULT_TIMING = "agreement"
"""The timing a deployment takes unless told otherwise."""
