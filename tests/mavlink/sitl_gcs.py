"""A small ground station written with pymavlink (real UDP sockets), for the SITL tests, and port helpers."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from proc_helpers import PATIENCE
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.statustext import StatustextAssembler
from flycam_sitl.testing.ports import fleet_ports as kit_fleet_ports
from flycam_sitl.testing.waiting import WaitTimeout, wait_until

POS_YAW_MASK = 2552  # MAVSDK's position + yaw
VEL_YAW_MASK = 2503  # MAVSDK's velocity + yaw
POS_VEL_YAW_MASK = 2496


def fleet_ports(n: int) -> dict[str, int]:
    """Free ports for a fleet of n vehicles under the addressing rule (base, gcs, api/gcs local bases): the test
    kit's, as FleetConfig keyword arguments."""
    return kit_fleet_ports(n).as_dict()


def wait(pred: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
    """The kit's wait (flycam_sitl.testing.waiting): ``pred``'s first truthy value, else AssertionError naming
    ``what`` after ``PATIENCE * timeout`` wall s (a bound on a hang: the timeouts are written for a quiet machine,
    proc_helpers.PATIENCE; the SITL tests catch it where a silence is the expected answer)."""
    try:
        return wait_until(pred, PATIENCE * timeout, what, lambda: "(not met)")
    except WaitTimeout:
        raise AssertionError(f"timeout waiting for {what} ({PATIENCE * timeout:g} s)") from None


def flood(send: Callable[[bytes], Any], datagrams: list[bytes], received: Callable[[], int]) -> None:
    """Send every datagram, flow-controlled on the outcome: every 100, wait until the vehicle has read all but 100
    (``received()`` counts its datagrams in since the start), so the kernel never holds more than its receive buffer
    takes and drops nothing a starved vehicle has not read yet; at the end, wait until it has read them all. Each
    wait is bounded (a hang, not a speed: ``PATIENCE`` x 5 s); what the vehicle did not read by then is left to the
    test's counts."""
    in0 = received()
    for k, d in enumerate(datagrams):
        send(d)
        if k % 100 == 99:
            deadline = time.monotonic() + 5.0 * PATIENCE
            while received() - in0 < k - 100 and time.monotonic() < deadline:
                time.sleep(0.001)
    deadline = time.monotonic() + 5.0 * PATIENCE
    while received() - in0 < len(datagrams) - 10 and time.monotonic() < deadline:
        time.sleep(0.01)


class MockGCS:
    """Listens on one UDP port like ``udpin://127.0.0.1:PORT``; answers every vehicle from that socket."""

    def __init__(self, port: int, sysid: int = 245, compid: int = 190, key: bytes | None = None,
                 heartbeat: bool = True) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            self.mav.signing.allow_unsigned_callback = lambda mav, mid: True  # a test client reads anything
        self.addr: dict[int, tuple[str, int]] = {}
        self.last: dict[tuple[int, str], Any] = {}
        self.counts: dict[tuple[int, str], int] = defaultdict(int)
        self.first_seen: dict[tuple[int, str], float] = {}
        self.statustext: dict[int, list[str]] = defaultdict(list)  # whole texts (chunks reassembled)
        self._chunks: dict[int, StatustextAssembler] = defaultdict(StatustextAssembler)
        self.acks: list[Any] = []
        self.params: dict[int, dict[str, Any]] = defaultdict(dict)
        self.messages: list[Any] = []
        self.keep: set[str] = set()  # message types to keep in self.messages
        self.gcs_heartbeat = heartbeat  # a MAV_TYPE_GCS HEARTBEAT at 1 Hz (PX4 sends STATUSTEXT only to a GCS)
        self.bad = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._streams: dict[int, Callable[[], Any]] = {}
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._rx.start()
        self._tx = threading.Thread(target=self._stream, daemon=True)
        self._tx.start()

    # ------------------------------------------------------------ receive
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            msgs = self.mav.parse_buffer(data) or []
            now = time.monotonic()
            with self._lock:
                for m in msgs:
                    t = m.get_type()
                    if t == "BAD_DATA":
                        self.bad += 1
                        continue
                    sid = m.get_srcSystem()
                    if sid not in self.addr and self.gcs_heartbeat:
                        self._send_heartbeat(addr)
                    self.addr[sid] = addr
                    key = (sid, t)
                    self.last[key] = m
                    self.counts[key] += 1
                    self.first_seen.setdefault(key, now)
                    if t == "STATUSTEXT":
                        if (text := self._chunks[sid].add(m)) is not None:
                            self.statustext[sid].append(text)
                    elif t == "COMMAND_ACK":
                        self.acks.append(m)
                    elif t == "PARAM_VALUE":
                        self.params[sid][m.param_id] = m
                    if t in self.keep:
                        m._rx_monotonic = now  # arrival time (wall clock, monotonic)
                        self.messages.append(m)

    def get(self, sysid: int, mtype: str) -> Any:
        with self._lock:
            return self.last.get((sysid, mtype))

    def count(self, sysid: int, mtype: str) -> int:
        with self._lock:
            return self.counts.get((sysid, mtype), 0)

    def wait(self, pred: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
        return wait(pred, timeout, what)

    def wait_heartbeat(self, sysid: int, timeout: float = 10.0) -> Any:
        """The first HEARTBEAT of sysid that says its preflight checks passed (system_status not UNINIT)."""
        def ready() -> Any:
            hb = self.get(sysid, "HEARTBEAT")
            return hb if hb is not None and hb.system_status != 0 else None

        return self.wait(ready, timeout, f"heartbeat of {sysid}")

    def _send_heartbeat(self, addr: tuple[str, int]) -> None:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
        buf = hb.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        try:
            self.sock.sendto(buf, addr)
        except OSError:
            pass

    def offboard(self, sysid: int, settle: float = 2.0) -> bool:
        """DO_SET_MODE OFFBOARD accepted and the vehicle switched (PX4 accepts without switching when no stream);
        the switch shows in the next 1 Hz HEARTBEAT, so it is waited for up to ``settle`` s."""
        return self.set_mode(sysid, 6) == 0 and self.mode_within(sysid, 0x60000, settle)

    def mode_within(self, sysid: int, custom_mode: int, timeout: float = 3.0) -> bool:
        """Whether a HEARTBEAT of sysid shows ``custom_mode`` within ``timeout`` s (PX4's HEARTBEAT comes at 1 Hz:
        a mode change shows in the next one, not at once)."""
        deadline = time.monotonic() + timeout
        while self.mode(sysid) != custom_mode:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def wait_mode(self, sysid: int, custom_mode: int, timeout: float = 5.0) -> None:
        """Until a HEARTBEAT of sysid shows ``custom_mode``; AssertionError naming the mode last seen."""
        if not self.mode_within(sysid, custom_mode, timeout):
            raise AssertionError(f"timeout waiting for mode {custom_mode:#x} of {sysid}: last {self.mode(sysid):#x}")

    # --------------------------------------------------------------- send
    def send(self, sysid: int, msg: Any) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sock.sendto(buf, self.addr[sysid])

    def send_raw(self, sysid: int, data: bytes) -> None:
        self.sock.sendto(data, self.addr[sysid])

    def upload_items(self, sysid: int, items: list[Any], mission_type: int = 0, timeout: float = 10.0) -> int:
        """The MAVLink mission protocol's upload of ``items`` (MISSION_ITEM_INT) of ``mission_type``: MISSION_COUNT,
        answer every MISSION_REQUEST_INT (each of that type); the MISSION_ACK result."""
        self.keep |= {"MISSION_REQUEST_INT", "MISSION_ACK"}
        with self._lock:
            self.messages.clear()
        self.send(sysid, mavlink.MAVLink_mission_count_message(sysid, 1, len(items), mission_type))
        sent: set[int] = set()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                msgs = list(self.messages)
            for m in msgs:
                if m.get_type() == "MISSION_ACK":
                    assert m.mission_type == mission_type, m
                    return int(m.type)
                if m.get_type() == "MISSION_REQUEST_INT" and m.seq not in sent:
                    assert m.mission_type == mission_type, m
                    sent.add(m.seq)
                    self.send(sysid, items[m.seq])
            time.sleep(0.01)
        raise AssertionError(f"upload of {len(items)} items (mission type {mission_type}) timed out")

    def command(self, sysid: int, cmd: int, *params: float, timeout: float = 2.0, target: int | None = None) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        with self._lock:
            self.acks.clear()
        msg = mavlink.MAVLink_command_long_message(sysid if target is None else target, 1, cmd, 0, *p)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send(sysid, msg)
            t_resend = time.monotonic() + 0.5
            while time.monotonic() < min(t_resend, deadline):
                with self._lock:
                    got = [int(a.result) for a in self.acks if a.command == cmd and a.get_srcSystem() == sysid]
                if got:
                    return self._commander_result(sysid, cmd, got)
                time.sleep(0.01)
        raise AssertionError(f"no COMMAND_ACK for {cmd} from {sysid}")

    def _commander_result(self, sysid: int, cmd: int, got: list[int]) -> int:
        """PX4 ACKs DO_SET_MODE twice: its MAVLink receiver ACCEPTED at once, then the commander's result (ms later):
        for a PX4 vehicle the second ACK (waited for up to 1 s), else the first."""
        hb = self.get(sysid, "HEARTBEAT")
        if cmd != mavlink.MAV_CMD_DO_SET_MODE or hb is None or hb.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            return got[0]
        end = time.monotonic() + 1.0
        while len(got) < 2 and time.monotonic() < end:
            time.sleep(0.01)
            with self._lock:
                got = [int(a.result) for a in self.acks if a.command == cmd and a.get_srcSystem() == sysid]
        return got[min(1, len(got) - 1)]

    def arm(self, sysid: int, arm: bool = True, force: bool = False) -> int:
        return self.command(sysid, 400, 1.0 if arm else 0.0, 21196.0 if force else 0.0)

    def set_mode(self, sysid: int, main: int, sub: int = 0) -> int:
        return self.command(sysid, 176, 1.0, float(main), float(sub))

    def position_target(self, sysid: int, mask: int, pos: tuple[float, float, float] = (0, 0, 0),
                        vel: tuple[float, float, float] = (0, 0, 0), yaw: float = 0.0, yaw_rate: float = 0.0,
                        frame: int = 1, target: int | None = None) -> Any:  # fmt: skip
        return mavlink.MAVLink_set_position_target_local_ned_message(
            0, sysid if target is None else target, 1, frame, mask, *pos, *vel, 0.0, 0.0, 0.0, yaw, yaw_rate
        )

    def stream(self, sysid: int, factory: Callable[[], Any] | None) -> None:
        """Send factory() to sysid at 20 Hz (None stops)."""
        with self._lock:
            if factory is None:
                self._streams.pop(sysid, None)
            else:
                self._streams[sysid] = factory

    def _stream(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            with self._lock:
                items = list(self._streams.items())
                addrs = set(self.addr.values())
            if self.gcs_heartbeat and time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 1.0
                for addr in addrs:
                    self._send_heartbeat(addr)
            for sid, f in items:
                try:
                    self.send(sid, f())
                except (OSError, KeyError):
                    pass
            time.sleep(0.05)

    def local(self, sysid: int) -> tuple[float, float, float]:
        m = self.get(sysid, "LOCAL_POSITION_NED")
        return (m.x, m.y, m.z) if m is not None else (math.nan, math.nan, math.nan)

    def mode(self, sysid: int) -> int:
        hb = self.get(sysid, "HEARTBEAT")
        return -1 if hb is None else int(hb.custom_mode)

    def armed(self, sysid: int) -> bool:
        hb = self.get(sysid, "HEARTBEAT")
        return hb is not None and bool(hb.base_mode & 128)

    def close(self) -> None:
        self._stop.set()
        self._rx.join(1)
        self._tx.join(1)
        self.sock.close()
