"""A mock ground station: a real pymavlink peer listening on a fleet's GCS port (``udpin:127.0.0.1:PORT``).

It answers every vehicle from that one socket, sends a 1 Hz HEARTBEAT as MAV_TYPE_GCS (PX4 sends STATUSTEXT only to
ground stations), asks each new vehicle for LOCAL_POSITION_NED and EXTENDED_SYS_STATE at 10 Hz (and, for ArduPilot,
for its data streams), and keeps each vehicle's newest state. Every wait raises :class:`WaitTimeout` naming what it
waited for and the vehicle's last state.

    with SitlFleet(vehicles=1) as fleet, GroundStation(fleet.gcs_port) as gcs:
        gcs.wait_heartbeat(1); gcs.arm(1); gcs.takeoff(1, 5.0); gcs.wait_altitude(1, 5.0)

``arm`` and ``takeoff`` wait until the vehicle can (PX4 refuses arming in its first second, ArduCopter until its
EKF is ready); ``wait_ready`` waits for what MAVSDK's health calls ready (position, home, armable).
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client.flavour import ModeKind, NoModeTable
from flycam_sitl.testing import gcs_ready as ready
from flycam_sitl.testing.gcs_state import Health, ParamValue, VehicleView, command_name, result_name
from flycam_sitl.testing.waiting import CommandRefused, WaitTimeout, wait_until

T = TypeVar("T")
_RESEND_S = 0.5
_SECOND_ACK_S = 1.0  # PX4's commander ACKs DO_SET_MODE after its MAVLink receiver did (ms later): wait this long
_STREAM_HZ = 10.0


class GroundStation:
    """Mock GCS on ``127.0.0.1:port`` (``sysid``/``compid`` are its own MAVLink address; 255/190 like QGC)."""

    def __init__(self, port: int, *, sysid: int = 255, compid: int = 190, heartbeat_hz: float = 1.0,
                 request_streams: bool = True, signing_key: bytes | None = None) -> None:  # fmt: skip
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            self.mav.signing.allow_unsigned_callback = lambda mav, mid: True
        self.request_streams = request_streams
        self.bad_datagrams = 0
        self._vehicles: dict[int, VehicleView] = {}
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._period = 1.0 / heartbeat_hz if heartbeat_hz > 0 else math.inf
        self._threads = [threading.Thread(target=self._receive, daemon=True, name="kit-gcs-rx"),
                         threading.Thread(target=self._heartbeats, daemon=True, name="kit-gcs-hb")]  # fmt: skip
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ threads
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            # one datagram is one parse: a truncated frame must not glue onto the next datagram
            self.mav.buf, self.mav.buf_index, self.mav.have_prefix_error = bytearray(), 0, False
            self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a test peer must survive any datagram
                self.bad_datagrams += 1
                continue
            fresh: list[VehicleView] = []
            with self._lock:
                for m in msgs:
                    if m.get_type() == "BAD_DATA":
                        self.bad_datagrams += 1
                        continue
                    v = self._vehicles.get(m.get_srcSystem())
                    if v is None:
                        v = self._vehicles[m.get_srcSystem()] = VehicleView(m.get_srcSystem(), addr)
                    v.addr = addr
                    v.update(m)
                    if v.heartbeat is not None and not v.streams_requested:
                        v.streams_requested = True
                        fresh.append(v)
            for v in fresh:
                self._greet(v)

    def _greet(self, v: VehicleView) -> None:
        """First HEARTBEAT of a vehicle: introduce ourselves as a GCS and ask for what the waits read."""
        self._send_heartbeat(v.addr)
        if not self.request_streams:
            return
        if v.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:  # ArduPilot sends (and answers) little until asked
            self.send(v.sysid, mavlink.MAVLink_request_data_stream_message(
                v.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, int(_STREAM_HZ), 1))  # fmt: skip
        interval_us = 1e6 / _STREAM_HZ
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            self.send(v.sysid, mavlink.MAVLink_command_long_message(
                v.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0))  # fmt: skip

    def _heartbeats(self) -> None:
        while not self._stop.wait(self._period if math.isfinite(self._period) else 1.0):
            if not math.isfinite(self._period):
                continue
            with self._lock:
                addrs = {v.addr for v in self._vehicles.values()}
            for addr in addrs:
                self._send_heartbeat(addr)

    def _send_heartbeat(self, addr: tuple[str, int]) -> None:
        msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mavlink.MAV_STATE_ACTIVE, 3)  # fmt: skip
        self._sendto(msg, addr)

    # ------------------------------------------------------------------ sending
    def _sendto(self, msg: Any, addr: tuple[str, int]) -> None:
        with self._send_lock:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) & 0xFF
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass  # closing, or the vehicle's port went away: the waits report it

    def send(self, sysid: int, msg: Any) -> None:
        """Send a pymavlink message object to vehicle ``sysid`` (it must have been heard from)."""
        self._sendto(msg, self._view(sysid).addr)

    def _view(self, sysid: int) -> VehicleView:
        with self._lock:
            v = self._vehicles.get(sysid)
        if v is None:
            raise KeyError(f"no message from vehicle {sysid} yet (heard: {self.sysids()}); call wait_heartbeat first")
        return v

    # ------------------------------------------------------------------ state
    def sysids(self) -> list[int]:
        """System ids of the vehicles heard so far."""
        with self._lock:
            return sorted(s for s, v in self._vehicles.items() if v.heartbeat is not None)

    def _read(self, sysid: int, f: Callable[[VehicleView], T], default: T) -> T:
        with self._lock:
            v = self._vehicles.get(sysid)
            return default if v is None else f(v)

    def describe(self, sysid: int) -> str:
        """The vehicle's last seen state in one line."""
        return self._read(sysid, VehicleView.describe, f"vehicle {sysid}: never heard (heard: {self.sysids()})")

    def last(self, sysid: int, mtype: str) -> Any:
        """The newest message of type ``mtype`` from ``sysid`` (None if none yet)."""
        return self._read(sysid, lambda v: v.last.get(mtype), None)

    def count(self, sysid: int, mtype: str) -> int:
        return self._read(sysid, lambda v: v.counts.get(mtype, 0), 0)

    def mode(self, sysid: int) -> str:
        """Name of the vehicle's flight mode (PX4: HOLD, TAKEOFF, OFFBOARD, LAND, RTL, ...; ArduCopter: GUIDED...)."""
        return self._read(sysid, VehicleView.mode_name, "(never heard)")

    def armed(self, sysid: int) -> bool:
        return self._read(sysid, lambda v: v.armed, False)

    def altitude(self, sysid: int) -> float:
        """Metres above the vehicle's home (NaN before the first position message)."""
        return self._read(sysid, lambda v: v.altitude, math.nan)

    def position(self, sysid: int) -> tuple[float, float, float]:
        """LOCAL_POSITION_NED (m, origin at the vehicle's home)."""
        return self._read(sysid, lambda v: v.position, (math.nan, math.nan, math.nan))

    def statustexts(self, sysid: int) -> list[str]:
        """Every STATUSTEXT the vehicle sent us, oldest first."""
        return self._read(sysid, lambda v: list(v.texts), [])

    def health(self, sysid: int) -> Health:
        """Readiness as MAVSDK's Telemetry.health reads it (SYS_STATUS bits, LOCAL_POSITION_NED, HOME_POSITION)."""
        return self._read(sysid, VehicleView.health, Health())

    # ------------------------------------------------------------------ waits
    def wait(self, sysid: int, pred: Callable[[VehicleView], T | None], what: str, timeout: float) -> T:
        """Wait until ``pred(view)`` is truthy (read under the lock); WaitTimeout names ``what`` and the state."""
        return wait_until(lambda: self._read(sysid, pred, None), timeout, what, lambda: self.describe(sysid))

    def wait_heartbeat(self, sysid: int, timeout: float = 10.0) -> Any:
        """The vehicle's first (or newest) autopilot HEARTBEAT."""
        return self.wait(sysid, lambda v: v.heartbeat, f"a HEARTBEAT from vehicle {sysid} on port {self.port}",
                         timeout)  # fmt: skip

    def wait_ready(self, sysid: int, timeout: float = 60.0, *, home: bool = True) -> Health:
        """Until the vehicle is ready to fly, as MAVSDK's health says it: a HEARTBEAT, a position (local and global),
        a home (``home=False`` skips it) and armable (SYS_STATUS PREARM_CHECK healthy: PX4 after its first second
        of preflight checks, ArduCopter once its EKF is ready, SIM_ARM_DELAY). Returns the Health."""
        return ready.wait_ready(self, sysid, timeout, home)

    def wait_mode(self, sysid: int, name: str | ModeKind, timeout: float = 10.0) -> None:
        """Until the vehicle's mode is ``name`` (as :meth:`mode` spells it, any case) or of ModeKind ``name``."""
        label = name.name if isinstance(name, ModeKind) else name
        self.wait(sysid, lambda v: v.in_mode(name), f"vehicle {sysid} in mode {label}", timeout)

    def wait_armed(self, sysid: int, timeout: float = 10.0) -> None:
        self.wait(sysid, lambda v: v.armed, f"vehicle {sysid} armed", timeout)

    def wait_disarmed(self, sysid: int, timeout: float = 60.0) -> None:
        self.wait(sysid, lambda v: v.heartbeat is not None and not v.armed, f"vehicle {sysid} disarmed", timeout)

    def wait_altitude(self, sysid: int, metres: float, timeout: float = 30.0, tolerance: float = 0.5) -> float:
        """Until the altitude above home is within ``tolerance`` of ``metres``; returns it."""
        got = self.wait(sysid, lambda v: (v.altitude,) if abs(v.altitude - metres) <= tolerance else None,
                        f"vehicle {sysid} at altitude {metres:g} +- {tolerance:g} m", timeout)  # fmt: skip
        return got[0]

    # ------------------------------------------------------------------ commands
    def command(self, sysid: int, command_id: int, *params: float, timeout: float = 3.0) -> int:
        """COMMAND_LONG (params 1..7, missing ones 0) resent every 0.5 s until its COMMAND_ACK; returns MAV_RESULT.
        IN_PROGRESS answers extend the wait; WaitTimeout if no final ACK within ``timeout``. PX4 acknowledges
        DO_SET_MODE twice, its MAVLink receiver ACCEPTED at once, then the commander with the real result: for a PX4
        vehicle the commander's (second) ACK is returned, or the first if no second one came within 1 s."""
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(params)}")
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        v = self._view(sysid)
        with self._lock:
            v.acks.pop(command_id, None)
        deadline = time.monotonic() + timeout
        confirmation = progress = 0
        while time.monotonic() < deadline:
            self.send(sysid, mavlink.MAVLink_command_long_message(sysid, 1, command_id, confirmation, *p))
            confirmation = min(confirmation + 1, 255)
            resend = time.monotonic() + _RESEND_S
            while time.monotonic() < min(resend, deadline):
                with self._lock:
                    results = list(v.acks.get(command_id, ()))
                final = [r for r in results if r != mavlink.MAV_RESULT_IN_PROGRESS]
                if final:
                    return self._commander_result(v, command_id, final)
                if len(results) > progress:  # a new IN_PROGRESS: the vehicle works on it; wait (do not resend)
                    progress = len(results)
                    resend = deadline = time.monotonic() + timeout
                time.sleep(0.01)
        raise WaitTimeout(f"COMMAND_ACK of {command_name(command_id)} from vehicle {sysid}", timeout,
                          self.describe(sysid))  # fmt: skip

    def _commander_result(self, v: VehicleView, command_id: int, final: list[int]) -> int:
        if command_id != mavlink.MAV_CMD_DO_SET_MODE or v.flavour.name != "PX4":
            return final[0]
        end = time.monotonic() + _SECOND_ACK_S
        while len(final) < 2 and time.monotonic() < end:
            time.sleep(0.01)
            with self._lock:
                final = [r for r in v.acks.get(command_id, ()) if r != mavlink.MAV_RESULT_IN_PROGRESS]
        return final[min(1, len(final) - 1)]

    def require(self, sysid: int, command_id: int, *params: float, what: str, timeout: float = 3.0) -> None:
        """command(), raising CommandRefused (with the vehicle's recent STATUSTEXTs) unless ACCEPTED."""
        result = self.command(sysid, command_id, *params, timeout=timeout)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            texts = self.statustexts(sysid)[-3:]
            raise CommandRefused(f"vehicle {sysid} refused {what}: {result_name(result)}; recent STATUSTEXT: {texts}; "
                                 f"{self.describe(sysid)}")  # fmt: skip

    def until_accepted(self, sysid: int, command_id: int, *params: float, what: str, timeout: float,
                       not_ready: Callable[[int, list[str]], bool]) -> None:  # fmt: skip
        """``command`` again every 0.5 s while the vehicle refuses it for now (``not_ready(result, texts said since
        the request)``), up to ``timeout``; CommandRefused at once for a refusal for good, or with the last refusal
        when time runs out, each with what the vehicle said (its STATUSTEXTs)."""
        ready.until_accepted(self, sysid, command_id, params, what, timeout, not_ready)

    def arm(self, sysid: int, force: bool = False, timeout: float = 30.0) -> None:
        """COMPONENT_ARM_DISARM, retried while the vehicle is not ready to arm (up to ``timeout``); CommandRefused
        with the vehicle's STATUSTEXTs if it refuses for good (not landed, mode not armable, ...)."""
        self.until_accepted(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0 if force else 0.0, what="arm",
                            timeout=timeout, not_ready=ready.arm_not_ready(self, sysid))  # fmt: skip

    def disarm(self, sysid: int, force: bool = False) -> None:
        self.require(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0, what="disarm")

    def set_mode(self, sysid: int, kind: ModeKind) -> None:
        """DO_SET_MODE to the vehicle's mode of this kind (OFFBOARD = PX4 Offboard / the companion-control mode)."""
        v = self._view(sysid)
        try:
            p2, p3 = v.flavour.set_mode_params(kind)
        except NoModeTable as exc:
            raise CommandRefused(str(exc)) from exc
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        self.require(sysid, mavlink.MAV_CMD_DO_SET_MODE, base, p2, p3, what=f"mode {kind.name}")

    def takeoff(self, sysid: int, altitude: float, timeout: float = 30.0) -> None:
        """Climb to ``altitude`` m above home the autopilot's way (PX4: MIS_TAKEOFF_ALT + NAV_TAKEOFF with NaN);
        TEMPORARILY_REJECTED (not armed yet, not ready) is retried up to ``timeout``, other refusals raise."""
        flavour = self._view(sysid).flavour
        try:
            cmd = flavour.takeoff_command(altitude)
        except NoModeTable as exc:
            raise CommandRefused(str(exc)) from exc
        for name, value in flavour.takeoff_params(altitude):
            self.set_param(sysid, name, value)
        later = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self.until_accepted(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, *cmd, what=f"takeoff to {altitude:g} m",
                            timeout=timeout, not_ready=lambda result, said: result == later)  # fmt: skip

    def land(self, sysid: int) -> None:
        """NAV_LAND where the vehicle is."""
        self.require(sysid, mavlink.MAV_CMD_NAV_LAND, what="land")

    def return_to_launch(self, sysid: int) -> None:
        self.require(sysid, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, what="return to launch")

    # ------------------------------------------------------------------ parameters
    def _param_answer(self, sysid: int, name: str, send: Callable[[], None], timeout: float) -> float:
        """Send (and resend every 0.5 s) until a PARAM_VALUE of ``name`` newer than the last one arrives."""
        v = self._view(sysid)
        with self._lock:
            old = v.params.get(name)
        seq0 = old.seq if old is not None else 0

        def answer(view: VehicleView) -> ParamValue | None:
            p = view.params.get(name)
            return p if p is not None and p.seq > seq0 else None

        what = f"PARAM_VALUE {name} from vehicle {sysid}"
        deadline = time.monotonic() + timeout
        while True:
            send()
            try:
                return self.wait(sysid, answer, what, min(_RESEND_S, max(0.0, deadline - time.monotonic()))).value
            except WaitTimeout:
                if time.monotonic() >= deadline:
                    raise WaitTimeout(what, timeout, self.describe(sysid)) from None

    def get_param(self, sysid: int, name: str, timeout: float = 5.0) -> float:
        """PARAM_REQUEST_READ by name; the value decoded the autopilot's way (PX4 integers bytewise)."""
        msg = mavlink.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1)
        return self._param_answer(sysid, name, lambda: self.send(sysid, msg), timeout)

    def set_param(self, sysid: int, name: str, value: float, timeout: float = 5.0) -> float:
        """PARAM_SET (with the parameter's own type, read first if unknown); returns the value the vehicle echoed.
        CommandRefused if it kept another value (out of range, read-only)."""
        v = self._view(sysid)
        with self._lock:
            known = v.params.get(name)
        if known is None:
            self.get_param(sysid, name, timeout)
            with self._lock:
                known = v.params[name]
        ptype = known.ptype
        msg = mavlink.MAVLink_param_set_message(sysid, 1, name.encode(), v.encode_param(value, ptype), ptype)
        got = self._param_answer(sysid, name, lambda: self.send(sysid, msg), timeout)
        if abs(got - value) > 1e-6 * max(1.0, abs(value)):
            texts = self.statustexts(sysid)[-2:]
            raise CommandRefused(f"vehicle {sysid} kept {name} = {got:g} instead of {value:g}; recent STATUSTEXT: "
                                 f"{texts}")  # fmt: skip
        return got

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(1.0)
        self.sock.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
