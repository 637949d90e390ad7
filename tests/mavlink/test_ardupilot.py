"""`--autopilot ardupilot` against an ArduPilot-style pymavlink client (mavutil, ardupilotmega dialect, real UDP):
identity and mode numbers, streams off until asked, REQUEST_DATA_STREAM groups, C-cast parameters, pre-arm, GUIDED
takeoff / position / velocity (GUID_TIMEOUT) / LAND / auto-disarm, RTL, NaN takeoff refused."""

from __future__ import annotations

import math
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink import mavutil
from sitl_gcs import fleet_ports, wait

from flycam_sitl.apps.sitl import Fleet, FleetConfig

GUIDED, LAND, RTL, STABILIZE, AUTO = 4, 9, 6, 0, 3
POS_MASK = 0x0FF8  # position only with FORCE_SET, as many scripts send it (ArduCopter flies it)
VEL_MASK = 0x0FC7  # velocity only with FORCE_SET


class APClient:
    """A mavutil client listening like a GCS on udpin:PORT; a reader thread keeps every message it needs."""

    def __init__(self, port: int) -> None:
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
        self.lock = threading.Lock()
        self.counts: dict[tuple[int, str], int] = defaultdict(int)
        self.last: dict[tuple[int, str], Any] = {}
        self.statustext: list[str] = []
        self.acks: list[Any] = []
        self.keep: dict[str, list[Any]] = defaultdict(list)
        self.addr: dict[int, Any] = {}
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._read, daemon=True)
        self._rx.start()

    def _read(self) -> None:
        self.m.port.settimeout(0.05)
        while not self._stop.is_set():
            try:
                data, addr = self.m.port.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.m.clients.add(addr)  # what mavutil's recv does: its own sends (set_mode, ...) go to its clients
            self.m.clients_last_alive[addr] = time.time()
            for msg in self.m.mav.parse_buffer(data) or []:
                self._keep(msg, addr)

    def _keep(self, msg: Any, addr: Any) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        self.m.post_message(msg)  # mavutil's bookkeeping: flightmode, mode_mapping, target
        t, key = msg.get_type(), (msg.get_srcSystem(), msg.get_type())
        with self.lock:
            self.addr[msg.get_srcSystem()] = addr
            self.counts[key] += 1
            self.last[key] = msg
            if t == "STATUSTEXT":
                self.statustext.append(msg.text)
            elif t == "COMMAND_ACK":
                self.acks.append(msg)
            if t in ("LOCAL_POSITION_NED", "HEARTBEAT", "PARAM_VALUE"):
                self.keep[t].append(msg)

    def close(self) -> None:
        self._stop.set()
        self._rx.join(2)
        self.m.close()

    def get(self, mtype: str, sysid: int = 1) -> Any:
        with self.lock:
            return self.last.get((sysid, mtype))

    def count(self, mtype: str, sysid: int = 1) -> int:
        with self.lock:
            return self.counts.get((sysid, mtype), 0)

    def wait(self, pred: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
        return wait(pred, timeout, what)

    def heartbeat(self, sysid: int = 1) -> Any:
        hb = self.wait(lambda: self.get("HEARTBEAT", sysid), 10, f"heartbeat of {sysid}")
        if self.m.target_system != sysid:
            self.m.target_system, self.m.target_component = sysid, 1
        return hb

    def send(self, sysid: int, msg: Any) -> None:
        """To vehicle sysid's link (several vehicles may talk to this one port)."""
        self.m.port.sendto(msg.pack(self.m.mav), self.addr[sysid])
        self.m.mav.seq = (self.m.mav.seq + 1) & 0xFF

    def command(self, cmd: int, *params: float, sysid: int = 1) -> int:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        with self.lock:
            self.acks.clear()
        for _ in range(4):
            self.send(sysid, mavutil.mavlink.MAVLink_command_long_message(sysid, 1, cmd, 0, *p))
            try:
                ack = self.wait(lambda: next((a for a in self.acks if a.command == cmd and a.get_srcSystem() == sysid),
                                             None), 0.5, f"ack {cmd}")  # fmt: skip
                return int(ack.result)
            except AssertionError:
                continue
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def param(self, name: str, timeout: float = 2.0) -> Any:
        """PARAM_VALUE of name, or None if the vehicle stays silent."""
        with self.lock:
            self.keep["PARAM_VALUE"].clear()
        self.m.mav.param_request_read_send(1, 1, name.encode(), -1)
        try:
            return self.wait(lambda: next((p for p in self.keep["PARAM_VALUE"] if p.param_id == name), None),
                             timeout, f"param {name}")  # fmt: skip
        except AssertionError:
            return None

    def local(self) -> Any:
        return self.wait(lambda: self.get("LOCAL_POSITION_NED"), 5, "LOCAL_POSITION_NED")

    def mode(self) -> tuple[int, int, int]:
        hb = self.get("HEARTBEAT")
        return int(hb.base_mode), int(hb.custom_mode), int(hb.system_status)


@pytest.fixture
def ardupilot() -> Iterator[Callable[..., tuple[Fleet, APClient]]]:
    made: list[Any] = []

    def factory(n: int = 1, autopilot: tuple[str, ...] = ("ardupilot",), link: str = "api", params: Any = None,
                **kw: Any) -> tuple[Fleet, APClient]:  # fmt: skip
        """A fleet (not started) and a client on vehicle 1's API port or on the GCS port every vehicle sends to;
        ``params`` are set on every vehicle that has them."""
        ports = fleet_ports(n)
        client = APClient(ports["base_port" if link == "api" else "gcs_port"])
        made.append(client)
        fleet = Fleet(FleetConfig(vehicles=n, autopilot=autopilot, **ports, **kw))
        made.append(fleet)
        for v in fleet.vehicles:
            for name, value in (params or {}).items():
                if name in v.params:
                    assert v.params.set(name, value) is None
        return fleet, client

    yield factory
    for obj in reversed(made):
        obj.close()


def test_identity_quiet_streams_and_data_stream_groups(ardupilot):
    fleet, c = ardupilot()
    fleet.start()
    hb = c.heartbeat()
    assert (hb.autopilot, hb.type, hb.base_mode, hb.custom_mode) == (3, 2, 89, 0)
    assert c.param("RTL_ALT", 1.5) is None  # no streams: no parameter answers, as ArduCopter
    c.wait(lambda: c.count("HOME_POSITION") and c.count("GPS_GLOBAL_ORIGIN"), 10, "origin set")
    time.sleep(1.5)
    with c.lock:
        types = {t for (_, t) in c.counts}
    assert types <= {"HEARTBEAT", "TIMESYNC", "STATUSTEXT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}, types
    assert c.count("HOME_POSITION") == 1 and c.count("GPS_GLOBAL_ORIGIN") == 1
    assert "EKF3 IMU0 is using GPS" in c.statustext
    # REQUEST_DATA_STREAM ALL at 10 Hz: ArduPilot's groups
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1)
    want = {"ATTITUDE", "AHRS", "EKF_STATUS_REPORT", "VFR_HUD", "NAV_CONTROLLER_OUTPUT", "POWER_STATUS",
            "SYS_STATUS", "SYSTEM_TIME", "RAW_IMU", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT",
            "BATTERY_STATUS", "VIBRATION", "SCALED_PRESSURE", "MISSION_CURRENT", "SERVO_OUTPUT_RAW", "RC_CHANNELS"}
    c.wait(lambda: all(c.count(t) for t in want), 5, "every stream of ALL")
    assert c.count("ATTITUDE_QUATERNION") == 0  # in no stream group
    ekf = c.get("EKF_STATUS_REPORT")
    assert ekf.flags & mavutil.mavlink.EKF_PRED_POS_HORIZ_ABS
    sr = c.param("SR0_EXTRA1")
    assert sr is not None and sr.param_value == 10.0 and sr.param_type == mavutil.mavlink.MAV_PARAM_TYPE_INT16
    assert c.command(mavutil.mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30) == 0
    c.wait(lambda: c.get("MESSAGE_INTERVAL") and c.get("MESSAGE_INTERVAL").interval_us == 100_000, 2, "100 ms")
    # SET_MESSAGE_INTERVAL works beside the groups; rate 0 stops a group
    assert c.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 20_000) == 0
    c.wait(lambda: c.count("ATTITUDE_QUATERNION") > 5, 3, "ATTITUDE_QUATERNION")
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_EXTRA1, 0, 0)
    c.wait(lambda: c.param("SR0_EXTRA1") and c.param("SR0_EXTRA1").param_value == 0.0, 3, "SR0_EXTRA1 = 0")
    assert fleet.streams.interval_us(0, 0, 30) == -1
    n = c.count("ATTITUDE")
    time.sleep(0.5)
    assert c.count("ATTITUDE") - n <= 1 and c.count("VFR_HUD") > 0


