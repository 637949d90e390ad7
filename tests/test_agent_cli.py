"""Bad command lines and files: one-line errors naming the problem, exit code 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from proc_helpers import cli_in_process as _run

ROOT = Path(__file__).resolve().parents[1]
MISSION = str(ROOT / "mission" / "fc6_straight.toml")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["agent", "--id", "x", "--mavlink", "udpin:127.0.0.1:1", "--mission", MISSION], "--id"),
        (["agent", "--id", "6", "--mavlink", "udpin:127.0.0.1:1", "--mission", MISSION], "cameras 0..5"),
        (["agent", "--id", "0", "--mavlink", "u", "--mission", "nope.toml"], "nope.toml"),
        (["agent", "--id", "0", "--mavlink", "u", "--mission", MISSION, "--local-origin", "1,2"], "local-origin"),
        (["agent", "--id", "0", "--mavlink", "u", "--mission", MISSION, "--zenoh", "z.ini"], "must end in"),
        (["agent", "--id", "0", "--mavlink", "u", "--mission", MISSION, "--fleet", "a/b"], "fleet name"),
        (["target", "--mission", MISSION, "--rate", "10"], "25..1000"),
        (["target", "--mission", MISSION, "--clock", "gps"], "mavlink:URL"),
        (["fly", MISSION, "--speed", "0"], "0.05..20"),
        (["fly", MISSION, "--agent-hosts", "-1"], "0..1000"),
        (["fly", "missing.toml"], "missing.toml"),
    ],
)
def test_bad_arguments(argv: list[str], needle: str) -> None:
    r = _run(*argv)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_bad_mission_field_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = Path(MISSION).read_text().replace("cameras = 6", "cameras = -1")
    bad.write_text(text.replace('"../vehicles/lee2010.toml"', repr(str(ROOT / "vehicles" / "lee2010.toml"))))
    r = _run("agent", "--id", "0", "--mavlink", "udpin:127.0.0.1:1", "--mission", str(bad))
    assert r.returncode == 2 and "bad.toml" in r.stderr and "formation.cameras" in r.stderr, r.stderr
