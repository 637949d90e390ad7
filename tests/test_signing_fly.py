"""MAVLink 2 signing end to end (issue 11, section 2): on a signed fleet a pymavlink client with the key commands
a vehicle, one without (pymavlink or native MAVSDK) gets no answer, and the fleet counts the frames it refused.
``fly --signing-key FILE`` signing every link and still reaching the formation is tests/test_fly_variants.py's."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest
from proc_helpers import cli_in_process
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.mission_run.outputs import rejected_frames
from flycam_sitl.testing.gcs import GroundStation
from flycam_sitl.testing.waiting import WaitTimeout, wait_until

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
KEY_TEXT = "flycam signing test passphrase"
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def _key(tmp_path: Path) -> tuple[Path, bytes]:
    from flycam_sitl.adapters.mavlink.signing import load_key

    path = tmp_path / "key.txt"
    path.write_text(KEY_TEXT + "\n")
    return path, load_key(path)


def test_the_refused_frames_total_is_read_from_the_fleet_log(tmp_path: Path) -> None:
    log = tmp_path / "sitl.log"
    line = "flycam_sitl.sitl WARNING vehicle {}: rejected {} frames with a missing or wrong signature (total {})\n"
    log.write_text(line.format(1, 3, 3) + "noise\n" + line.format(1, 2, 5) + line.format(12, 1, 1))
    assert rejected_frames(log) == 6 and rejected_frames(tmp_path / "none.log") == 0


def test_a_bad_key_file_is_a_usage_error(tmp_path: Path) -> None:
    (tmp_path / "empty").write_text("  \n")
    for args in (["--signing-key", str(tmp_path / "missing")], ["--signing-key", str(tmp_path / "empty")]):
        proc = cli_in_process("fly", str(MISSION), "--out", str(tmp_path / "out"), *args)
        assert proc.returncode == 2, proc.stderr
        assert "signing key" in proc.stderr and "Traceback" not in proc.stderr
    for cmd in (["agent", "--id", "0", "--mavlink", "udpin:127.0.0.1:9", "--mission", str(MISSION)],
                ["target", "--mission", str(MISSION)]):  # fmt: skip
        proc = cli_in_process(*cmd, "--signing-key", str(tmp_path / "missing"))
        assert proc.returncode == 2 and "cannot read signing key" in proc.stderr, proc.stderr


def test_signed_fleet_obeys_the_key_and_refuses_unsigned_commands(sitl: Any, gcs: Any, tmp_path: Path) -> None:
    _path, key = _key(tmp_path)
    fleet = sitl(vehicles=1, speed=2.0, signing_key=key)
    sysid = fleet.sysid(0)
    with GroundStation(fleet.api_port(0), sysid=254) as plain:  # no key, on the vehicle's API link
        plain.wait_heartbeat(sysid, 10.0)  # the vehicle's signed frames are readable without the key ...
        with pytest.raises(WaitTimeout):
            plain.command(sysid, ARM, 1.0, timeout=2.0)  # ... but its unsigned COMMAND_LONG gets no answer
        assert not plain.armed(sysid)
        sent = plain.count(sysid, "HEARTBEAT")
    assert sent > 0
    counted = wait_until(lambda: rejected_frames(fleet.log) or None, 10.0, "the fleet's count of refused frames", str)
    assert counted >= 4  # the command and its resends, plus the client's heartbeats
    signed = gcs(fleet, signing_key=key)
    signed.wait_heartbeat(sysid, 10.0)
    wait_until(lambda: signed.command(sysid, ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED or None, 20.0,
               "ARM accepted (PX4 refuses it for a few s after boot)", lambda: str(signed.statustexts(sysid)))
    signed.wait_armed(sysid, 5.0)


MAVSDK_CLIENT = textwrap.dedent("""
    import json, sys, time
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{sys.argv[1]}")
    s = m.first_autopilot(10.0)
    out = {"found": s is not None}
    if s is not None:
        try:
            Action(s).arm()
            out["arm"] = "ok"
        except Exception as exc:
            out["arm"] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(out), flush=True)
""")


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_native_mavsdk_without_the_key_gets_no_answer(sitl: Any, gcs: Any, tmp_path: Path) -> None:
    pytest.importorskip("mavsdk")
    _path, key = _key(tmp_path)
    fleet = sitl(vehicles=1, speed=1.0, signing_key=key)
    script = tmp_path / "client.py"
    script.write_text(MAVSDK_CLIENT)
    proc = subprocess.run([sys.executable, str(script), str(fleet.api_port(0))], capture_output=True, text=True,
                          timeout=90)  # fmt: skip
    lines = [x for x in proc.stdout.splitlines() if x.startswith("{")]
    assert lines, proc.stdout[-1000:] + proc.stderr[-1000:]
    r = json.loads(lines[-1])
    # it reads the vehicle's signed telemetry (MAVLink signs, it does not encrypt), but its arm gets no answer at all
    assert r["found"] and "TIMEOUT" in r["arm"], r
    assert wait_until(lambda: rejected_frames(fleet.log) or None, 10.0, "refused frames counted", str) > 0
    signed = gcs(fleet, signing_key=key)
    signed.wait_heartbeat(fleet.sysid(0), 10.0)
    assert not signed.armed(fleet.sysid(0))