def test_parameters_have_ardupilot_names_and_c_cast_values(ardupilot):
    fleet, c = ardupilot()
    fleet.start()
    c.heartbeat()
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 2, 1)
    expect = {"SYSID_THISMAV": (1, 4), "RTL_ALT": (1500, 6), "GUID_TIMEOUT": (3.0, 9), "WPNAV_SPEED": (1000.0, 9),
              "WPNAV_SPEED_UP": (250.0, 9), "WPNAV_SPEED_DN": (150.0, 9), "WPNAV_ACCEL": (250.0, 9),
              "ANGLE_MAX": (3000, 4), "LAND_SPEED": (50, 4), "ARMING_CHECK": (1, 6), "SR0_POSITION": (2, 4)}
    for name, (value, ptype) in expect.items():
        p = c.param(name)
        assert p is not None, name
        assert (p.param_value, p.param_type) == (value, ptype), name  # C-cast: 1500 travels as 1500.0
    c.m.mav.param_set_send(1, 1, b"RTL_ALT", 2000.0, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    c.wait(lambda: fleet.vehicles[0].params["RTL_ALT"] == 2000, 3, "RTL_ALT set")
    assert c.param("MIS_TAKEOFF_ALT", 1.0) is None  # no PX4 parameters
    # AUTOPILOT_VERSION says C-cast, not bytewise
    assert c.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == 0
    ver = c.wait(lambda: c.get("AUTOPILOT_VERSION"), 2, "AUTOPILOT_VERSION")
    assert ver.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not ver.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    # SR0_ to zero by PARAM_SET: the link falls silent again (parameters too)
    c.m.mav.param_set_send(1, 1, b"SR0_POSITION", 0.0, mavutil.mavlink.MAV_PARAM_TYPE_INT16)
    c.wait(lambda: fleet.vehicles[0].params["SR0_POSITION"] == 0, 3, "SR0_POSITION = 0")
    assert c.param("RTL_ALT", 1.0) is None


def test_sim_param_answer_answers_with_streams_off(ardupilot):
    fleet, c = ardupilot()
    assert fleet.vehicles[0].params.set("SIM_PARAM_ANSWER", 1) is None
    fleet.start()
    c.heartbeat()
    p = c.param("GUID_TIMEOUT")
    assert p is not None and p.param_value == pytest.approx(3.0)


def test_modes_by_number_and_refusals(ardupilot):
    fleet, c = ardupilot()
    fleet.start()
    c.heartbeat()
    for name, number in (("GUIDED", 4), ("LOITER", 5), ("ALT_HOLD", 2), ("BRAKE", 17), ("RTL", 6), ("LAND", 9),
                         ("STABILIZE", 0)):  # fmt: skip
        c.m.set_mode(name)  # pymavlink's ArduCopter mode names, any mode while disarmed
        c.wait(lambda n=number: c.mode()[1] == n, 3, f"mode {name}")
        assert c.mode()[0] == 89
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, AUTO) == 0  # disarmed: AUTO even without a mission
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 7) == 4  # CIRCLE: known but not simulated: FAILED
    assert any("Mode change to CIRCLE failed" in t for t in c.statustext)
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 99) == 2  # no such mode
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, LAND) == 0
    c.wait(lambda: fleet.t > 2.2, 5, "pre-arm delay")
    assert c.command(400, 1) == 4 and any("Mode not armable" in t for t in c.statustext)
    assert c.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == 4  # disarmed
    assert c.mode()[1] == LAND and not fleet.vehicles[0].armed


