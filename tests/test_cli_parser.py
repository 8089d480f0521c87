"""Tests of toolkit.cli_parser: the sub-commands, their argument types and one-line errors."""

from __future__ import annotations

import argparse

import pytest

from toolkit import cli
from toolkit.cli_parser import (
    _COMMANDS,
    _nonneg_int,
    _positive_float,
    _positive_int,
    build_parser,
)

NAMES = ("run", "laws", "validate", "urdf", "replay", "compare", "sweep", "bench", "new", "deploy")


def _parser(epilog: str = "EPILOG TEXT") -> argparse.ArgumentParser:
    return build_parser({name: (lambda args, n=name: n) for name in NAMES}, epilog)


def test_commands_in_help_order() -> None:
    assert tuple(name for name, _ in _COMMANDS) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_each_command_runs_its_handler(name: str) -> None:
    argv = {
        "replay": ["replay", "r.npz"],
        "compare": ["compare", "a.npz", "b.npz"],
        "sweep": ["sweep", "s.toml"],
        "new": ["new", "--robot", "ur5"],
    }.get(name, [name])
    args = _parser().parse_args(argv)
    assert args.command == name and args.func(args) == name


def test_a_missing_handler_is_a_key_error() -> None:
    with pytest.raises(KeyError, match="bench"):
        build_parser({name: print for name in NAMES if name != "bench"}, "")


def test_epilog_and_defaults_in_help() -> None:
    p = _parser()
    assert p.format_help().rstrip().endswith("EPILOG TEXT")
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    run_help = " ".join(sub.choices["run"].format_help().split())
    assert "output folder (default: results)" in run_help
    assert "skip the matplotlib figures (default" not in run_help  # store_true: no default
    assert run_help.endswith("EPILOG TEXT")


def test_make_parser_gives_the_cli_handlers_and_exit_codes() -> None:
    args = cli.make_parser().parse_args(["validate", "--samples", "7"])
    assert args.func is cli._cmd_validate and args.samples == 7 and args.seed == 0
    assert cli.make_parser().epilog == cli._epilog()
    assert "130  interrupted" in cli._epilog()


def test_errors_are_one_line_with_a_help_pointer(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["bench", "--repeats", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == (
        "elteam bench: error: argument --repeats: must be at least 1, got 0 "
        "(see elteam bench --help)\n"
    )


def test_sweep_engines_are_exclusive(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        _parser().parse_args(["sweep", "s.toml", "--workers", "2", "--dask-local", "2"])
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("parse", "text", "value"),
    [
        (_positive_int, "3", 3),
        (_nonneg_int, "0", 0),
        (_positive_float, "0.5", 0.5),
    ],
)
def test_argument_types_accept(parse, text: str, value) -> None:
    assert parse(text) == value


@pytest.mark.parametrize(
    ("parse", "text", "message"),
    [
        (_positive_int, "x", "must be a whole number, got 'x'"),
        (_positive_int, "0", "must be at least 1, got 0"),
        (_nonneg_int, "1.5", "must be a whole number, got '1.5'"),
        (_nonneg_int, "-1", "must be 0 or more, got -1"),
        (_positive_float, "fast", "must be a number, got 'fast'"),
        (_positive_float, "0", "must be a positive number, got 0"),
        (_positive_float, "inf", "must be a positive number, got inf"),
    ],
)
def test_argument_types_refuse(parse, text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parse(text)
    assert str(info.value) == message


def test_new_graphs_are_the_generators() -> None:
    from toolkit.cli_parser import NEW_GRAPHS
    from toolkit.sim.generate import GRAPHS

    assert NEW_GRAPHS == GRAPHS
    args = _parser().parse_args(["new", "--robot", "x.urdf", "--law", "pd", "--law", "sign"])
    assert args.law == ["pd", "sign"] and args.followers == 4 and args.delay == 0.2
