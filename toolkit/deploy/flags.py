"""The command-line flags every agent shares: the roles, the transport, the run.

:mod:`toolkit.deploy.agent` (one agent process) and ``elteam deploy`` (the launcher
and ``--role``) take the same flags from here. This module imports only
:mod:`argparse` and the timing table (:mod:`toolkit.deploy.timing`), so building the
``elteam`` parser loads no law, no plant and no Zenoh: ``elteam --help`` and a
refused input answer at once.
"""

from __future__ import annotations

import argparse

from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS

__all__ = ["ROLES", "run_flags", "transport_flags"]

ROLES = ("follower:NAME", "leader", "plant", "recorder", "hub")
"""The roles an agent process takes."""


def transport_flags(parser: argparse.ArgumentParser) -> None:
    """Add the transport flags (shared with ``elteam deploy --role``)."""
    g = parser.add_argument_group("transport")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="listen on ENDPOINT (tcp/HOST:PORT or tls/HOST:PORT; repeatable); "
                   "default tcp/127.0.0.1:0")  # fmt: skip
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="connect to ENDPOINT (repeatable)")  # fmt: skip
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file")
    g.add_argument("--auth-file", metavar="FILE",
                   help="user:password file (mode 0600) every agent of the run shares")  # fmt: skip
    g.add_argument("--mode", choices=("client", "peer", "router"),
                   help="Zenoh session mode (default: router for the hub, client for "
                   "an agent that only connects, else peer)")  # fmt: skip
    g.add_argument("--listen-any", action="store_true",
                   help="allow listening on a non-loopback address")  # fmt: skip
    g.add_argument("--tls-ca", metavar="FILE", help="root CA certificate (mutual TLS)")
    g.add_argument("--tls-cert", metavar="FILE", help="this agent's certificate")
    g.add_argument("--tls-key", metavar="FILE", help="this agent's private key")


def run_flags(parser: argparse.ArgumentParser) -> None:
    """Add the flags of the scenario as deployed (:class:`~toolkit.deploy.plan.DeployedRun`)."""
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's)")
    parser.add_argument("--law", help="the law to deploy (default controller.law)")
    parser.add_argument("--compensate", metavar="JSON",
                        help='observer compensation: false, true or "age"')  # fmt: skip
    parser.add_argument("--rate", type=float, help="control rate [Hz] (default 200)")
    parser.add_argument("--horizon", type=float, help="run length [s]")
    parser.add_argument("--timing", choices=tuple(TIMINGS), default=DEFAULT_TIMING,
                        help="how the agents keep time: agreement (lockstep, with the "
                        "traced twin) or real-time (no waits, SCHED_FIFO)")  # fmt: skip
