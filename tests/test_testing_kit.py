"""The test kit for users' companion code (flycam_sitl.testing): its pytest plugin (entry point, lazy imports), the
fleet, the mock ground station (named timeouts), the Zenoh router and agent/target fixtures, and the worked example."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import PATIENCE
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client.flavour import ModeKind
from flycam_sitl.testing import CommandRefused, GroundStation, SitlFleet, WaitTimeout, fleet_ports, sysid
from flycam_sitl.testing.fleet import autopilot_option

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "pymavlink", "zenoh", "numba", "scipy", "flycam_sitl.apps", "flycam_sitl.testing.gcs")


def _site_with_entry_point(tmp_path: Path) -> dict[str, str]:
    """An environment whose sys.path holds a distribution declaring pyproject.toml's pytest11 entry points, as
    ``pip install flycam-sitl`` would (the editable install of the machine may predate them)."""
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["pytest11"]
    dist = tmp_path / "site" / "flycam_sitl_kit_probe-0.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: flycam-sitl-kit-probe\nVersion: 0.0\n")
    (dist / "entry_points.txt").write_text("[pytest11]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(tmp_path / "site")])
    return env


def _pytest(args: list[str], cwd: Path, env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)  # fmt: skip


# ---------------------------------------------------------------------------------------------- the plugin itself
def test_importing_the_plugin_imports_nothing_heavy() -> None:
    code = f"import sys, flycam_sitl.testing.plugin; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_entry_point_registers_fixtures_without_conftest_and_costs_nothing_unused(tmp_path: Path) -> None:
    env = _site_with_entry_point(tmp_path)
    work = tmp_path / "user"
    work.mkdir()
    (work / "test_plain.py").write_text(
        "import sys\n"
        f"def test_plain():\n    assert [m for m in {HEAVY!r} if m in sys.modules] == []\n"
    )
    (work / "test_uses.py").write_text(
        "def test_uses(sitl, gcs, agent, target):\n    assert all(map(callable, (sitl, gcs, agent, target)))\n")
    # fixtures from the entry point alone; the plain test (run first) saw nothing heavy imported; -p on top of the
    # entry point is a no-op (not a second registration)
    run = _pytest(["-q", "-p", "flycam_sitl.testing.plugin", "test_plain.py", "test_uses.py"], work, env)
    assert run.returncode == 0 and "2 passed" in run.stdout, run.stdout + run.stderr
    # without the entry point the fixtures are unknown: it really is the entry point that provides them
    bare = dict(env, PYTHONPATH=str(ROOT))
    run = _pytest(["-q", "test_uses.py"], work, bare)
    installed = subprocess.run([sys.executable, "-c", "from importlib.metadata import entry_points as e; "
                                "print(any(p.value == 'flycam_sitl.testing.plugin' for p in e(group='pytest11')))"],
                               capture_output=True, text=True, env=bare, check=True).stdout.strip() == "True"
    assert (run.returncode == 0) == installed, run.stdout[-2000:]


# ---------------------------------------------------------------------------------------------- units
def test_addressing_and_options() -> None:
    assert [sysid(i) for i in range(3)] == [1, 2, 3]
    with pytest.raises(IndexError):
        sysid(-1)
    p = fleet_ports(4)
    ports = [f(i) for f in (p.api_port, p.api_local_port, p.gcs_local_port, p.gcs_port_of) for i in range(4)]
    assert len(set(ports)) == 13 and p.cli_args()[0] == f"--base-port={p.base_port}"  # the GCS port is shared
    # the fleet's rule (docs/mavlink.md "Addresses"): PX4's layout per ten vehicles, a MAVLink network per 250
    assert (sysid(249), sysid(250), sysid(259), sysid(0, sysid_base=7)) == (250, 1, 10, 7)
    assert (p.api_port(12) - p.base_port, p.gcs_port_of(249), p.gcs_port_of(250)) == (102, p.gcs_port, p.gcs_port + 1)
    assert autopilot_option("px4") == [] and autopilot_option(["PX4", "px4"]) == []
    assert autopilot_option("ardupilot") == ["--autopilot", "ardupilot"]
    assert autopilot_option(["px4", "ardupilot"]) == ["--autopilot", "px4,ardupilot"]
    with pytest.raises(ValueError, match="autopilot"):
        autopilot_option(" , ")
    with pytest.raises(TypeError, match="base_port.*airframe"):
        SitlFleet(1, base_port=14540)  # the kit picks the ports; the message lists what may be given
    with pytest.raises(TypeError, match="colour"):
        SitlFleet(1, colour="red")
    with pytest.raises(ValueError, match="at least one vehicle"):
        SitlFleet(0)
    with pytest.raises(ValueError, match="speed"):
        SitlFleet(1, speed=-1.0)
    fleet = SitlFleet(2)
    assert (fleet.api_port(1), fleet.api_local_port(1), fleet.sysid(1)) == (
        fleet.ports.api_port(1), fleet.ports.api_local_port(1), 2)
    with pytest.raises(IndexError, match="0..1"):
        fleet.api_port(2)
    with pytest.raises(RuntimeError, match="not started"):
        fleet.truth()


def test_ground_station_heartbeat_says_gcs_and_survives_garbage() -> None:
    """A fake vehicle on a socket: the station answers its first HEARTBEAT with a MAV_TYPE_GCS heartbeat (PX4 sends
    STATUSTEXT only to those) and asks for position at 10 Hz; garbage datagrams are counted, not fatal."""
    port = fleet_ports(1).gcs_port
    with GroundStation(port) as station, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as veh:
        veh.bind(("127.0.0.1", 0))
        veh.settimeout(2.0)
        mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
        veh.sendto(b"\xfd\x09garbage" + os.urandom(40), ("127.0.0.1", port))
        hb = mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_PX4, 1, 4 << 16 | 3 << 24, 3, 3)
        veh.sendto(hb.pack(mav), ("127.0.0.1", port))
        seen: list = []
        deadline = time.monotonic() + PATIENCE * 3.0
        while time.monotonic() < deadline and not {"HEARTBEAT", "COMMAND_LONG"} <= {m.get_type() for m in seen}:
            seen += mavlink.MAVLink(None).parse_buffer(veh.recvfrom(2048)[0]) or []
        beats = [m for m in seen if m.get_type() == "HEARTBEAT"]
        assert beats and beats[0].type == mavlink.MAV_TYPE_GCS and beats[0].autopilot == mavlink.MAV_AUTOPILOT_INVALID
        asks = [m for m in seen if m.get_type() == "COMMAND_LONG"]
        assert asks[0].command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and asks[0].param2 == pytest.approx(1e5)
        assert station.sysids() == [7] and station.mode(7) == "HOLD" and not station.armed(7)
        assert station.bad_datagrams >= 1 and station.count(7, "HEARTBEAT") == 1
        with pytest.raises(WaitTimeout) as exc:
            station.wait_altitude(7, 5.0, timeout=0.2)
        assert isinstance(exc.value, TimeoutError)
        assert "vehicle 7 at altitude 5 +- 0.5 m" in str(exc.value) and "mode HOLD, disarmed" in str(exc.value)
        assert "no position yet" in str(exc.value)


# ---------------------------------------------------------------------------------------------- with a real fleet
@pytest.mark.timeout(300)  # a first run compiles the kernels
def test_sitl_and_gcs_fixtures_fly_a_vehicle(sitl, gcs) -> None:
    fleet = sitl(vehicles=2, speed=3.0)
    station = gcs(fleet)
    line = next(x for x in fleet.lines if x.startswith("vehicle 1:"))  # "vehicle 1: sysid 2 ... api A -> B ..."
    assert f"-> 127.0.0.1:{fleet.api_port(1)}" in line and f"-> 127.0.0.1:{fleet.gcs_port_of(1)}" in line
    assert line.split()[3] == str(fleet.sysid(1)) and f"127.0.0.1:{fleet.api_local_port(1)} ->" in line
    s1, s2 = fleet.sysid(0), fleet.sysid(1)
    assert station.wait_heartbeat(s2).autopilot == mavlink.MAV_AUTOPILOT_PX4
    station.wait_heartbeat(s1)
    # parameters: REAL32 and (bytewise) INT32, refused values
    assert station.get_param(s1, "MIS_TAKEOFF_ALT") == pytest.approx(2.5)
    assert station.get_param(s1, "SYS_AUTOSTART") == 4001.0
    assert station.set_param(s1, "FC_SP_PROPAGATE", 0) == 0.0 and station.get_param(s1, "FC_SP_PROPAGATE") == 0.0
    with pytest.raises(CommandRefused, match="kept MIS_TAKEOFF_ALT = 2.5 instead of 5000"):
        station.set_param(s1, "MIS_TAKEOFF_ALT", 5000.0)
    with pytest.raises(WaitTimeout, match="PARAM_VALUE NO_SUCH_PARAM from vehicle 1"):
        station.get_param(s1, "NO_SUCH_PARAM", timeout=1.0)
    assert station.command(s1, 31999) == mavlink.MAV_RESULT_UNSUPPORTED
    # a flight: arm, take off to 4 m, land, disarmed; truth agrees with what the GCS hears
    station.arm(s1)
    station.wait_armed(s1)
    station.takeoff(s1, 4.0)
    assert station.get_param(s1, "MIS_TAKEOFF_ALT") == pytest.approx(4.0)
    station.wait_mode(s1, ModeKind.HOLD, timeout=40)  # PX4 holds after take-off
    alt = station.wait_altitude(s1, 4.0, timeout=10, tolerance=0.2)
    truth = fleet.truth()
    assert truth.shape == (2, 3) and -truth[0, 2] == pytest.approx(alt, abs=0.3) and truth[1, 2] == 0.0
    assert station.altitude(s2) == pytest.approx(0.0, abs=0.05) and math.isfinite(station.position(s1)[0])
    with pytest.raises(WaitTimeout) as exc:
        station.wait_mode(s2, "OFFBOARD", timeout=0.5)
    msg = str(exc.value)
    assert "waiting for vehicle 2 in mode OFFBOARD" in msg and "last seen: vehicle 2: mode HOLD, disarmed" in msg
    station.land(s1)
    station.wait_mode(s1, "land")
    station.wait_disarmed(s1, timeout=60)
    end = fleet.snapshot()
    assert end.landed.all() and end.t > 0 and np.allclose(end.position[:, :2], end.spawn[:, :2], atol=1.0)
    texts = station.statustexts(s1)
    assert "Takeoff to 4.0 m" in texts and any("isarmed" in t for t in texts)
    with pytest.raises(CommandRefused, match=r"kept MIS_TAKEOFF_ALT = 2.5 instead of 1e\+06.*outside"):
        station.takeoff(s2, 1e6)  # beyond the parameter's range: refused with the vehicle's reason, not a timeout
    with pytest.raises(CommandRefused, match="vehicle 2 refused mode 99: MAV_RESULT_"):
        station.require(s2, mavlink.MAV_CMD_DO_SET_MODE, 1, 99, 0, what="mode 99")
    assert fleet.stop() == 0 and not fleet.running()


@pytest.mark.timeout(300)
def test_the_obvious_test_passes(sitl, gcs) -> None:
    """docs/testing.md's first example, as a newcomer writes it: a fleet, a ground station, a parameter, arm at once.
    PX4 refuses arming in its first second ("Resolve system health failures first", TEMPORARILY_REJECTED): the
    kit's arm waits until the vehicle is armable instead of failing the test."""
    fleet = sitl(vehicles=2)
    g = gcs(fleet)
    s = fleet.sysid(1)
    g.wait_heartbeat(s)
    assert g.set_param(s, "MIS_TAKEOFF_ALT", 3.0) == 3.0 and g.get_param(s, "MIS_TAKEOFF_ALT") == pytest.approx(3.0)
    g.arm(s)
    g.wait_armed(s)
    ready = g.wait_ready(fleet.sysid(0), timeout=30)
    assert ready.missing() == [] and ready.home_position_ok and ready.armable
    g.disarm(s)
    g.wait_disarmed(s, timeout=10)


