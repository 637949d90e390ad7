"""The shared argparse types reject garbage with one wording."""

from __future__ import annotations

import argparse

import pytest

from flycam_sitl.apps import cli_types as ct


@pytest.mark.parametrize(
    ("parse", "good", "bad", "message"),
    [
        (ct.number(0.05, 20.0), ("0.05", "20", "1e1"), ("0", "21", "nan", "inf", "x"), "0.05..20"),
        (ct.number(0.0, 3600.0, lo_open=True, unit="s"), ("1e-9", "3600"), ("0", "-1", "3601"), "(0..3600] s"),
        (ct.positive(), ("1e-300",), ("0", "-0.0", "-inf"), "> 0"),
        (ct.integer(1, 1000), ("1", "1000"), ("0", "1001", "1.5", ""), "1..1000"),
        (ct.triple(), ("1,2,3", "-1.5,0,1e3"), ("1,2", "1,2,nan", "a,b,c"), "three"),
    ],
)
def test_ranges(parse, good, bad, message: str) -> None:  # type: ignore[no-untyped-def]
    for text in good:
        parse(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError) as exc:
            parse(text)
        assert repr(text) in str(exc.value)
    with pytest.raises(argparse.ArgumentTypeError, match=message.replace("(", r"\(").replace("]", r"\]")):
        parse(bad[0])


def test_no_sub_command_prints_usage_and_exits_2() -> None:
    import subprocess
    import sys

    from flycam_sitl.apps.cli import COMMANDS, build_parser

    r = subprocess.run([sys.executable, "-m", "flycam_sitl"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith("usage: flycam-sitl") and "COMMAND" in lines[0]
    assert lines[-1].startswith("flycam-sitl: error: ") and "required" in lines[-1]
    assert all(name in lines[-1] for name in COMMANDS)
    r = subprocess.run([sys.executable, "-m", "flycam_sitl", "bogus"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.startswith("usage: flycam-sitl") and "'bogus'" in r.stderr
    # every sub-command is there: a module that fails to import is an error, never a silently missing command
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert list(sub.choices) == list(COMMANDS)  # type: ignore[arg-type]


def test_every_command_prints_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    """`flycam-sitl COMMAND --help` formats every option's help (a bare % in a help string breaks argparse)."""
    from flycam_sitl.apps.cli import COMMANDS, build_parser

    for name in COMMANDS:
        with pytest.raises(SystemExit) as exc:
            build_parser().parse_args([name, "--help"])
        assert exc.value.code == 0, name
        assert capsys.readouterr().out.startswith(f"usage: flycam-sitl {name}"), name
