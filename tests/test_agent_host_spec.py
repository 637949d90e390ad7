"""Command-line values of the multi-agent host: id lists, per-agent templates and lists, and their errors."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from proc_helpers import cli_in_process

from flycam_sitl.apps.agent import hostspec as hs

ROOT = Path(__file__).resolve().parents[1]
MISSION = str(ROOT / "mission" / "fc12_straight.toml")


def test_ids_ranges_and_lists() -> None:
    assert hs.parse_ids("3") == (3,)
    assert hs.parse_ids("0-3") == (0, 1, 2, 3)
    assert hs.parse_ids("5,0-1, 9") == (5, 0, 1, 9)
    for bad, why in [("x", "expected an id"), ("3-1", "empty"), ("1,1", "twice"), ("0-2,2", "twice"),
                     ("-1", "expected"), ("0-70000", "0..65535"), ("", "expected"), ("0-999", "at most")]:
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            hs.parse_ids(bad)


def test_templates_and_lists_expand_per_id() -> None:
    ids = (0, 1, 5)
    url = hs.per_agent("--mavlink")
    assert hs.mavlink_urls(url("udpin:127.0.0.1:{14540+i}"), ids) == [
        "udpin:127.0.0.1:14540", "udpin:127.0.0.1:14541", "udpin:127.0.0.1:14545"]
    assert hs.mavlink_urls(url("udpout:h:{i + 14580}"), (2,)) == ["udpout:h:14582"]
    assert hs.mavlink_urls(url("tcp:h:{i}"), (7,)) == ["tcp:h:7"]
    assert hs.mavlink_urls(url("a,b,c"), ids) == ["a", "b", "c"]
    assert hs.mavlink_urls(url("/dev/ttyACM0,921600"), (4,)) == ["/dev/ttyACM0,921600"]  # one agent: one URL
    with pytest.raises(ValueError, match="2 value"):
        hs.mavlink_urls(url("a,b"), ids)
    with pytest.raises(ValueError, match="1 value"):
        hs.mavlink_urls(url("udpin:127.0.0.1:14540"), ids)
    for bad in ["u{x}", "u{i}{i}", "u{2*i}", "u{i", "u}", ""]:
        with pytest.raises(argparse.ArgumentTypeError):
            url(bad)
    sid = hs.per_agent("--sysid")
    assert hs.sysids(None, ids) == [None, None, None]
    assert hs.sysids(sid("{1+i}"), ids) == [1, 2, 6]
    assert hs.sysids(sid("7"), ids) == [7, 7, 7]
    assert hs.sysids(sid("3,4,5"), ids) == [3, 4, 5]
    with pytest.raises(ValueError, match="1..255"):
        hs.sysids(sid("{255+i}"), ids)
    with pytest.raises(ValueError, match="1..255"):
        hs.sysids(sid("a,b,c"), ids)


def test_origin_triples() -> None:
    assert hs.triples("1,2,3") == ((1.0, 2.0, 3.0),)
    assert hs.triples("1,2,3;-4,5.5,0") == ((1.0, 2.0, 3.0), (-4.0, 5.5, 0.0))
    for bad in ["1,2", "1,2,3;", "1,2,nan", "a,b,c"]:
        with pytest.raises(argparse.ArgumentTypeError):
            hs.triples(bad)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--id", "0-3", "--mavlink", "udpin:127.0.0.1:1"], "1 value(s) for 4 agents"),
        (["--id", "0,0", "--mavlink", "u{i}"], "twice"),
        (["--id", "0-2", "--mavlink", "u{2*i}"], "placeholder"),
        (["--id", "10-12", "--mavlink", "u{i}"], "cameras 0..11"),
        (["--id", "0-1", "--mavlink", "u{i}", "--sysid", "{300+i}"], "1..255"),
        (["--id", "0-1", "--mavlink", "u{i}", "--local-origin", "1,2,3"], "1 triple(s) for 2 agents"),
    ],
)
def test_bad_host_arguments(argv: list[str], needle: str) -> None:
    r = cli_in_process("agent", *argv, "--mission", MISSION)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_single_agent_values_parse_as_before() -> None:
    """A stand-alone command line keeps its parsed types (int id, str URL, int sysid, one triple)."""
    from flycam_sitl.apps.cli import build_parser

    a = build_parser().parse_args(["agent", "--id", "3", "--mavlink", "udpin:127.0.0.1:14543", "--mission", MISSION,
                                   "--sysid", "4", "--local-origin=1,-2,0"])  # fmt: skip
    assert (a.id, a.mavlink, a.sysid, a.local_origin) == (3, "udpin:127.0.0.1:14543", 4, (1.0, -2.0, 0.0))
    h = build_parser().parse_args(["agent", "--id", "0-1", "--mavlink", "u{i}", "--mission", MISSION,
                                   "--sysid", "{1+i}", "--local-origin=1,2,3;4,5,6"])  # fmt: skip
    assert hs.as_ids(h.id) == (0, 1) and hs.mavlink_urls(h.mavlink, (0, 1)) == ["u0", "u1"]
    assert hs.sysids(h.sysid, (0, 1)) == [1, 2]
    assert hs.as_origins(h.local_origin, 2) == [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)]
    assert hs.as_origins(a.local_origin, 1) == [(1.0, -2.0, 0.0)] and hs.as_origins(None, 2) == [None, None]
    with pytest.raises(ValueError, match="1 triple"):
        hs.as_origins(a.local_origin, 2)


def test_takeoff_altitudes() -> None:
    assert hs.altitude_arg("3") == 3.0 and hs.altitude_arg("3,4.5") == (3.0, 4.5)
    assert hs.as_altitudes(3.0, 2) == [3.0, 3.0] and hs.as_altitudes((3.0, 4.5), 2) == [3.0, 4.5]
    assert hs.as_altitudes(None, 2) == [None, None]
    with pytest.raises(ValueError, match="2 value"):
        hs.as_altitudes((3.0, 4.5), 3)
    for bad in ["0", "-1", "a", "3,", "nan", "1,inf"]:
        with pytest.raises(argparse.ArgumentTypeError):
            hs.altitude_arg(bad)
