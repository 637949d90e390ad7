"""The companion-computer side of MAVLink (what a formation agent needs from a PX4 or ArduPilot autopilot).

- :mod:`.clock`: the vehicle's clock (time_boot_ms) as a continuous estimate, so agents follow a sped-up SITL;
- :mod:`.flavour`: what differs between autopilots (mode kinds, mode requests, take-off, streams), chosen from
  HEARTBEAT.autopilot (PX4, ArduPilot);
- :mod:`.link`: connection, heartbeat discovery, telemetry (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, HOME_POSITION,
  HEARTBEAT mode/armed, EXTENDED_SYS_STATE);
- :mod:`.control`: COMMAND_LONG with COMMAND_ACK and retries, PARAM_SET, arm/takeoff/offboard/hold, and the
  SET_POSITION_TARGET_LOCAL_NED stream (position + velocity + acceleration + yaw).

Nothing here imports the simulator: the same code talks to PX4 SITL, a real PX4, ArduCopter, or our fleet.
"""
