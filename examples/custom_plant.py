"""A custom plant node: what a real robot driver implements to join a deployed team.

The deployment's plant process talks to its robots through
:class:`toolkit.deploy.plant.PlantNode` alone: the followers' ``names`` and
joint counts (``dofs``), the ``step_time``, ``reset()``, ``advance(tau, dt)``,
``state(name)`` and ``effort_limit(name)``. :class:`toolkit.deploy.plant.PlantAgent`
does everything else: pacing at the step on the run clock, the newest command
of each follower, the watchdog (zero torque when a follower's commands stop),
the clip to the effort limit and the ``state/<name>`` messages.

Here the "robots" are damped double integrators, one per joint,
``m q'' = tau - c q'``, integrated exactly over each step. A real driver
replaces the body of :meth:`DampedJoints.advance` (hand the torques to the
drives; the agent paces the steps) and :meth:`DampedJoints.state` (read the
encoders); nothing else changes.

It runs in place of ``elteam deploy --role plant``: start the other agents of a
run one by one, with one run id, and this script as the plant::

    RUN=$(python -c "import uuid; print(uuid.uuid4().hex)")
    elteam deploy team.toml --role recorder --run-id $RUN --out runs/ \\
        --listen tcp/127.0.0.1:7447 &
    python examples/custom_plant.py team.toml --run-id $RUN --connect tcp/127.0.0.1:7447 &
    elteam deploy team.toml --role leader --run-id $RUN --connect tcp/127.0.0.1:7447 &
    elteam deploy team.toml --role follower:f1 --run-id $RUN --connect tcp/127.0.0.1:7447 &
    elteam deploy team.toml --role follower:f2 --run-id $RUN --connect tcp/127.0.0.1:7447

(the followers' names, joint counts, ``q0`` and the step are read from ``team.toml``;
``--follower NAME:JOINTS`` and ``--step`` give them without a scenario). It
announces ``ready/plant``, starts on the recorder's ``start`` and stops on its
``stop``. With ``--selftest`` it runs a few steps without a network
(for a quick check that the node works).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from toolkit.deploy.plant import PlantAgent, PlantNode


class DampedJoints(PlantNode):
    """Each joint a mass ``m`` [kg m^2] with viscous damping ``c`` [N m s/rad].

    Args:
        dofs: Joint count per follower, by name.
        step_time: The plant step [s].
        mass, damping: The joints' inertia and damping.
        effort: Torque limit of every joint [N m].
        q0: Initial positions per follower [rad] (default 0).
    """

    def __init__(
        self,
        dofs: dict[str, int],
        step_time: float = 1e-3,
        mass: float = 0.5,
        damping: float = 2.0,
        effort: float = 50.0,
        q0: dict[str, list[float]] | None = None,
    ) -> None:
        self.names = tuple(dofs)
        self.dofs = tuple(int(p) for p in dofs.values())
        self.step_time = float(step_time)
        self.mass, self.damping, self.effort = float(mass), float(damping), float(effort)
        q0 = q0 or {}
        self.q0 = {n: np.array(q0.get(n, np.zeros(p)), dtype=float) for n, p in dofs.items()}
        self.reset()

    def effort_limit(self, name: str) -> np.ndarray:
        """The drives' torque limits of follower ``name``."""
        return np.full(self.dofs[self.index(name)], self.effort)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """Every joint at rest at its initial position."""
        self.q = {n: self.q0[n].copy() for n in self.names}
        self.qd = {n: np.zeros(p) for n, p in zip(self.names, self.dofs, strict=True)}
        self.tau = {n: np.zeros(p) for n, p in zip(self.names, self.dofs, strict=True)}
        return np.concatenate(list(self.q.values())), np.concatenate(list(self.qd.values()))

    def advance(self, tau, dt: float) -> None:
        """Hold ``tau`` for ``dt`` seconds: the exact solution of ``m q'' = tau - c q'``.

        A real driver hands ``tau`` to its drives here (the agent paces the steps).
        """
        a = self.damping / self.mass
        decay = math.exp(-a * dt)
        for n in self.names:
            u = np.asarray(tau.get(n, np.zeros_like(self.q[n])), dtype=float)
            v_inf = u / self.damping  # the terminal velocity under u
            v0 = self.qd[n]
            self.q[n] = self.q[n] + v_inf * dt + (v0 - v_inf) * (1.0 - decay) / a
            self.qd[n] = v_inf + (v0 - v_inf) * decay
            self.tau[n] = u

    def state(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, tau_applied)`` of follower ``name``; a real driver reads its encoders."""
        return self.q[name].copy(), self.qd[name].copy(), self.tau[name].copy()


def node_of(args) -> DampedJoints:
    """The node for the command line: the scenario's followers (names, joints, ``q0``,
    ``sim.step``), or the ``--follower NAME:JOINTS`` given."""
    if args.scenario:
        from toolkit.scenario import load_scenario  # scenario parsing only, no plant code

        sc = load_scenario(args.scenario)
        dofs = {f.name: len(f.q0) for f in sc.followers}
        return DampedJoints(dofs, sc.sim.step, q0={f.name: list(f.q0) for f in sc.followers})
    pairs = [(n, int(p or 2)) for n, _, p in (f.partition(":") for f in args.follower)]
    return DampedJoints(dict(pairs or [("f1", 2), ("f2", 2)]), args.step)


def main(argv: list[str] | None = None) -> None:
    """Run the node as the plant agent (or a network-free self-test)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", help="the run's scenario (followers, q0, step)")
    ap.add_argument("--run-id", help="the run (32 hex characters, the recorder's)")
    ap.add_argument("--connect", action="append", default=[], help="a Zenoh endpoint")
    ap.add_argument("--follower", action="append", default=[], metavar="NAME:JOINTS",
                    help="a follower and its joint count (without a scenario)")  # fmt: skip
    ap.add_argument("--step", type=float, default=1e-3, help="plant step [s] (without one)")
    ap.add_argument("--selftest", action="store_true", help="step it without a network")
    args = ap.parse_args(argv)
    node = node_of(args)
    if args.selftest:
        node.reset()
        ones = {n: np.ones(p) for n, p in zip(node.names, node.dofs, strict=True)}
        for _ in range(round(1.0 / node.step_time)):
            node.advance(ones, node.step_time)
        q, qd, _ = node.state(node.names[0])
        print(f"after 1 s under 1 N m: q = {q.round(4).tolist()}, q' = {qd.round(4).tolist()}")
        return
    if not args.run_id:
        ap.error("--run-id is required (or --selftest)")
    from toolkit.deploy.session import Transport

    agent = PlantAgent(node, args.run_id, transport=Transport(connect=tuple(args.connect)))
    agent.run()
    print(f"plant done after {agent.k} steps; watchdog events: {len(agent.events)}")


if __name__ == "__main__":
    main()