@pytest.mark.timeout(300)
def test_arm_retries_not_ready_and_raises_refusals_for_good(sitl, gcs) -> None:
    """Before its preflight checks pass (1 s here; set long with a slow fleet) PX4 says not armable in SYS_STATUS and
    refuses with TEMPORARILY_REJECTED: arm retries until its timeout and then says so, with the vehicle's text
    (a refusal for good raises at once: test_ardupilot_fleet_with_the_kit)."""
    fleet = sitl(vehicles=1, speed=0.1)  # 1 s of preflight checks = 10 s of wall time
    g = gcs(fleet)
    s = fleet.sysid(0)
    g.wait_heartbeat(s)
    g.wait(s, lambda v: v.sensors, "SYS_STATUS", timeout=10)
    assert not g.health(s).armable and "armable" in g.health(s).missing()
    with pytest.raises(CommandRefused, match=r"refused arm for 1 s: MAV_RESULT_TEMPORARILY_REJECTED.*"
                                             r"Resolve system health failures first"):  # fmt: skip
        g.arm(s, timeout=1.0)
    with pytest.raises(WaitTimeout, match=r"vehicle 1 ready \(still missing: .*armable"):
        g.wait_ready(s, timeout=1.0)
    assert g.wait_ready(s, timeout=60).armable
    g.arm(s, timeout=5)
    g.wait_armed(s)
    g.takeoff(s, 2.0)  # the same retries; accepted at once here
    g.wait(s, lambda v: v.altitude > 0.5 or None, "climbing", timeout=120)


