"""toolkit.deploy.agent: the flags of every deployed process, and its errors."""

from __future__ import annotations

import pytest

from toolkit.deploy.agent import main, make_parser, steps_per_tick, transport_of
from toolkit.deploy.plan import DeployedRun, deploy_scenario
from toolkit.errors import DeployError


def _args(*extra):
    return make_parser().parse_args(["plant", "--run-id", "0" * 32, *extra])


def test_transport_flags_make_a_loopback_transport():
    t = transport_of(_args("--connect", "tcp/127.0.0.1:7447"), "plant")
    assert t.connect == ("tcp/127.0.0.1:7447",) and t.listen == ()
    assert t.mode == "client" and not t.allow_remote  # through the run's router only
    hub = transport_of(_args("--listen", "tcp/127.0.0.1:7447"), "hub")
    assert hub.mode == "router" and hub.listen == ("tcp/127.0.0.1:7447",)
    recorder = transport_of(_args("--connect", "tcp/127.0.0.1:7447"), "recorder")
    assert recorder.mode == "client"  # the coordinator, not the hub
    both = transport_of(
        _args("--listen", "tcp/127.0.0.1:0", "--connect", "tcp/127.0.0.1:7"), "leader"
    )
    assert both.mode == "peer"


def test_tls_needs_all_three_files():
    with pytest.raises(DeployError, match="--tls-ca, --tls-cert and --tls-key"):
        transport_of(_args("--tls-ca", "ca.pem"))


def test_remote_listening_needs_the_flag():
    with pytest.raises(DeployError, match="--listen-any"):
        transport_of(_args("--listen", "tcp/10.1.2.3:7447"))


def test_a_bad_compensation_is_refused():
    from toolkit.deploy.agent import run_of

    with pytest.raises(DeployError, match="false, true or"):
        run_of(_args("--compensate", "agee"))


def test_unknown_role_and_missing_plan_exit_2(capsys):
    assert main(["pilot", "--run-id", "0" * 32]) == 2
    assert "unknown role 'pilot'" in capsys.readouterr().err
    assert main(["follower:f1", "--run-id", "0" * 32]) == 2
    assert "--plan FILE" in capsys.readouterr().err


def test_the_plant_publishes_at_every_control_tick():
    assert steps_per_tick(deploy_scenario(DeployedRun())) == 5  # 1 ms steps, 200 Hz
    assert steps_per_tick(deploy_scenario(DeployedRun(rate=1000.0))) == 1


def test_a_fresh_agent_process_holds_no_plant_module():
    import subprocess
    import sys

    code = (
        "import toolkit.deploy.agent as a, toolkit.deploy.follower, toolkit.deploy.leader;"
        "print(a.plant_modules())"
    )
    out = subprocess.run(
        [sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "[]"


def test_main_gives_back_the_signal_handlers():
    import signal

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    main(["pilot", "--run-id", "0" * 32])
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
