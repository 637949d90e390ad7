"""A ground station's view of many vehicles: one UDP socket per GCS port, each vehicle's own estimate as it reports it.

What a GCS (QGroundControl, MAVProxy) sees of a fleet: every vehicle of a MAVLink network sends its GCS link to one port
(``udpin:HOST:PORT``, one network per block of 250 vehicles: adapters/mavlink/addressing.py). :class:`GcsLinks` binds
those ports, answers every vehicle from the port it heard it on with a 1 Hz HEARTBEAT as MAV_TYPE_GCS (a PX4 link then
keeps sending to it, as to any client that speaks: docs/mavlink.md), and keeps per vehicle (:class:`GcsVehicle`) its
HEARTBEAT (autopilot, armed) and its newest GLOBAL_POSITION_INT (the autopilot's own position and velocity estimate)
turned into the mission frame (NED around the geographic origin, the one geodesy of :mod:`geo`), stamped with the
vehicle's clock (:mod:`clock`): on the team clock (UTC) once its SYSTEM_TIME came, as an agent stamps its own vehicle's
state, and on its boot clock continued across reboots until then. :meth:`GcsLinks.set_rate` asks one vehicle for
GLOBAL_POSITION_INT at a rate (SET_MESSAGE_INTERVAL, fire and forget; 0 Hz: its default). Only frames of component 1
(the autopilot) count; anything unparsable is counted in ``bad`` and dropped.

A GCS link carries ~46 messages/s per PX4 vehicle and the bridge reads two kinds: a datagram of valid unsigned frames
(batch_decode.split_frames: magic, length and CRC of every frame) has only its HEARTBEAT, GLOBAL_POSITION_INT and
SYSTEM_TIME frames unpacked (pymavlink's own struct unpacker, zero-extended as pymavlink does); any other datagram
(signed, truncated, junk) goes through pymavlink's parser, which decides and counts.
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_decode import payload_of, split_frames
from flycam_sitl.adapters.mavlink.batch_payload import layout
from flycam_sitl.adapters.mavlink.client.clock import VehicleClock
from flycam_sitl.adapters.mavlink.geo import latlon_to_offset
from flycam_sitl.adapters.mavlink.signing import SigningConfig

os.environ.setdefault("MAVLINK20", "1")

F64 = npt.NDArray[np.float64]
GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER, as QGroundControl
HEARTBEAT_PERIOD_S = 1.0
AUTOPILOT_COMPID = 1

Address = tuple[str, int]

_READ = {int(mavlink.MAVLINK_MSG_ID_HEARTBEAT): mavlink.MAVLink_heartbeat_message,
         int(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT): mavlink.MAVLink_global_position_int_message,
         int(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME): mavlink.MAVLink_system_time_message}  # fmt: skip
_LAYOUTS = {mid: layout(cls) for mid, cls in _READ.items()}
_NAMES = {mid: tuple(f.name for f in lay.fields) for mid, lay in _LAYOUTS.items()}
#: CRC_EXTRA of every message of the dialect: split_frames checks every frame of a datagram
_EXTRAS = {int(mid): bytes([cls.crc_extra]) for mid, cls in mavlink.mavlink_map.items()}


def read_frames(data: bytes) -> list[tuple[str, int, int, Any]] | None:
    """(type, sysid, compid, fields) of the HEARTBEAT, GLOBAL_POSITION_INT and SYSTEM_TIME frames of one datagram of
    valid unsigned frames (the others skipped), or None for any other datagram (pymavlink's parser then reads it)."""
    frames = split_frames(data, _EXTRAS)
    if frames is None:
        return None
    out = []
    for f in frames:
        cls = _READ.get(f.msg_id)
        if cls is None:
            continue
        v2 = f.payload - f.start == 10
        src, comp = (data[f.start + 5], data[f.start + 6]) if v2 else (data[f.start + 3], data[f.start + 4])
        values = cls.unpacker.unpack(payload_of(data, f, _LAYOUTS))
        out.append((cls.msgname, src, comp, SimpleNamespace(**dict(zip(_NAMES[f.msg_id], values, strict=True)))))
    return out


@dataclass
class GcsVehicle:
    """One vehicle as the ground station sees it (``block``: the GCS port's index; ``x``/``v`` mission-frame NED)."""

    block: int
    sysid: int
    address: Address
    autopilot: int = 0
    armed: bool = False
    last_heartbeat_wall: float = 0.0
    clock: VehicleClock = field(default_factory=VehicleClock)
    t: float = -1.0  # the vehicle time of the newest position (continued), -1 before the first
    position_wall: float = 0.0  # time.monotonic() of its arrival
    x: F64 = field(default_factory=lambda: np.zeros(3))
    v: F64 = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    relative_alt: float = 0.0  # m above home
    positions: int = 0  # GLOBAL_POSITION_INT received

    @property
    def q(self) -> F64:
        """Attitude as a yaw-only quaternion (the heading of GLOBAL_POSITION_INT; a GCS needs no more)."""
        return np.array([math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)])


