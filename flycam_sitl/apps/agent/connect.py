"""Connecting an agent to its vehicle: the telemetry streams it asks for and the position of the vehicle's LOCAL_NED
origin in the mission frame."""

from __future__ import annotations

import logging
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.geo import latlon_to_offset

log = logging.getLogger("flycam_sitl.agent")



def request_streams(link: VehicleLink, agent_id: int) -> None:
    """SET_MESSAGE_INTERVAL for what the agent reads (a refusal keeps the default rate, logged). Sent before the
    agent waits for telemetry: ArduPilot streams nothing until asked (and ATTITUDE_QUATERNION is in none of its
    REQUEST_DATA_STREAM groups), PX4 streams these anyway and takes the rates."""
    # 50 Hz position/attitude; HIGHRES_IMU (microsecond stamps) at 100 Hz so that every position, stamped in
    # whole milliseconds, has a same-instant microsecond stamp (0.5 ms of error is 1 mm at 2 m/s); the landed
    # state (EXTENDED_SYS_STATE) for the take-off; streams the agent does not read are switched off on this (its
    # own) link: less parsing per tick
    for mid, hz in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
                    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
                    (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 100.0),
                    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
                    (mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.0),
                    (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.0)):  # fmt: skip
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
    TimeoutError after the flavour's ``home_wait_s`` (the agent exits 1)."""
    wait_s = link.tm.flavour.home_wait_s
    deadline = time.monotonic() + wait_s
    ask_at = time.monotonic() + 1.0
    if link.tm.home_lat_lon_alt is None:
        log.info("waiting up to %g s for the vehicle's HOME_POSITION (%s)", wait_s, link.tm.flavour.name)
    while link.tm.home_lat_lon_alt is None and time.monotonic() < deadline:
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
