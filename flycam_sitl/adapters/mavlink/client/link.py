"""Connection to one autopilot and the telemetry a formation agent reads from it.

URLs are pymavlink's: ``udpin:127.0.0.1:14540`` (listen where a PX4 instance sends its onboard/API link),
``udpout:HOST:14580`` (talk first; the autopilot answers the address we send from), ``tcp:HOST:5760``,
``/dev/ttyUSB0,921600`` (serial). The agent identifies itself as an onboard computer (MAV_COMP_ID_ONBOARD_COMPUTER)
and sends a HEARTBEAT every second, which also lets an autopilot that waits for a client start streaming.
"""

from __future__ import annotations

import logging
import math
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client import fast_rx
from flycam_sitl.adapters.mavlink.client.clock import VehicleClock
from flycam_sitl.adapters.mavlink.client.flavour import PX4, Flavour, LandedState, ModeKind, flavour_for
from flycam_sitl.adapters.mavlink.client.setpoint_stream import SetpointStream
from flycam_sitl.adapters.mavlink.signing import SigningConfig
from flycam_sitl.adapters.mavlink.statustext import StatustextAssembler
from flycam_sitl.core.so3 import quat_to_R_one

log = logging.getLogger(__name__)

os.environ.setdefault("MAVLINK20", "1")

SOURCE_SYSTEM = 250  # not 255 (some stacks treat 255 as "the GCS") and not an autopilot id
SOURCE_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
F64 = npt.NDArray[np.float64]
#: PX4's "Using default takeoff altitude: 2.5 m" (a NaN NAV_TAKEOFF), our SITL's and ArduPilot-style "Takeoff to 7.0 m"
_TAKEOFF_ALT_TEXT = re.compile(r"(?:takeoff altitude:|takeoff to)\s*(-?[0-9]+(?:\.[0-9]+)?)\s*m", re.IGNORECASE)
_HEARTBEAT, _LPN, _AQ, _IMU, _EXT_SYS = fast_rx.HOT_IDS
# the runs _handle_hot slices out of the unpacked fields (wire order: all of them 4-byte, in declaration order)
assert [fast_rx.INDEX[_LPN][n] - fast_rx.INDEX[_LPN]["x"] for n in ("x", "y", "z", "vx", "vy", "vz")] == [*range(6)]
assert [fast_rx.INDEX[_AQ][n] - fast_rx.INDEX[_AQ]["q1"]
        for n in ("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed")] == [*range(7)]  # fmt: skip
WAIT_SLICE_S = 0.05  # longest single wait for a datagram in poll() (a datagram ends it at once; heartbeats at 1 Hz)


def _bind_loopback(conn: object, url: str) -> None:
    """A ``udpout:`` link to a loopback address answers on a loopback port too (pymavlink leaves the socket unbound,
    so the first send would bind it to 0.0.0.0: every socket stays on 127.0.0.1 unless asked)."""
    kind, _, rest = url.partition(":")
    host = rest.rpartition(":")[0]
    if kind in ("udpout", "udp-out") and (host.startswith("127.") or host == "localhost"):
        port = getattr(conn, "port", None)
        if port is not None:
            port.bind(("127.0.0.1", 0))


