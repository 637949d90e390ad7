"""PX4's follow-me (AUTO.FOLLOW_TARGET) in the SITL, after PX4's FlightTaskAutoFollowTarget and TargetEstimator
(written independently).

The vehicle holds where it is until a FOLLOW_TARGET arrives (reports are fused in any mode, as PX4's estimator
does). Each report goes into a position/velocity estimate of the target with PX4's alpha-beta gains from FLW_TGT_RS
(responsiveness: beta = RS^(1/3) with RS in [0.1, 1]; position at most every 0.5 s, velocity every 0.1 s), predicted
forward between reports. The vehicle keeps FLW_TGT_DST from the target at FLW_TGT_FA (deg, 0 = in front of the
target's course, clockwise; 180 = behind), FLW_TGT_HT above home (FLW_TGT_ALT_M 0, and 1: the ground is flat here)
or above the target (2), facing the target; the follow angle turns at most at FLW_TGT_MAX_VEL tangential speed, and
the target's velocity is a feed-forward once it moves; more than 3 m from the follow height it climbs (or descends)
first where it is. After 3 s without a report the estimate stops moving and
the vehicle holds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from flycam_sitl.adapters.mavlink.follow import TargetFix
from flycam_sitl.apps.sitl.personality.px4.orbit import track

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.personality.px4.flight import PX4Flight

Vec3 = tuple[float, float, float]

STALE_S = 3.0  # s without a report: the target is lost (PX4: GNSS_MESSAGE_STALE_TIMEOUT_MS)
POS_FUSION_S = 0.5  # s between position fusions
VEL_FUSION_S = 0.1  # s between velocity fusions
MOVING = 0.1  # m/s: the target's course is known above this speed
FF_TAU = 1.0  # s: the velocity feed-forward ramps in and out with this time constant
ALT_FIRST = 3.0  # m: further from the follow height than this, only the height is controlled


class FollowAltitude(enum.IntEnum):
    """FLW_TGT_ALT_M."""

    CONSTANT = 0  # FLW_TGT_HT above home
    TERRAIN = 1  # above the ground under the vehicle (flat: as CONSTANT)
    TRACK_TARGET = 2  # FLW_TGT_HT above the target


@dataclass
class TargetEstimate:
    pos: Vec3
    vel: Vec3
    t: float  # sim time the estimate is for
    last_report: float
    last_pos_fusion: float
    last_vel_fusion: float


def _add(a: Vec3, b: Vec3, k: float = 1.0) -> Vec3:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class TargetEstimator:
    """PX4's alpha-beta filter of the target's position and velocity (acceleration state left out)."""

    def __init__(self) -> None:
        self.est: TargetEstimate | None = None

    def predict(self, t: float) -> TargetEstimate | None:
        e = self.est
        if e is None:
            return None
        if t - e.last_report >= STALE_S:
            e.vel = (0.0, 0.0, 0.0)  # keep the last position, stop moving it
        if t > e.t:
            e.pos, e.t = _add(e.pos, e.vel, t - e.t), t
        return e

    def fuse(self, fix: TargetFix, t: float, responsiveness: float) -> None:
        beta = min(max(responsiveness, 0.1), 1.0) ** (1.0 / 3.0)
        e = self.predict(t)
        if e is None:
            vel = fix.velocity if fix.velocity is not None else (0.0, 0.0, 0.0)
            self.est = TargetEstimate(fix.position, vel, t, t, t, t)
            return
        e.last_report = t
        if t - e.last_pos_fusion >= POS_FUSION_S:
            dt = max(t - e.last_pos_fusion, 1e-3)
            innov = _sub(fix.position, e.pos)
            e.pos = _add(e.pos, innov, 1.0 - beta**3)
            e.vel = _add(e.vel, innov, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / dt)
            e.last_pos_fusion = t
        if fix.velocity is not None and t - e.last_vel_fusion >= VEL_FUSION_S:
            bv = 0.9 * beta
            e.vel = _add(e.vel, _sub(fix.velocity, e.vel), 1.0 - bv * bv)
            e.last_vel_fusion = t


class FollowTask:
    def __init__(self, personality: PX4Flight) -> None:
        self.p = personality
        self.estimator = TargetEstimator()
        self.angle = math.nan  # current follow direction (rad, from the target, NED heading)
        self.course = math.nan  # target's course (rad)
        self.ff = 0.0  # velocity feed-forward scale 0..1
        self.holding = True

    def enter(self) -> None:
        """Mode entered: hold where the vehicle is until there is a fresh estimate (the estimator runs in every mode,
        as PX4's; the follow direction starts from where the vehicle sees the target)."""
        self.angle = self.course = math.nan
        self.ff = 0.0
        self._hold()

    def _hold(self) -> None:
        v = self.p.v
        self.holding = True
        v.arrays.hold(v.index)

    def on_fix(self, fix: TargetFix) -> None:
        v = self.p.v
        self.estimator.fuse(fix, v.clock(), v.params["FLW_TGT_RS"])

    def tick(self, t: float, dt: float) -> None:
        """10 Hz in follow mode: the setpoint at distance/angle/height from the estimate, or a hold."""
        v = self.p.v
        e = self.estimator.predict(t)
        if e is None or t - e.last_report >= STALE_S:
            if not self.holding:
                self._hold()
            return
        self.holding = False
        x = v.arrays.position(v.index)
        speed = math.hypot(e.vel[0], e.vel[1])
        if math.isnan(self.angle):
            self.angle = math.atan2(x[1] - e.pos[1], x[0] - e.pos[0])
        if speed > MOVING:
            self.course = math.atan2(e.vel[1], e.vel[0])
        self._turn(dt)
        dist = v.params["FLW_TGT_DST"]
        height = v.params["FLW_TGT_HT"]
        track_alt = int(v.params["FLW_TGT_ALT_M"]) == FollowAltitude.TRACK_TARGET
        down = e.pos[2] - height if track_alt else -height
        pos = (e.pos[0] + dist * math.cos(self.angle), e.pos[1] + dist * math.sin(self.angle), down)
        self.ff += (float(speed > MOVING) - self.ff) * min(1.0, dt / FF_TAU)
        vel = (e.vel[0] * self.ff, e.vel[1] * self.ff, e.vel[2] * self.ff if track_alt else 0.0)
        if abs(down - x[2]) >= ALT_FIRST:  # reach the follow height first, where the vehicle is
            pos, vel = (x[0], x[1], down), (0.0, 0.0, 0.0)
        to_target = (e.pos[0] - x[0], e.pos[1] - x[1])
        yaw = math.atan2(to_target[1], to_target[0]) if math.hypot(*to_target) > 1.0 else None
        track(self.p, pos, vel, (0.0, 0.0, 0.0), yaw, 0.0 if yaw is not None else None)

    def _turn(self, dt: float) -> None:
        """Move the follow angle toward course + FLW_TGT_FA at most at FLW_TGT_MAX_VEL / FLW_TGT_DST rad/s."""
        v = self.p.v
        if math.isnan(self.course):
            return  # the target has not moved yet: keep the direction it was seen in
        want = self.course + math.radians(v.params["FLW_TGT_FA"])
        rate = v.params["FLW_TGT_MAX_VEL"] / max(v.params["FLW_TGT_DST"], 1.0)
        step = _wrap(want - self.angle)
        self.angle = _wrap(self.angle + max(-rate * dt, min(rate * dt, step)))