def _wait_alt(c: APClient, alt: float, timeout: float) -> Any:
    return c.wait(lambda: (p := c.get("LOCAL_POSITION_NED")) is not None and -p.z >= alt and p, timeout, f"{alt} m")


@pytest.mark.slow
def test_guided_flight_like_a_dronekit_script(ardupilot):
    fleet, c = ardupilot()
    fleet.start()
    hb = c.heartbeat()
    assert hb.system_status == 1  # MAV_STATE_BOOT
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 20, 1)
    c.m.set_mode("GUIDED")
    c.wait(lambda: c.mode() == (89, GUIDED, 3), 5, "GUIDED disarmed")
    assert c.command(400, 1) == 4  # pre-arm still failing
    assert any(t.startswith("PreArm: ") for t in c.statustext)
    c.wait(lambda: c.command(400, 1) == 0, 10, "armable")  # arducopter_arm() until accepted
    c.wait(lambda: c.mode() == (217, GUIDED, 3), 3, "armed, landed: STANDBY")
    # PX4-style NaN takeoff: refused, the vehicle keeps running (real ArduCopter SITL crashes)
    assert c.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) != 0
    hb_before = c.count("HEARTBEAT")
    assert c.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == 0
    t0 = c.local().time_boot_ms
    p = _wait_alt(c, 9.5, 20)
    assert 6.5 <= (p.time_boot_ms - t0) / 1000 <= 11.0  # ArduCopter: 8.5-9.4 s (sim time)
    assert c.count("HEARTBEAT") > hb_before
    c.wait(lambda: c.mode() == (217, GUIDED, 4), 3, "flying: ACTIVE")
    time.sleep(1.5)
    # a 10 m position step north (mask 3576, LOCAL_NED)
    start = c.local()
    with c.lock:
        c.keep["LOCAL_POSITION_NED"].clear()
    c.m.mav.set_position_target_local_ned_send(0, 1, 1, 1, POS_MASK, start.x + 10, start.y, -10, 0, 0, 0, 0, 0, 0,
                                               0, 0)  # fmt: skip
    c.wait(lambda: abs(c.local().x - start.x - 10) < 0.1 and math.hypot(c.local().vx, c.local().vy) < 0.1, 15,
           "at the target")  # fmt: skip
    with c.lock:
        track = list(c.keep["LOCAL_POSITION_NED"])
    peak = max(math.hypot(q.vx, q.vy) for q in track)
    assert 3.0 <= peak <= 4.8  # ArduCopter: 3.7 m/s (PX4's step: 5.1)
    within = next(q.time_boot_ms for q in track if abs(q.x - start.x - 10) < 1.0)
    assert 2.5 <= (within - start.time_boot_ms) / 1000 <= 5.0  # ArduCopter: 3.8 s
    assert max(q.x - start.x for q in track) < 10.5  # overshoot
    # velocity 2 m/s east for 1 s, then silence: kept GUID_TIMEOUT (3 s), then brake and hover in GUIDED
    for _ in range(10):
        c.m.mav.set_position_target_local_ned_send(0, 1, 1, 1, VEL_MASK, 0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.1)
    last_sp = c.local().time_boot_ms
    with c.lock:
        c.keep["LOCAL_POSITION_NED"].clear()
    c.wait(lambda: c.local().time_boot_ms - last_sp > 6000, 12, "6 s after the last setpoint")
    with c.lock:
        track = list(c.keep["LOCAL_POSITION_NED"])
    moving = [q for q in track if q.vy > 1.8]
    assert moving and (moving[-1].time_boot_ms - last_sp) / 1000 >= 2.4  # still 2 m/s until GUID_TIMEOUT
    # braked: under 0.1 m/s by 8 s after the last setpoint (vehicle time; last_sp is the newest sample the client
    # had read when it sent its last setpoint, which a starved client reads late)
    c.wait(lambda: abs(c.local().vy) < 0.1 or c.local().time_boot_ms - last_sp > 8000, 12, "braked")
    assert abs(c.local().vy) < 0.1 and c.mode() == (217, GUIDED, 4), (c.local(), c.local().time_boot_ms - last_sp)
    # LAND, then auto-disarm; LAND stays the mode
    c.m.set_mode("LAND")
    c.wait(lambda: c.mode()[1] == LAND, 3, "LAND")
    c.wait(lambda: c.mode() == (89, LAND, 3), 40, "landed and disarmed")
    assert c.local().z > -0.05 and fleet.vehicles[0].landed()