class GcsLinks:
    """Listen on ``ports`` (one per MAVLink network) of ``host`` as a ground station; ``geo_origin`` (lat, lon deg,
    alt m AMSL) is the mission frame's origin; ``signing_key``: sign what we send, accept their signed frames."""

    def __init__(self, ports: list[int], geo_origin: tuple[float, float, float], host: str = "127.0.0.1",
                 signing_key: bytes | None = None) -> None:  # fmt: skip
        self.geo_origin = geo_origin
        self.socks: list[socket.socket] = []
        try:
            for port in ports:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.socks.append(s)
                s.bind((host, int(port)))
                s.setblocking(False)
        except OSError:
            self.close()
            raise
        self.mavs = [mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID) for _ in self.socks]
        for mav in self.mavs:
            mav.robust_parsing = True
            if signing_key is not None:
                SigningConfig(signing_key).apply(mav)
        self.signed = signing_key is not None
        self.vehicles: dict[tuple[int, int], GcsVehicle] = {}  # (block, sysid) -> vehicle
        self.bad = 0
        self._next_hb = 0.0

    def close(self) -> None:
        for s in self.socks:
            s.close()
        self.socks = []

    def __enter__(self) -> GcsLinks:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def expect(self, block: int, sysid: int, address: Address) -> None:
        """A vehicle known before it is heard (``fly`` knows every GCS socket): our heartbeats reach it at once, so a
        link that answers only the clients that spoke to it (as PX4 does) sends to us too."""
        key = (int(block), int(sysid))
        if key not in self.vehicles:
            self.vehicles[key] = GcsVehicle(int(block), int(sysid), address)
        self._next_hb = 0.0

    # ------------------------------------------------------------------ receiving
    def poll(self, timeout: float) -> list[GcsVehicle]:
        """Read what arrived within ``timeout`` s; returns the vehicles with a new position (each once)."""
        if not self.socks:
            return []
        ready, _, _ = select.select(self.socks, [], [], max(timeout, 0.0))
        fresh: dict[tuple[int, int], GcsVehicle] = {}
        for s in ready:
            block = self.socks.index(s)
            for _ in range(256):  # a flood on one port cannot hold the loop
                try:
                    data, addr = s.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self.bad += 1
                    break
                self._datagram(block, data, addr, fresh)
        self._heartbeats(time.monotonic())
        return list(fresh.values())

    def _datagram(self, block: int, data: bytes, addr: Address, fresh: dict[tuple[int, int], GcsVehicle]) -> None:
        msgs = None if self.signed else read_frames(data)  # signed links: pymavlink checks every signature
        if msgs is None:
            msgs = self._parse(block, data)
        now = time.monotonic()
        for kind, src, comp, m in msgs:
            if kind == "BAD_DATA":
                self.bad += 1
                continue
            if comp != AUTOPILOT_COMPID:
                continue
            key = (block, src)
            if kind == "HEARTBEAT":
                if m.type == mavlink.MAV_TYPE_GCS:
                    continue
                veh = self.vehicles.get(key)
                if veh is None:
                    veh = self.vehicles[key] = GcsVehicle(block, key[1], addr)
                veh.address = addr
                veh.autopilot = int(m.autopilot)
                veh.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                veh.last_heartbeat_wall = now
            elif kind == "GLOBAL_POSITION_INT":
                veh = self.vehicles.get(key)
                if veh is not None and self._position(veh, m, now):
                    fresh[key] = veh
            elif kind == "SYSTEM_TIME":
                veh = self.vehicles.get(key)
                if veh is not None:  # its UTC: its positions are stamped on the team clock from then on
                    veh.clock.system_time(m.time_boot_ms, m.time_unix_usec, now)

    def _parse(self, block: int, data: bytes) -> list[tuple[str, int, int, Any]]:
        """pymavlink's reading of a datagram (signed frames, junk): (type, sysid, compid, message) of each."""
        mav = self.mavs[block]
        # one datagram is one parse: a truncated frame must not glue onto the next datagram
        mav.buf, mav.buf_index, mav.have_prefix_error = bytearray(), 0, False
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a listener must survive any datagram
            return [("BAD_DATA", 0, 0, None)]
        return [(m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m) for m in msgs]

    def _position(self, veh: GcsVehicle, m: Any, now: float) -> bool:
        lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
        values = (lat, lon, alt, m.vx, m.vy, m.vz, m.relative_alt)
        if not all(math.isfinite(float(v)) for v in values) or abs(lat) > 90.0 or abs(lon) > 180.0:
            self.bad += 1
            return False
        veh.clock.update(m.time_boot_ms * 1e-3, now)
        t = veh.clock.continued(m.time_boot_ms * 1e-3)
        if t <= veh.t:
            return False  # a stamp already held (or older)
        lat0, lon0, alt0 = self.geo_origin
        north, east = latlon_to_offset(lat0, lon0, lat, lon)
        veh.x = np.array([float(north), float(east), alt0 - alt])
        veh.v = np.array([m.vx, m.vy, m.vz], dtype=np.float64) * 0.01
        veh.yaw = math.radians(m.hdg * 0.01) if m.hdg != 65535 else veh.yaw
        veh.relative_alt = m.relative_alt * 1e-3
        veh.t, veh.position_wall = t, now
        veh.positions += 1
        return True

    # ------------------------------------------------------------------ sending
    def _send(self, veh: GcsVehicle, msg: mavlink.MAVLink_message) -> None:
        try:
            self.socks[veh.block].sendto(msg.pack(self.mavs[veh.block]), veh.address)
        except OSError:
            pass  # a vehicle gone: its heartbeats stop, nothing else to do

    def _heartbeats(self, now: float) -> None:
        if now < self._next_hb or not self.socks:
            return
        self._next_hb = now + HEARTBEAT_PERIOD_S
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mavlink.MAV_STATE_ACTIVE, 3)  # fmt: skip
        for veh in self.vehicles.values():
            self._send(veh, hb)

    def set_rate(self, veh: GcsVehicle, hz: float, msg_id: int = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) -> None:
        """SET_MESSAGE_INTERVAL of ``msg_id`` (GLOBAL_POSITION_INT) on this vehicle's GCS link (``hz`` 0: its default
        rate)."""
        interval = 0.0 if hz <= 0 else 1e6 / hz
        cmd = mavlink.MAVLink_command_long_message(
            veh.sysid, AUTOPILOT_COMPID, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(msg_id), interval, 0, 0, 0, 0, 0)  # fmt: skip
        self._send(veh, cmd)
