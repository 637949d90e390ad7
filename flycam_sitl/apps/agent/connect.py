"""Connecting an agent to its vehicle: the telemetry streams it asks for and the position of the vehicle's LOCAL_NED
origin in the mission frame."""

from __future__ import annotations

import logging
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.geo import latlon_to_offset

log = logging.getLogger("flycam_sitl.agent")

#: the streams the agent reads at the law's rate: position and velocity, attitude, and the microsecond stamp of
#: the same instant (HIGHRES_IMU; the SITL puts the streams of one vehicle and one rate in the same frames)
TICK_STREAMS = (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                mavlink.MAVLINK_MSG_ID_HIGHRES_IMU)  # fmt: skip
LANDED_STATE_HZ = 5.0  # EXTENDED_SYS_STATE, for the take-off
#: PX4's default API-link streams the agent does not read: switched off on its (own) link, less to parse per tick
#: (HEARTBEAT stays; HOME_POSITION keeps its 0.5 Hz: the origin and the hold altitude come from it)
UNUSED_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                  mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)  # fmt: skip


def stream_rates(tick_hz: float) -> tuple[tuple[int, float], ...]:
    """(message id, Hz; 0 = off) the agent asks for: what it reads, at the rate it reads it (one law tick per
    position), and nothing else."""
    return (*((mid, tick_hz) for mid in TICK_STREAMS), (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, LANDED_STATE_HZ),
            *((mid, 0.0) for mid in UNUSED_STREAMS))  # fmt: skip


def request_streams(link: VehicleLink, agent_id: int, tick_hz: float) -> None:
    """SET_MESSAGE_INTERVAL for what the agent reads, at ``tick_hz`` (the law's 1/dk), and off for the rest (a
    refusal keeps the default rate, logged). Sent before the agent waits for telemetry: ArduPilot streams nothing
    until asked (and ATTITUDE_QUATERNION is in none of its REQUEST_DATA_STREAM groups), PX4 streams its defaults
    anyway and takes the rates."""
    for mid, hz in stream_rates(tick_hz):
        try:
            control.set_message_rate(link, mid, hz)
        except control.CommandFailed as exc:
            log.warning("agent %d: %s (keeping the default rate)", agent_id, exc)


def origin_from_home(home: tuple[float, float, float], geo_origin: tuple[float, float, float],
                     home_local: np.ndarray | None) -> np.ndarray:  # fmt: skip
    """Mission-frame position of the autopilot's LOCAL_NED origin from HOME_POSITION (flat earth; the integer
    degE7 latitude/longitude quantise it to about 1 cm)."""
    lat0, lon0, alt0 = geo_origin
    lat, lon, alt = home
    north, east = latlon_to_offset(lat0, lon0, lat, lon)
    down = -(alt - alt0)
    home_ned = np.array([north, east, down])
    origin: np.ndarray = home_ned - (home_local if home_local is not None else np.zeros(3))
    return origin


def origin_from_vehicle(link: VehicleLink, geo_origin: tuple[float, float, float]) -> np.ndarray:
    """The LOCAL_NED origin from the vehicle's HOME_POSITION (asked for with REQUEST_MESSAGE every 2 s if it did not
    come within a second: ArduPilot has none before its EKF origin is set, ~20 s after boot, and then sends it once);
    TimeoutError after the flavour's ``home_wait_s`` of the *vehicle's* time (the EKF's wait is in its time: a SITL
    sped up, or slowed by a loaded machine, takes that much less or more wall time), or once the link has been
    silent that long (the agent exits 1)."""
    wait_s = link.tm.flavour.home_wait_s
    deadline = link.clock.now(time.monotonic()) + wait_s
    ask_at = time.monotonic() + 1.0
    if link.tm.home_lat_lon_alt is None:
        log.info("waiting up to %g s of vehicle time for the vehicle's HOME_POSITION (%s)", wait_s,
                 link.tm.flavour.name)  # fmt: skip
    while link.tm.home_lat_lon_alt is None and link.clock.now(time.monotonic()) < deadline \
            and link.link_age() < wait_s:  # fmt: skip
        link.poll(0.05)
        if link.tm.home_lat_lon_alt is None and time.monotonic() >= ask_at:
            ask_at = time.monotonic() + 2.0
            try:
                control.command(link, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                                retries=1)  # fmt: skip
            except control.CommandFailed as exc:
                log.debug("HOME_POSITION request: %s", exc)
    if link.tm.home_lat_lon_alt is None:
        raise TimeoutError(f"no HOME_POSITION from the vehicle within {wait_s:g} s: give --local-origin N,E,D")
    return origin_from_home(link.tm.home_lat_lon_alt, geo_origin, link.tm.home_local)


def set_autopilot_params(link: VehicleLink, mission: Mission, agent_id: int) -> None:
    """The mission's parameters for this vehicle's autopilot by PARAM_SET, as a user tunes for a job (a refusal is
    logged): [autopilot_params] (PX4 names, MPC_*) to a PX4 vehicle, [ardupilot_params] to an ArduPilot one."""
    flavour = link.tm.flavour.name
    params = {"PX4": mission.autopilot_params, "ArduPilot": mission.ardupilot_params}.get(flavour, ())
    if not params and (mission.autopilot_params or mission.ardupilot_params):
        log.info("agent %d: the mission has no parameters for this %s vehicle", agent_id, flavour)
        return
    for name, value in params:
        try:
            control.set_param(link, name, value)
        except control.CommandFailed as exc:
            log.warning("agent %d: %s", agent_id, exc)


def resolve_origin(link: VehicleLink, local_origin: tuple[float, float, float] | None,
                   geo_origin: tuple[float, float, float], agent_id: int) -> np.ndarray:  # fmt: skip
    """The vehicle's LOCAL_NED origin in the mission frame: ``local_origin`` if given, else from HOME_POSITION."""
    if local_origin is not None:
        return np.array(local_origin, dtype=np.float64)
    origin = origin_from_vehicle(link, geo_origin)
    log.info("agent %d: local origin at %s m in the mission frame (from HOME_POSITION)", agent_id,
             np.round(origin, 3).tolist())  # fmt: skip
    return origin