@dataclass
class Telemetry:
    """Newest values from the vehicle (local NED frame of the autopilot, SI units)."""

    t: float = 0.0  # time of the newest LOCAL_POSITION_NED, s: UTC once synced, else continued boot time (clock.py)
    on_team_clock: bool = False  # ``t`` is on the team clock (UTC from SYSTEM_TIME)
    t_ms: int = 0  # its raw time_boot_ms (restarts at a reboot)
    t_boot: float = 0.0  # its time in the current boot, s
    x: F64 = field(default_factory=lambda: np.zeros(3))
    v: F64 = field(default_factory=lambda: np.zeros(3))
    q: F64 = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    omega: F64 = field(default_factory=lambda: np.zeros(3))
    have_position: bool = False
    have_attitude: bool = False
    armed: bool = False
    custom_mode: int = 0
    autopilot: int = 0
    flavour: Flavour = PX4  # from HEARTBEAT.autopilot (flavour.flavour_for)
    landed_state: LandedState = LandedState.UNDEFINED  # EXTENDED_SYS_STATE
    home_lat_lon_alt: tuple[float, float, float] | None = None
    home_local: F64 | None = None
    last_heartbeat_wall: float = 0.0
    statustext: list[str] = field(default_factory=list)
    announced_takeoff_alt: float | None = None  # m: a take-off altitude the autopilot announced (STATUSTEXT)

    @property
    def mode(self) -> ModeKind:
        """Kind of the current flight mode (compare this, not names)."""
        return self.flavour.kind(self.custom_mode)

    @property
    def mode_name(self) -> str:
        """The autopilot's own short name of the mode, for logs (PX4: HOLD, TAKEOFF, OFFBOARD, ...)."""
        return self.flavour.mode_name(self.custom_mode)

    @property
    def R(self) -> F64:  # noqa: N802
        """Body-to-NED rotation of ``q`` (core.so3.quat_to_R_one: bit for bit quat_to_R, cheaper for one)."""
        return quat_to_R_one(self.q)

    @property
    def yaw(self) -> float:
        w, x, y, z = self.q
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class VehicleLink:
    """One autopilot over one MAVLink connection. Not thread-safe: one loop owns it."""

    def __init__(self, url: str, sysid: int | None = None, signing_key: bytes | None = None) -> None:
        """``signing_key``: sign every frame (MAVLink 2 signing) and drop unsigned or wrongly signed ones (counted
        in ``bad``), as a vehicle started with ``--signing-key`` does."""
        self.url = url
        self.want_sysid = sysid
        self.conn = mavutil.mavlink_connection(
            url, source_system=SOURCE_SYSTEM, source_component=SOURCE_COMPONENT, autoreconnect=True
        )
        self.conn.mav.robust_parsing = True
        if signing_key is not None:
            SigningConfig(signing_key).apply(self.conn.mav)
        _bind_loopback(self.conn, url)
        self.sysid: int | None = None
        self.compid = 1
        self.tm = Telemetry()
        self._texts = StatustextAssembler()  # long STATUSTEXTs come in chunks
        self.clock = VehicleClock()
        self.acks: dict[int, int] = {}  # command -> newest MAV_RESULT
        self.params: dict[str, float] = {}
        self._next_hb = 0.0
        self._t_us = -1.0
        self.bad = 0
        self._udp = fast_rx.UdpReader(self.conn)
        self.stream = SetpointStream()  # the setpoints sent (control.send_setpoint) and repeated (agent/repeater.py)

    def close(self) -> None:
        self.stream.stop()
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def fileno(self) -> int | None:
        port = getattr(self.conn, "port", None)
        fd = getattr(port, "fileno", None)
        return fd() if callable(fd) else None

    # ------------------------------------------------------------------ I/O
    def heartbeat_due(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            try:
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                )
            except OSError as exc:  # udpout before the peer exists, or network down
                log.debug("heartbeat send failed: %s", exc)

    def poll(self, timeout: float = 0.0) -> int:
        """Handle every pending message (waiting up to ``timeout`` s for the first); returns how many arrived."""
        n = 0
        deadline = time.monotonic() + timeout
        while True:
            self.heartbeat_due(time.monotonic())
            try:
                got = self._receive()
            except (OSError, ValueError) as exc:
                self.bad += 1
                log.debug("receive error: %s", exc)
                got = 0
            if got:
                n += got
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0 or n:
                return n  # drained: return at once so the caller reacts to fresh telemetry without delay
            self._wait(min(remaining, WAIT_SLICE_S))

    def _receive(self) -> int:
        """Handle the next datagram's messages (pymavlink: the next message); how many (0: nothing waiting). The
        hot telemetry is decoded by :mod:`.fast_rx` (message for message pymavlink's decode), the rest by pymavlink
        as it always was; pymavlink's per-connection bookkeeping of messages (``conn.messages``, loss counts) then
        misses the hot kinds, which nothing here reads."""
        if self._udp.usable:
            data = self._udp.recv()
            if not data:
                return 0
            flat = fast_rx.decode_flat(data)
            if flat is not None:
                if self.sysid is None:  # still looking for the vehicle: what pymavlink's messages go through
                    for f in flat:
                        self._handle(fast_rx.message(f))
                else:
                    for f in flat:
                        self._handle_hot(f)
                return len(flat)
            # every message of the datagram, in order: what pymavlink's recv_msg calls give one by one (it parses one
            # message per call and keeps the rest buffered, which would send the next datagrams through it too)
            parsed = self.conn.mav.parse_buffer(data) or []
            for msg in parsed:
                self.conn.post_message(msg)
                self._handle(msg)
            return len(parsed)
        else:
            msg = self.conn.recv_match(blocking=False)
        if msg is None:
            return 0
        self._handle(msg)
        return 1

    def _wait(self, timeout: float) -> None:
        import select

        fd = self.fileno()
        if fd is None:  # no descriptor to wait on (a link pymavlink cannot select): poll every 10 ms
            time.sleep(min(timeout, 0.01))
            return
        try:
            select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)

    def _handle(self, msg: mavlink.MAVLink_message | fast_rx.HotMessage) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.bad += 1
            return
        if not self._from_vehicle(msg, mtype):
            return
        tm = self.tm
        now = time.monotonic()
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg.base_mode, msg.custom_mode, msg.autopilot, now)
        elif mtype == "LOCAL_POSITION_NED":
            self._on_position(msg.time_boot_ms, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz), now)
        elif mtype == "ATTITUDE_QUATERNION":
            self._on_attitude(msg.time_boot_ms, (msg.q1, msg.q2, msg.q3, msg.q4),
                              (msg.rollspeed, msg.pitchspeed, msg.yawspeed), now)  # fmt: skip
        elif mtype == "SYSTEM_TIME":
            # UTC and boot time of one instant: the team's clock (timebase.py)
            self.clock.system_time(msg.time_boot_ms, msg.time_unix_usec, now)
        elif mtype in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            self.clock.update(msg.time_boot_ms / 1000.0, now)
        elif mtype == "HIGHRES_IMU":
            self._on_imu(msg.time_usec, now)
        elif mtype == "EXTENDED_SYS_STATE":
            tm.landed_state = LandedState.of(int(msg.landed_state))
        elif mtype == "HOME_POSITION":
            tm.home_lat_lon_alt = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            tm.home_local = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
        elif mtype == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
        elif mtype == "PARAM_VALUE":
            self.params[str(msg.param_id).rstrip("\x00")] = float(msg.param_value)
        elif mtype == "STATUSTEXT":
            text = self._texts.add(msg)
            if text is None:
                return
            tm.statustext.append(text)
            del tm.statustext[:-20]
            said = _TAKEOFF_ALT_TEXT.search(text)
            if said is not None:
                tm.announced_takeoff_alt = float(said.group(1))
            log.info("vehicle %d: %s", self.sysid, text)

    def _from_vehicle(self, msg: mavlink.MAVLink_message | fast_rx.HotMessage, mtype: str) -> bool:
        """Whether ``msg`` comes from our autopilot; the first autopilot HEARTBEAT (compid 1, ``sysid`` if given)
        picks it."""
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.sysid is None:
            if mtype != "HEARTBEAT" or comp != 1 or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return False
            if self.want_sysid is not None and src != self.want_sysid:
                return False
            self.sysid, self.compid = src, comp
            log.info("vehicle sysid %d found on %s (autopilot %d)", src, self.url, msg.autopilot)
        return bool(src == self.sysid and comp == self.compid)

    def _handle_hot(self, f: fast_rx.Flat) -> None:
        """:meth:`_handle` of one :func:`fast_rx.decode_flat` frame once the vehicle is known: the same handlers,
        fed from the unpacked fields without a message object."""
        mid, src, comp, vals = f
        if src != self.sysid or comp != self.compid:
            return
        now = time.monotonic()
        ix = fast_rx.INDEX[mid]
        if mid == _LPN:
            k = ix["x"]
            self._on_position(vals[ix["time_boot_ms"]], vals[k : k + 6], now)
        elif mid == _AQ:
            k = ix["q1"]
            self._on_attitude(vals[ix["time_boot_ms"]], vals[k : k + 4], vals[k + 4 : k + 7], now)
        elif mid == _IMU:
            self._on_imu(vals[ix["time_usec"]], now)
        elif mid == _HEARTBEAT:
            self._on_heartbeat(vals[ix["base_mode"]], vals[ix["custom_mode"]], vals[ix["autopilot"]], now)
        elif mid == _EXT_SYS:
            self.tm.landed_state = LandedState.of(int(vals[ix["landed_state"]]))

    def _on_heartbeat(self, base_mode: int, custom_mode: int, autopilot: int, now: float) -> None:
        tm = self.tm
        tm.armed = bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        tm.custom_mode = int(custom_mode)
        if tm.autopilot != int(autopilot) or tm.last_heartbeat_wall == 0.0:
            tm.autopilot, tm.flavour = int(autopilot), flavour_for(int(autopilot))
        tm.last_heartbeat_wall = now

    def _on_attitude(self, time_boot_ms: int, quat: Sequence[float], rates: Sequence[float], now: float) -> None:
        tm = self.tm
        q = np.array(quat, dtype=np.float64)
        # np.linalg.norm's own sqrt(q.dot(q)), without its wrapper
        norm = math.sqrt(q.dot(q)) if all(map(math.isfinite, quat)) else math.nan
        if 0.5 < norm < 1.5:
            tm.q = q / norm
            tm.omega = np.array(rates, dtype=np.float64)
            tm.have_attitude = True
            self.clock.update(time_boot_ms / 1000.0, now)

    def _on_imu(self, time_usec: int, now: float) -> None:
        # microsecond stamp of the same instant as a position stamped in whole ms: refine the position's time
        tm = self.tm
        t_us = time_usec * 1e-6
        self._t_us = t_us
        self.clock.update(t_us, now)
        if tm.have_position and -1e-3 < t_us * 1000.0 - tm.t_ms < 1.0:
            tm.t_boot = t_us
            tm.t = self.clock.continued(t_us)

    def _on_position(self, time_boot_ms: int, vals: Sequence[float], now: float) -> None:
        tm = self.tm
        if all(math.isfinite(v) for v in vals):
            tm.x = np.array(vals[:3], dtype=np.float64)
            tm.v = np.array(vals[3:], dtype=np.float64)
            tm.t_ms = int(time_boot_ms)
            t = tm.t_ms / 1000.0 + 0.0005  # centre of the millisecond (refined by HIGHRES_IMU)
            if -1e-3 < self._t_us * 1000.0 - tm.t_ms < 1.0:
                t = self._t_us
            tm.have_position = True
            self.clock.update(t, now)
            tm.t_boot, tm.t = t, self.clock.continued(t)
            tm.on_team_clock = self.clock.team.valid

    # ------------------------------------------------------------ discovery
    def wait_vehicle(self, timeout: float = 30.0, need_position: bool = True) -> None:
        """Block until the autopilot's heartbeat (and, by default, its local position and attitude) arrived."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.poll(0.05)
            if self.sysid is not None and (not need_position or (self.tm.have_position and self.tm.have_attitude)):
                return
        what = "heartbeat" if self.sysid is None else "LOCAL_POSITION_NED / ATTITUDE_QUATERNION"
        raise TimeoutError(f"no {what} from a vehicle on {self.url} within {timeout:g} s")

    def poll_until(self, done: Callable[[], bool], vehicle_s: float) -> bool:
        """Poll until ``done()``, for up to ``vehicle_s`` of the *vehicle's* time (a SITL slowed by a loaded machine
        takes that much more wall time; its streams come at rates of its time) or until the link was silent that
        long (wall); whether ``done()``. Needs the clock started (a first stamp)."""
        deadline = self.clock.now(time.monotonic()) + vehicle_s
        while not done() and self.clock.now(time.monotonic()) < deadline and self.link_age() < vehicle_s:
            self.poll(0.05)
        return done()

    def link_age(self, now: float | None = None) -> float:
        """Wall seconds since the newest position/attitude stamp (inf before the first)."""
        if not self.clock.valid:
            return math.inf
        return (time.monotonic() if now is None else now) - self.clock.last_wall