def test_ardupilot_modes_until_the_client_has_its_flavour() -> None:
    from flycam_sitl.adapters.mavlink.client.flavour import NoModeTable
    from flycam_sitl.testing.gcs_state import ArduCopterModes, VehicleView

    acm = ArduCopterModes()
    assert [acm.mode_name(m) for m in (0, 4, 5, 9, 17)] == ["STABILIZE", "GUIDED", "LOITER", "LAND", "BRAKE"]
    assert acm.kind(4) is ModeKind.OFFBOARD and acm.kind(0) is ModeKind.OTHER
    assert acm.set_mode_params(ModeKind.OFFBOARD) == (4.0, 0.0) and acm.takeoff_command(7.5)[6] == 7.5
    with pytest.raises(NoModeTable, match="finite"):
        acm.takeoff_command(math.nan)  # NaN altitudes crash real ArduCopter: never sent
    v = VehicleView(1, ("127.0.0.1", 1))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 89, 4, 3, 3)
    v.update(mav.parse_buffer(hb.pack(mav))[0])
    assert v.mode_name() == "GUIDED" and v.in_mode(ModeKind.OFFBOARD) and v.in_mode("guided") and not v.armed
    assert not v.bytewise_params and v.encode_param(3, mavlink.MAV_PARAM_TYPE_INT32) == 3.0  # C-cast