@pytest.mark.slow
def test_rtl_climbs_to_rtl_alt_and_lands_at_home(ardupilot):
    fleet, c = ardupilot(speed=2.0)
    v = fleet.vehicles[0]
    for name, value in (("RTL_ALT", 1200), ("RTL_LOIT_TIME", 1000), ("SIM_ARM_DELAY", 0.5)):
        assert v.params.set(name, value) is None
    fleet.start()
    c.heartbeat()
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert c.command(mavutil.mavlink.MAV_CMD_CONDITION_YAW, 90, 0, 1, 0) == 4  # not flying yet
    c.wait(lambda: c.command(400, 1) == 0, 10, "armable")
    assert c.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
    _wait_alt(c, 4.8, 20)
    # CONDITION_YAW to 90 deg (absolute), DO_CHANGE_SPEED 2 m/s for the next move
    assert c.command(mavutil.mavlink.MAV_CMD_CONDITION_YAW, 90, 0, 1, 0) == 0
    c.wait(lambda: abs(c.get("ATTITUDE").yaw - math.pi / 2) < 0.05, 10, "yaw 90 deg")
    assert c.command(mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1) == 0
    assert c.command(mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 7, 2.0, -1) == 4
    with c.lock:
        c.keep["LOCAL_POSITION_NED"].clear()
    # DO_REPOSITION (COMMAND_INT, relative altitude) 15 m north, then RTL
    home = c.wait(lambda: c.get("HOME_POSITION"), 5, "home")
    lat = home.latitude + int(15 / 111_320 * 1e7)
    c.m.mav.command_int_send(1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             mavutil.mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, lat, home.longitude, 6.0)
    c.wait(lambda: abs(c.local().x - 15) < 0.3 and abs(c.local().z + 6) < 0.2, 30, "repositioned")
    with c.lock:
        peak = max(math.hypot(q.vx, q.vy) for q in c.keep["LOCAL_POSITION_NED"])
    assert 1.8 <= peak <= 2.5  # DO_CHANGE_SPEED's 2 m/s, not the ~4.3 m/s the 15 m move would cruise at
    assert abs(c.get("ATTITUDE").yaw - math.pi / 2) < 0.05  # the heading is kept through the move
    with c.lock:
        c.keep["LOCAL_POSITION_NED"].clear()
    c.m.set_mode("RTL")
    c.wait(lambda: c.mode() == (81, RTL, 3), 60, "RTL landed and disarmed")  # 81: no GUIDED_ENABLED (measured)
    assert "Arming motors" in c.statustext and "Disarming motors" in c.statustext  # ArduPilot's texts, not PX4's
    with c.lock:
        track = list(c.keep["LOCAL_POSITION_NED"])
    assert 11.8 <= max(-q.z for q in track) <= 12.5  # climbed to RTL_ALT (12 m) before the return
    leaving = next(q for q in track if q.x < 14.0)
    assert -leaving.z > 11.0  # the climb came before the return
    assert math.hypot(track[-1].x, track[-1].y) < 0.5 and track[-1].z > -0.05


