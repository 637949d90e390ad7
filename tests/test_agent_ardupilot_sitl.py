"""One agent code for PX4 and ArduPilot: agents fly a mixed ``flycam-sitl sitl --autopilot px4,ardupilot`` fleet
(real UDP, real zenoh, separate processes). The ArduPilot agent asks for its streams before waiting for them,
selects GUIDED before arming, retries arming through the pre-arm checks, takes off with the altitude in param7,
flies the formation in GUIDED and hands the vehicle to BRAKE when stopped (LOITER would land it without RC sticks);
no PX4-only parameter and no NaN ever goes to the ArduPilot vehicle (read back from its tlog). The target's clock
follows the ArduPilot vehicle. Killed, the ArduPilot agent's vehicle keeps its velocity, then brakes and hovers in
GUIDED; restarted, the agent flies on."""

from __future__ import annotations

import math
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import zenoh
from gcs_watch import ModeWatch
from proc_helpers import spawn_cli, stop_all, wait_for
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.adapters.zenoh_bus import codec, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.core.formation import goal_kinematics
from flycam_sitl.core.target import target_state

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
FLEET = "aptest"
AP_SYSID = 2  # vehicle 1 of "--autopilot px4,ardupilot"
GUIDED, BRAKE = 4, 17
AGENT_SYSID = 250


class ArduGcs(ModeWatch):
    """A GCS on the ArduPilot vehicle's GCS link: switches a stream group on so that parameters are answered
    (ArduPilot's rule), sets parameters, keeps the newest heartbeat of every vehicle it hears."""

    def __init__(self, port: int) -> None:
        self.armed: dict[int, bool] = {}
        self.params: dict[str, float] = {}
        self.positions: list[tuple[float, float]] = []  # (time_boot s, horizontal speed m/s) of the ArduPilot one
        super().__init__([port], source_system=255)
        self.m = self.conns[0]

    def on_message(self, msg: mavlink.MAVLink_message) -> None:
        super().on_message(msg)
        if msg.get_type() == "HEARTBEAT":
            self.armed[msg.get_srcSystem()] = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif msg.get_type() == "LOCAL_POSITION_NED" and msg.get_srcSystem() == AP_SYSID:
            self.positions.append((msg.time_boot_ms * 1e-3, math.hypot(msg.vx, msg.vy)))
        elif msg.get_type() == "PARAM_VALUE":
            self.params[str(msg.param_id).rstrip("\x00")] = float(msg.param_value)

    def set_param(self, name: str, value: float) -> None:
        def echoed() -> bool:
            with self.lock:
                self.m.mav.request_data_stream_send(AP_SYSID, 1, 12, 2, 1)  # EXTRA3 at 2 Hz: streams on
                self.m.mav.param_set_send(AP_SYSID, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
            return wait_for(lambda: self.params.get(name) == value, 1.0)

        assert wait_for(echoed, 20.0, period=0.0), f"{name} = {value} not echoed"

    def stream_positions(self) -> None:
        with self.lock:
            self.m.mav.command_long_send(AP_SYSID, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5, 0, 0, 0, 0, 0)  # fmt: skip

    def speeds(self, t0: float, t1: float) -> list[float]:
        return [v for t, v in list(self.positions) if t0 <= t <= t1]


def _tlog(path: Path) -> list[mavlink.MAVLink_message]:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := log.recv_match()) is not None:
        out.append(msg)
    return out


def _command_params(msg: mavlink.MAVLink_message) -> list[float]:
    if msg.get_type() == "COMMAND_LONG":
        return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    return [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]