@pytest.mark.timeout(300)
def test_ardupilot_fleet_with_the_kit(sitl, gcs) -> None:
    from flycam_sitl.apps.sitl.personality import PERSONALITIES

    if "ardupilot" not in PERSONALITIES:
        pytest.skip("this SITL has no ArduCopter personality yet")
    fleet = sitl(vehicles=1, speed=3.0, autopilot="ardupilot")
    station = gcs(fleet)
    s = fleet.sysid(0)
    assert station.wait_heartbeat(s).autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert station.get_param(s, "RTL_ALT") == 1500.0  # answered: the station asked for the data streams
    station.set_param(s, "SIM_ARM_DELAY", 30.0)  # 10 s of wall time of PreArm refusals (real ArduCopter: ~40 s)
    station.wait(s, lambda v: v.sensors, "SYS_STATUS", timeout=10)
    assert not station.health(s).armable  # SYS_STATUS PREARM_CHECK unhealthy until its EKF is ready
    station.set_mode(s, ModeKind.LAND)
    with pytest.raises(CommandRefused, match=r"vehicle 1 refused arm: MAV_RESULT_FAILED.*Arm: Mode not armable"):
        station.arm(s, timeout=60)  # FAILED with PreArm texts while not armable: retried; then refused for good
    texts = station.statustexts(s)
    assert any(t.startswith("PreArm:") for t in texts) and texts.count("Arm: Mode not armable") == 1
    assert station.health(s).armable and station.wait_ready(s, timeout=10).home_position_ok
    station.set_mode(s, ModeKind.OFFBOARD)
    station.wait_mode(s, "GUIDED")
    station.arm(s)
    station.takeoff(s, 5.0)
    assert station.wait_altitude(s, 5.0, timeout=60, tolerance=0.3) == pytest.approx(-fleet.truth()[0, 2], abs=0.3)
    station.land(s)
    station.wait_mode(s, ModeKind.LAND)
    station.wait_disarmed(s, timeout=90)
    assert any(t.startswith("PreArm:") for t in station.statustexts(s))


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_router_agent_and_target_fixtures_fly_one_camera(sitl, gcs, zenoh_router, agent, target) -> None:
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable

    assert zenoh_router.endpoint.startswith("tcp/127.0.0.1:") and zenoh_router.running()
    assert "127.0.0.1" in zenoh_router.client_config_file.read_text()
    session.load_config_file(zenoh_router.client_config_file)  # a valid zenoh config
    mission = ROOT / "mission" / "fc6_straight.toml"
    fleet = sitl(vehicles=1, speed=2.0)
    station = gcs(fleet)
    cam = agent(fleet, 0, mission, fleet_name="kit")
    tgt = target(fleet, mission, wait_agents=1, fleet_name="kit")
    with zenoh_router.session() as z:
        table = NeighbourTable(own_id=-1, stale_after_s=0.5)
        with table.attached(z, "kit"):
            station.wait_mode(fleet.sysid(0), ModeKind.OFFBOARD, timeout=120)
            deadline = time.monotonic() + PATIENCE * 10
            while table.present_ids() != [0] and time.monotonic() < deadline:
                time.sleep(0.05)
            assert table.present_ids() == [0], cam.tail()
    cam.wait_output("take-off complete", timeout=5)
    assert tgt.running() and cam.running()
    cam.signal(signal.SIGKILL)  # the camera dies: its vehicle fails safe out of OFFBOARD (PX4 default: RTL)
    station.wait_mode(fleet.sysid(0), ModeKind.RTL, timeout=10)
    assert station.armed(fleet.sysid(0))
    with pytest.raises(WaitTimeout, match="agent 0 to print 'never printed'.*exited with code -9"):
        cam.wait_output("never printed", timeout=5)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_worked_example_passes_through_the_entry_point(tmp_path: Path) -> None:
    """examples/square, run as a user runs it: plain pytest, fixtures from the entry point, no conftest (the
    timeouts bound a hang: about 20 s quiet, minutes on a loaded machine)."""
    run = _pytest(["-q", "examples/square"], ROOT, _site_with_entry_point(tmp_path), timeout=840)
    assert run.returncode == 0 and "1 passed" in run.stdout, run.stdout[-3000:] + run.stderr[-2000:]