def test_envelope_overrides_map_ardupilot_limits_onto_the_core_stage():
    from flycam_sitl.adapters.mavlink.params import ParamTable
    from flycam_sitl.apps.sitl.fleet import load_airframe
    from flycam_sitl.apps.sitl.personality.ardupilot.params import COPTER_PARAMS, envelope_overrides
    from flycam_sitl.core.pos_params import PosControlParams

    table = ParamTable(COPTER_PARAMS, bytewise=False)
    assert table.set("ANGLE_MAX", 4500) is None
    o = envelope_overrides(table)
    assert o["MPC_XY_CRUISE"] == 10.0 and o["MPC_ACC_HOR"] == 2.5 and o["MPC_Z_V_AUTO_UP"] == 2.5
    assert o["MPC_Z_VEL_MAX_DN"] == 1.5 and o["MPC_TILTMAX_AIR"] == 45.0 and o["MPC_LAND_SPEED"] == 0.5
    p = PosControlParams.for_airframe(load_airframe(FleetConfig().airframe_path()), 2, **o)
    assert not p.validate() and float(p.MPC_ACC_HOR[1]) == 2.5


def test_home_position_only_once_home_is_set_and_on_get_home_position(ardupilot):
    """ArduPilot sends HOME_POSITION when its home is set and when asked (REQUEST_MESSAGE 242, or MAVProxy's
    MAV_CMD_GET_HOME_POSITION 410), never before: a request before that is ACCEPTED and answered by nothing."""
    fleet, c = ardupilot(params={"SIM_ARM_DELAY": 6.0})  # home set at 3 s (half of it, as ArduCopter's ~20 of ~41)
    fleet.start()
    c.heartbeat()
    assert c.command(mavutil.mavlink.MAV_CMD_GET_HOME_POSITION) == 0
    assert c.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, mavutil.mavlink.MAVLINK_MSG_ID_HOME_POSITION) == 0
    assert c.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, mavutil.mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == 0
    time.sleep(0.5)
    c.wait(lambda: fleet.t >= 1.6, 5, "past the first pre-arm stage (a quarter of SIM_ARM_DELAY)")
    assert fleet.t < 3.0 and c.count("HOME_POSITION") == 0 and c.count("GPS_GLOBAL_ORIGIN") == 0
    assert c.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavutil.mavlink.MAV_RESULT_FAILED
    c.wait(lambda: c.count("HOME_POSITION") == 1, 10, "home set (SIM_ARM_DELAY / 2)")
    assert c.count("GPS_GLOBAL_ORIGIN") == 1 and 3.0 <= fleet.t < 6.0
    assert "PreArm: AHRS: waiting for home" in c.statustext and "EKF3 IMU0 is using GPS" not in c.statustext
    assert c.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavutil.mavlink.MAV_RESULT_FAILED
    c.wait(lambda: c.statustext[-1:] == ["PreArm: Need Position Estimate"], 2, "home set, no position estimate yet")
    assert c.command(mavutil.mavlink.MAV_CMD_GET_HOME_POSITION) == 0
    c.wait(lambda: c.count("HOME_POSITION") == 2, 2, "HOME_POSITION for GET_HOME_POSITION")
    assert c.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, mavutil.mavlink.MAVLINK_MSG_ID_HOME_POSITION) == 0
    c.wait(lambda: c.count("HOME_POSITION") == 3, 2, "HOME_POSITION for REQUEST_MESSAGE")
    home = c.get("HOME_POSITION")
    assert abs(home.latitude * 1e-7 - fleet.config.home[0]) < 1e-6