def _check_ardupilot_tlog(msgs: list[mavlink.MAVLink_message]) -> float:
    """What the agent sent the ArduPilot vehicle: finite commands only, no parameter but the mission's
    [ardupilot_params] (no PX4 one), GUIDED before an accepted ARM that followed refusals, NAV_TAKEOFF with the
    altitude; returns that altitude."""
    sent = [m for m in msgs if m.get_srcSystem() == AGENT_SYSID]
    names = {str(m.param_id) for m in sent if m.get_type() == "PARAM_SET"}
    assert names == {name for name, _ in load_mission(MISSION).ardupilot_params}, names
    cmds = [m for m in sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")]
    assert cmds and all(math.isfinite(p) for m in cmds for p in _command_params(m))
    setpoints = [m for m in sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(setpoints) > 100
    assert all(math.isfinite(v) for m in setpoints for v in (m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw))
    acks = [(m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == AP_SYSID]
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    arm_results = [r for c, r in acks if c == arm]
    assert mavlink.MAV_RESULT_FAILED in arm_results, arm_results  # pre-arm refusals, retried
    assert arm_results.index(mavlink.MAV_RESULT_ACCEPTED) > arm_results.index(mavlink.MAV_RESULT_FAILED)
    order = [(m.command, m.param1, m.param2) for m in cmds]
    guided = order.index((mavlink.MAV_CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), GUIDED))
    first_arm = next(k for k, o in enumerate(order) if o[0] == arm)
    assert guided < first_arm  # GUIDED first: ArduCopter takes off in GUIDED only
    takeoff = [m for m in cmds if m.command == mavlink.MAV_CMD_NAV_TAKEOFF]
    assert len(takeoff) == 1 and 2.0 < takeoff[0].param7 < 12.0
    assert (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED) in acks
    # streams asked for with SET_MESSAGE_INTERVAL (ArduPilot sends nothing unasked); HOME_POSITION requested
    intervals = {int(m.param1) for m in cmds if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE} <= intervals  # fmt: skip
    assert any(m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == mavlink.MAVLINK_MSG_ID_HOME_POSITION
               for m in cmds)  # fmt: skip
    return float(takeoff[0].param7)


def _kill_and_restart_ardupilot_agent(procs: dict[str, subprocess.Popen[bytes]], gcs_client: ArduGcs,
                                      table: NeighbourTable, goal_errors: object, tmp_path: Path, zfile: Path,
                                      url: str) -> None:  # fmt: skip
    """ArduCopter's setpoint loss: a killed agent's vehicle keeps its last target GUID_TIMEOUT (3 s), then brakes
    and hovers, still GUIDED and armed; the same agent restarted finds it flying in GUIDED and flies the formation
    again."""
    gcs_client.stream_positions()
    assert wait_for(lambda: len(gcs_client.positions) > 5, 10)
    procs["agent1"].send_signal(signal.SIGKILL)
    procs["agent1"].wait(10)
    t_kill = gcs_client.positions[-1][0]
    # the SITL keeps a target GUID_TIMEOUT of sim *or* wall time (3 s wall = 6 s sim at --speed 2), then brakes
    assert wait_for(lambda: gcs_client.positions[-1][0] > t_kill + 10.0, 30)
    kept, stopped = gcs_client.speeds(t_kill + 0.5, t_kill + 2.4), gcs_client.speeds(t_kill + 9.0, t_kill + 10.0)
    # the last target (position, velocity and acceleration) goes on being integrated, as ArduCopter's
    # input_pos_vel_accel does with guided_vel/accel_target, so the speed drifts with the last acceleration: it is
    # not a brake (which would be under 0.5 m/s within ~1.5 s of the kill)
    assert kept and min(kept) > 0.6, kept
    assert stopped and max(stopped) < 0.2, stopped  # then braked and hovering
    assert gcs_client.modes.get(AP_SYSID) == GUIDED and gcs_client.armed.get(AP_SYSID)
    procs["agent1"] = spawn_cli(["agent", "--id", "1", "--mavlink", url,
                                 "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET],
                                tmp_path / "agent1_restarted.log")  # fmt: skip

    def flying_again() -> bool:
        states = {s.agent_id: s for s in table.present()}
        return 1 in states and codec.phase_of(states[1].flags) is codec.AgentPhase.FORMATION

    assert wait_for(flying_again, 60), (tmp_path / "agent1_restarted.log").read_text()[-3000:]
    assert wait_for(lambda: goal_errors()[1] < 1.0, 40), goal_errors()  # type: ignore[operator]
    log = (tmp_path / "agent1_restarted.log").read_text()
    assert "CONNECT -> OFFBOARD" in log and "OFFBOARD -> READY" in log and "-> TAKEOFF" not in log


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_one_agent_code_flies_px4_and_ardupilot(tmp_path: Path) -> None:
    base, api, gcsl, gcs = (free_udp_block(2), free_udp_block(2), free_udp_block(2), free_udp_block(1))
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    mission = load_mission(MISSION)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    gcs_client: ArduGcs | None = None
    try:
        procs["sitl"] = spawn_cli(["sitl", "--vehicles", "2", "--autopilot", "px4,ardupilot", "--base-port",
                                   str(base), "--gcs-port", str(gcs), "--api-local-base", str(api),
                                   "--gcs-local-base", str(gcsl), "--speed", "2", "--tlog", str(tmp_path / "tlogs"),
                                   "--airframe", str(mission.airframe_path)], tmp_path / "sitl.log")  # fmt: skip
        gcs_client = ArduGcs(gcsl + 1)
        assert wait_for(lambda: AP_SYSID in gcs_client.modes, 120), (tmp_path / "sitl.log").read_text()[-2000:]
        gcs_client.set_param("SIM_ARM_DELAY", 120.0)  # pre-arm checks fail until we say so (ArduCopter's EKF wait)
        # the target follows the ArduPilot vehicle's clock: it must ask for time stamps (nothing streams unasked)
        procs["target"] = spawn_cli(["target", "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET,
                                     "--clock", f"mavlink:udpout:127.0.0.1:{gcsl + 1}", "--wait-agents", "2"],
                                    tmp_path / "target.log")  # fmt: skip
        for i in range(2):  # the same command line for both autopilots: the agent detects the flavour
            procs[f"agent{i}"] = spawn_cli(["agent", "--id", str(i), "--mavlink", f"udpin:127.0.0.1:{base + i}",
                                            "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET],
                                           tmp_path / f"agent{i}.log")  # fmt: skip
        ap_log = tmp_path / "agent1.log"
        with zenoh.open(session.router_config(router)) as z:  # the router the agents and the target connect to
            table = NeighbourTable(own_id=-1, stale_after_s=2.0)
            target = TargetWatch()
            with table.attached(z, FLEET), target.attached(z, FLEET):
                assert wait_for(lambda: "arm refused" in ap_log.read_text(), 90), ap_log.read_text()[-3000:]
                assert "PreArm:" in ap_log.read_text()  # the vehicle's STATUSTEXT, logged by the agent's link
                gcs_client.set_param("SIM_ARM_DELAY", 0.0)  # the "EKF" is ready: the next retry arms
                assert wait_for(lambda: (t := target.latest()) is not None and t.started, 90), (
                    ap_log.read_text()[-3000:])
                t0 = target.latest().t0  # type: ignore[union-attr]

                def goal_errors() -> np.ndarray:
                    states = {s.agent_id: s for s in table.present()}
                    out = []
                    for i in range(2):
                        s = states.get(i)
                        if s is None:  # not heard within stale_after_s: not in its slot (yet)
                            out.append(math.inf)
                            continue
                        g = goal_kinematics(target_state(mission.target, [s.t - t0]), mission.formation.offsets())
                        out.append(float(np.linalg.norm(s.x - g.g[0, i])))
                    return np.array(out)

                e_start = goal_errors()
                assert wait_for(lambda: bool(np.all(goal_errors() < np.minimum(0.3 * e_start, 1.0))), 40), (
                    e_start, goal_errors())
                phases = {s.agent_id: codec.phase_of(s.flags) for s in table.present()}
                assert phases == {0: codec.AgentPhase.FORMATION, 1: codec.AgentPhase.FORMATION}, phases
                assert gcs_client.modes.get(AP_SYSID) == GUIDED
                _kill_and_restart_ardupilot_agent(procs, gcs_client, table, goal_errors, tmp_path, zfile,
                                                  f"udpin:127.0.0.1:{base + 1}")
        for i in range(2):  # stopped: each agent hands its vehicle to its autopilot's hold mode and exits 0
            procs[f"agent{i}"].send_signal(signal.SIGTERM)
        assert [procs[f"agent{i}"].wait(30) for i in range(2)] == [0, 0]
        assert wait_for(lambda: gcs_client is not None and gcs_client.modes.get(AP_SYSID) == BRAKE, 10)
    finally:
        if gcs_client is not None:
            gcs_client.close()
        stop_all(reversed(list(procs.values())), timeout=15)
    alt = _check_ardupilot_tlog(_tlog(tmp_path / "tlogs" / "vehicle_002.tlog"))
    assert "take-off complete (landed state IN_AIR after TAKEOFF)" in (tmp_path / "agent1.log").read_text()
    px4 = [m for m in _tlog(tmp_path / "tlogs" / "vehicle_001.tlog") if m.get_srcSystem() == AGENT_SYSID]
    assert any(m.get_type() == "PARAM_SET" and m.param_id == "MIS_TAKEOFF_ALT" for m in px4)  # PX4 as before
    assert alt > 0
