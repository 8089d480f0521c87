"""How the agents of a deployment keep time with each other: the timing choices.

A deployment trades two goods. Waiting for every message of a tick keeps the
deployment on its traced twin's trajectory; keeping every deadline keeps the loop
real-time. :data:`TIMINGS` is the table of choices (``elteam deploy --timing``,
:attr:`toolkit.deploy.plan.DeployedRun.timing`). This module imports nothing but the
standard library, so that the command-line flags and the hub can read it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_TIMING", "REALTIME_ROLES", "REALTIME_TIMING", "TIMINGS", "Waits"]

REALTIME_ROLES: dict[str, int] = {
    "hub": 10,
    "follower": 10,
    "leader": 10,
    "plant": 5,
    "recorder": 1,
}
"""The ``SCHED_FIFO`` priority (1..99) of each role under a real-time timing: above
every ordinary process, far below the kernel's own real-time threads (50 and up).
The followers, and the hub and the leader their messages come through and from, are
first, so that a tick is never queued behind other work; the simulated plant is next
(a burst of catching up must not delay a tick); the recorder, which only gathers and
whose work comes in bursts, is last."""


@dataclass(frozen=True)
class Waits:
    """How the agents of a run keep time with each other.

    Attributes:
        command: Lockstep plant: how long it waits for a tick's commands from every
            live follower [control periods].
        first: Lockstep plant: the same for the run's first tick (every process wakes
            at once) [control periods].
        state: How long a follower waits for the plant's state of its tick's instant
            before it takes the newest it has [control periods]; 0: it never waits.
        lockstep: The simulated plant steps a control period at a time, under the
            commands of that period's tick (the simulator's zero-order hold), after
            waiting for them; ``False``: it steps at its own step in real time and
            latches the newest command at each step, as a real arm's driver does.
        realtime: Every process of the run asks the kernel for the ``SCHED_FIFO``
            priority of its role (:data:`REALTIME_ROLES`), so that a tick is never
            queued behind ordinary work, and paces without spinning.
    """

    command: float
    first: float
    state: float
    lockstep: bool = True
    realtime: bool = False


TIMINGS: dict[str, Waits] = {
    "agreement": Waits(command=2.0, first=3.0, state=1.5),
    "real-time": Waits(command=0.0, first=0.0, state=0.0, lockstep=False, realtime=True),
}
"""The deployment's timing choices (:attr:`toolkit.deploy.plan.DeployedRun.timing`).

``"agreement"`` (the default) runs the simulated plant in lockstep and waits long
enough that a loaded machine still runs each tick on its own state and commands: the
deployment then follows its traced twin to round-off, and an overloaded one runs late
as a whole. ``"real-time"`` keeps the deadlines instead, as a lab's loop would: the
plant steps freely at its own rate and applies each command from the first step after
it arrives, a follower samples the newest state it holds at its release (one control
period old or more: the plant publishes at the ticks), and the processes run at
real-time priority where the system allows it. Its trajectory departs from the traced
twin's by those delays."""

DEFAULT_TIMING = "agreement"
"""The timing a deployment takes unless told otherwise."""

REALTIME_TIMING = "real-time"
"""The timing that keeps the deadlines (what ``elteam bench --deploy`` measures unless told
otherwise)."""
