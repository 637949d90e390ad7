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
#: SYSTEM_TIME (UTC and boot time of one instant): the team clock's samples (client/timebase.py; offset and drift
#: of the boot clock, one sample a second)
TEAM_CLOCK_HZ = 1.0
#: PX4's default API-link streams the agent does not read: switched off on its (own) link, less to parse per tick
#: (HEARTBEAT stays; HOME_POSITION keeps its 0.5 Hz: the origin and the hold altitude come from it)
UNUSED_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                  mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)  # fmt: skip


def stream_rates(tick_hz: float) -> tuple[tuple[int, float], ...]:
    """(message id, Hz; 0 = off) the agent asks for: what it reads, at the rate it reads it (one law tick per
    position), and nothing else."""
    return (*((mid, tick_hz) for mid in TICK_STREAMS), (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, LANDED_STATE_HZ),
            (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, TEAM_CLOCK_HZ), *((mid, 0.0) for mid in UNUSED_STREAMS))  # fmt: skip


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


def wait_team_clock(link: VehicleLink, agent_id: int, timeout_s: float) -> bool:
    """Wait until the vehicle's telemetry is stamped on the team clock (UTC from SYSTEM_TIME, client/timebase.py)
    and log the boot clock's offset; False (logged: the agent then stamps on its vehicle's boot clock, which agrees
    with no other vehicle's, until a UTC comes: the agent's waits then move with its clock) if no SYSTEM_TIME with a
    UTC came within ``timeout_s`` of the vehicle's time (SYSTEM_TIME comes at 1 Hz of it)."""
    link.poll_until(lambda: link.tm.on_team_clock and link.tm.have_position, timeout_s)
    tb = link.clock.team
    if not link.tm.on_team_clock:
        log.warning("agent %d: no SYSTEM_TIME with a UTC from the vehicle within %g s of its time: stamping on its "
                    "boot clock (the team's clocks then disagree by the vehicles' boot instants)", agent_id,
                    timeout_s)  # fmt: skip
        return False
    log.info("agent %d: team clock = UTC from SYSTEM_TIME: the vehicle booted at UTC %.6f (boot clock offset "
             "%.6f s)", agent_id, tb.to_utc(0.0), tb.offset_s)  # fmt: skip
    return True


def clock_report(link: VehicleLink) -> str:
    """The boot clock against the team clock, for the status lines: offset (UTC - boot), drift, fit residual."""
    tb = link.clock.team
    if not tb.valid:
        return "clock=boot (no UTC)"
    return f"clock offset={tb.offset_s:.6f} s drift={tb.drift_ppm:+.1f} ppm rms={1e3 * tb.residual_s:.2f} ms"


#: a home altitude this close to the team's ground (the geo origin's altitude) on a vehicle standing on the ground
#: is an origin error (real PX4 SIH: 0.19-0.56 m per instance) and corrected; further off, a different take-off
#: height (a roof), and kept
HOME_ALT_ERROR_MAX_M = 2.0


def ground_corrected(link: VehicleLink, origin: np.ndarray, geo_origin: tuple[float, float, float],
                     agent_id: int) -> np.ndarray:  # fmt: skip
    """The vertical of a HOME_POSITION origin measured against the team's ground: a vehicle that stands on the
    ground (disarmed, low) at connect stands at the mission frame's D = 0 (the geo origin's altitude, one flat
    field), so its home altitude's difference from that is its origin altitude error: measured, logged and
    removed (the origin's D becomes -home z). The horizontal error of the home cannot be measured without extra
    sensing (docs/agent.md "Frames")."""
    tm = link.tm
    assert tm.home_lat_lon_alt is not None
    error = tm.home_lat_lon_alt[2] - geo_origin[2]
    home_z = float(tm.home_local[2]) if tm.home_local is not None else 0.0
    standing = not tm.armed and abs(float(tm.x[2]) - home_z) < 1.0
    if not standing:
        log.warning("agent %d: vehicle not on the ground at connect: its home altitude (%.2f m from the team's "
                    "ground) cannot be checked; used as reported", agent_id, error)  # fmt: skip
        return origin
    if abs(error) > HOME_ALT_ERROR_MAX_M:
        log.info("agent %d: home %.2f m from the team's ground: a different take-off height, kept", agent_id, error)
        return origin
    log.info("agent %d: home altitude %.3f m off the team's ground (the vehicle's origin altitude error, measured "
             "standing on the ground): corrected", agent_id, error)  # fmt: skip
    out = origin.copy()
    out[2] = -home_z
    return out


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


def wait_home(link: VehicleLink, wait_s: float) -> bool:
    """Wait up to ``wait_s`` of the *vehicle's* time for its HOME_POSITION (asked for with REQUEST_MESSAGE every 2 s
    if it did not come within a second: ArduPilot has none before its EKF origin is set, ~20 s after boot, and then
    sends it once; PX4 streams it at 0.5 Hz), or until the link has been silent that long; whether it came. The
    EKF's wait is in its time: a SITL sped up, or slowed by a loaded machine, takes that much less or more wall time."""
    deadline = link.clock.now(time.monotonic()) + wait_s
    ask_at = time.monotonic() + 1.0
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
    return link.tm.home_lat_lon_alt is not None


def origin_from_vehicle(link: VehicleLink, geo_origin: tuple[float, float, float]) -> np.ndarray:
    """The LOCAL_NED origin from the vehicle's HOME_POSITION (:func:`wait_home`); TimeoutError after the flavour's
    ``home_wait_s`` of vehicle time (the agent exits 1)."""
    wait_s = link.tm.flavour.home_wait_s
    if link.tm.home_lat_lon_alt is None:
        log.info("waiting up to %g s of vehicle time for the vehicle's HOME_POSITION (%s)", wait_s,
                 link.tm.flavour.name)  # fmt: skip
    if not wait_home(link, wait_s):
        raise TimeoutError(f"no HOME_POSITION from the vehicle within {wait_s:g} s: give --local-origin N,E,D")
    assert link.tm.home_lat_lon_alt is not None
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
    """The vehicle's LOCAL_NED origin in the mission frame: ``local_origin`` if given, else from HOME_POSITION.
    A PX4 vehicle's home altitude is waited for either way (up to its ``home_wait_s``): NAV_TAKEOFF's param7 is an
    altitude AMSL (control.takeoff); without it the take-off falls back to MIS_TAKEOFF_ALT (logged)."""
    if local_origin is not None:
        if link.tm.flavour.takeoff_uses_home and not wait_home(link, link.tm.flavour.home_wait_s):
            log.warning("agent %d: no HOME_POSITION within %g s: the take-off altitude goes by MIS_TAKEOFF_ALT "
                        "(PX4's navigator may still use its old value)", agent_id,
                        link.tm.flavour.home_wait_s)  # fmt: skip
        return np.array(local_origin, dtype=np.float64)
    origin = ground_corrected(link, origin_from_vehicle(link, geo_origin), geo_origin, agent_id)
    log.info("agent %d: local origin at %s m in the mission frame (from HOME_POSITION)", agent_id,
             np.round(origin, 3).tolist())  # fmt: skip
    return origin
