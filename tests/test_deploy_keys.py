"""toolkit.deploy.keys: one key per stream under elteam/<run_id>/, names checked, keys parsed."""

from __future__ import annotations

import pytest

from toolkit.deploy.keys import STREAMS, Keys, check_chunk, new_run_id
from toolkit.errors import DeployError

RUN = "0123456789abcdef0123456789abcdef"


def test_every_stream_has_its_documented_key():
    k = Keys(RUN)
    root = f"elteam/{RUN}"
    assert k.observer("f1", "f2") == f"{root}/obs/f1/f2"
    assert k.leader("f3") == f"{root}/leader/f3"
    assert k.state("f1") == f"{root}/state/f1"
    assert k.command("f1") == f"{root}/cmd/f1"
    assert k.telemetry("f1") == f"{root}/tele/f1"
    assert k.link_log("leader") == f"{root}/links/leader"
    assert k.control("ready/follower:f1") == f"{root}/ctl/ready/follower:f1"
    assert k.control("start") == f"{root}/ctl/start"
    assert k.everything() == f"{root}/**"
    assert k.run == bytes.fromhex(RUN) and k.root == root
    assert k.observer(0, 1) == f"{root}/obs/0/1"


def test_a_key_is_parsed_back_into_its_chunks():
    k = Keys(RUN)
    assert k.parse(k.observer("f1", "f2")) == ("obs", "f1", "f2")
    assert k.parse(k.control("done/plant")) == ("ctl", "done", "plant")
    assert k.parse(Keys("f" * 32).state("f1")) is None
    assert k.parse(f"elteam/{RUN}/nope/f1") is None
    assert k.parse(f"elteam/{RUN}/obs//f2") is None
    assert k.parse("elteam") is None and k.parse(None) is None
    assert {k.parse(key)[0] for key in (k.state("a"), k.leader("a"), k.link_log("a"))} <= set(
        STREAMS
    )


@pytest.mark.parametrize("run", ["", "abc", RUN.upper(), "g" * 32, RUN + "0", 5, None])
def test_a_bad_run_id_is_refused(run):
    with pytest.raises(DeployError, match="32 lowercase hex"):
        Keys(run)


@pytest.mark.parametrize("name", ["", "a/b", "f*", "**", "$x", "a?", "a#", "a b", "x" * 201])
def test_a_name_that_is_no_single_chunk_is_refused(name):
    with pytest.raises(DeployError, match="key chunk"):
        Keys(RUN).state(name)
    with pytest.raises(DeployError):
        check_chunk(name)


def test_control_refuses_empty_chunks():
    with pytest.raises(DeployError):
        Keys(RUN).control("ready//plant")


def test_new_run_ids_are_valid_and_fresh():
    a, b = new_run_id(), new_run_id()
    assert a != b and Keys(a).run_id == a and len(a) == 32