def test_link_keeps_sending_to_its_configured_port_when_another_client_speaks(ardupilot):
    """ArduCopter's ``--serial0 udpclient`` link sends to its configured port whoever speaks: a second client talking
    to the vehicle's port from elsewhere is answered too, and the configured listener never goes deaf (PX4's links
    follow the client that replies)."""
    fleet, c = ardupilot()
    fleet.start()
    c.heartbeat()
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{fleet.config.api_local_base}", source_system=200,
                                       dialect="ardupilotmega")  # fmt: skip
    try:
        seen_by_other = 0
        before = c.count("HEARTBEAT")
        deadline = time.monotonic() + 3.5  # three 1 Hz heartbeats at least, whatever the load
        while time.monotonic() < deadline:
            other.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = other.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
            seen_by_other += msg is not None
        assert seen_by_other >= 1  # the second client is answered
        assert c.count("HEARTBEAT") - before >= 2  # and the configured listener still hears the vehicle
    finally:
        other.close()


@pytest.mark.slow
def test_loiter_without_rc_lands_and_disarms(ardupilot):
    """Without RC the throttle stick is at its minimum: LOITER descends at PILOT_SPEED_UP (PILOT_SPEED_DN 0), lands
    and disarms DISARM_DELAY later, as real ArduCopter SITL does (landed ~5 s, disarmed ~16 s after LOITER)."""
    fleet, c = ardupilot(speed=2.0)
    v = fleet.vehicles[0]
    for name, value in (("SIM_ARM_DELAY", 0.5), ("DISARM_DELAY", 4)):
        assert v.params.set(name, value) is None
    fleet.start()
    c.heartbeat()
    c.m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    c.wait(lambda: c.command(400, 1) == 0, 10, "armable")
    assert c.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6) == 0
    _wait_alt(c, 5.8, 30)
    with c.lock:
        c.keep["LOCAL_POSITION_NED"].clear()
    assert c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 5) == 0  # LOITER
    c.wait(lambda: v.landed() and c.local().z > -0.1, 30, "landed in LOITER")
    with c.lock:
        track = list(c.keep["LOCAL_POSITION_NED"])
    assert 1.2 <= max(q.vz for q in track) <= 2.6  # PILOT_SPEED_UP 250 cm/s within the descent limit (1.5 m/s)
    landed = (track[-1].time_boot_ms - track[0].time_boot_ms) / 1000
    assert 2.5 <= landed <= 8.0  # real ArduCopter: landed ~5 s after LOITER
    c.wait(lambda: c.mode()[0] == 89 and c.mode()[1] == 5, 20, "disarmed, still LOITER")
    assert "Disarming motors" in c.statustext
