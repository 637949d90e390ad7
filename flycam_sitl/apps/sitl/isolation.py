"""Isolating a bad vehicle so that the rest of the fleet flies on (issue 11).

A vehicle is isolated when, after a frame's physics, its state or setpoint row holds a non-finite number or has
exploded (position beyond POSITION_LIMIT_M of its spawn point, speed beyond SPEED_LIMIT_MPS, body rate beyond
RATE_LIMIT_RADPS), or when one of its message handlers or its timers raises. Isolated, it is:

- frozen: its state row is put back, every frame, to its last good state (as the frame before the fault left it)
  with zero velocity, body rate and rotor speed, and its setpoint row to the last good setpoint; the row stays finite
  and the batched kernel never carries the bad numbers on (it still computes the row, whose result is discarded);
- disarmed (forced) and marked crashed: HEARTBEAT system_status EMERGENCY, arming refused until a reboot
  (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN puts it back on the ground at its spawn point and releases it);
- still on the air: its links keep answering and streaming (a ground station sees it, frozen, in EMERGENCY);
- announced once: a CRITICAL STATUSTEXT and an ERROR log line (with the traceback for an exception).

The other rows are never touched: the kernel is per row, so they fly on bit-identically to a run without the fault
(tests/test_sitl_isolation.py). Real autopilots have no equivalent (a diverging estimator there makes the vehicle
fail safe or fall); this guards the simulator against its own faults.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.core.state import SL_OMEGA, SL_ROTOR, SL_V, SL_X, VehicleState

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.arrays import FleetArrays
    from flycam_sitl.apps.sitl.vehicle import Vehicle

log = logging.getLogger("flycam_sitl.sitl")

POSITION_LIMIT_M = 1.0e5  # from the spawn point
SPEED_LIMIT_MPS = 1.0e3
RATE_LIMIT_RADPS = 1.0e4


def _good_numpy(st: np.ndarray, sp: np.ndarray) -> np.ndarray:
    """(B,) True where a state row and its setpoint row are finite and within the limits (the definition: the
    compiled :func:`_good` returns the same, tests/test_sitl_isolation.py)."""
    with np.errstate(invalid="ignore"):
        ok: np.ndarray = np.isfinite(st).all(axis=1) & np.isfinite(sp).all(axis=1)
        ok &= np.abs(st[:, SL_X]).max(axis=1) <= POSITION_LIMIT_M
        ok &= np.abs(st[:, SL_V]).max(axis=1) <= SPEED_LIMIT_MPS
        ok &= np.abs(st[:, SL_OMEGA]).max(axis=1) <= RATE_LIMIT_RADPS
    return ok


@numba.njit(cache=True, nogil=True)
def _within(row: np.ndarray, start: int, limit: float) -> bool:
    return abs(row[start]) <= limit and abs(row[start + 1]) <= limit and abs(row[start + 2]) <= limit


@numba.njit(cache=True, nogil=True)
def _good_kernel(st: np.ndarray, sp: np.ndarray, x: int, v: int, omega: int) -> np.ndarray:
    n = st.shape[0]
    ok = np.empty(n, np.bool_)
    for b in range(n):
        good = True
        for k in range(st.shape[1]):
            if not np.isfinite(st[b, k]):
                good = False
                break
        if good:
            for k in range(sp.shape[1]):
                if not np.isfinite(sp[b, k]):
                    good = False
                    break
        r = st[b]
        ok[b] = (good and _within(r, x, POSITION_LIMIT_M) and _within(r, v, SPEED_LIMIT_MPS)
                 and _within(r, omega, RATE_LIMIT_RADPS))  # fmt: skip
    return ok


def _good(st: np.ndarray, sp: np.ndarray) -> np.ndarray:
    """(B,) True where a state row and its setpoint row are finite and within the limits: :func:`_good_numpy` in
    one compiled pass over the rows (a 500-vehicle frame's check took ~2 % of the frame as numpy reductions)."""
    ok: np.ndarray = _good_kernel(st, sp, SL_X.start, SL_V.start, SL_OMEGA.start)
    return ok


class Isolation:
    """The fleet's guard: ``after`` each frame's physics, ``handle``/``tick`` around a vehicle's
    message handling and timers."""

    def __init__(self, arrays: FleetArrays, vehicles: list[Vehicle]) -> None:
        self.arrays = arrays
        self.vehicles = vehicles
        n = len(vehicles)
        self._state = arrays.state.data.copy()  # every row as the last frame left it (all good)
        self._setpoint = arrays.setpoint.data.copy()
        self._frozen: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # isolated vehicle -> (state row, setpoint row)
        self.reasons: list[str] = ["" for _ in range(n)]  # why each vehicle was last isolated ("" never)
        self.count = 0  # isolations since the fleet started
        for v in vehicles:
            v.on_reboot.append(self.release)

    @property
    def isolated(self) -> list[int]:
        return sorted(self._frozen)

    # ------------------------------------------------------------------ physics
    def after(self) -> None:
        """After the physics: isolate every vehicle whose row went bad; put every isolated row back."""
        st, sp = self.arrays.state.data, self.arrays.setpoint.data
        ok = _good(st, sp)
        if not ok.all():
            for b in np.flatnonzero(~ok).tolist():
                if b not in self._frozen:
                    what = "non-finite" if not np.isfinite(st[b]).all() or not np.isfinite(sp[b]).all() else "exploded"
                    self.isolate(b, f"state {what}")
        for b, (row, sp_row) in self._frozen.items():
            st[b] = row
            sp[b] = sp_row
        np.copyto(self._state, st)  # every row good now: the last good state of the next frame
        np.copyto(self._setpoint, sp)

    # ------------------------------------------------------------------ vehicle calls
    def handle(self, v: Vehicle, msg: Any, link_index: int) -> None:
        self.guard(v, lambda: v.handle(msg, link_index), f"its {msg.get_type()} handler")

    def tick(self, v: Vehicle) -> None:
        self.guard(v, v.tick, "its timers")

    def guard(self, v: Vehicle, call: Callable[[], None], where: str) -> None:
        """Run ``call``; if it raises, isolate ``v`` (the error in ``where``)."""
        try:
            call()
        except Exception as exc:  # noqa: BLE001 - one vehicle's bug must not stop the fleet
            self.failed(v, exc, where)

    def failed(self, v: Vehicle, exc: Exception, where: str) -> None:
        """Vehicle ``v``'s code raised ``exc`` in ``where``: logged with its traceback and isolated (once)."""
        if v.index not in self._frozen:
            log.error("vehicle %d: %s in %s", v.sysid, type(exc).__name__, where, exc_info=exc)
            self.isolate(v.index, f"{type(exc).__name__} in {where}")

    # ------------------------------------------------------------------ isolate / release
    def isolate(self, b: int, reason: str) -> None:
        """Freeze, disarm and mark vehicle ``b`` crashed (once; a reboot releases it)."""
        if b in self._frozen:
            return
        st = self.arrays.state.data
        row = (st[b] if _good(st[b : b + 1], self._setpoint[b : b + 1])[0] else self._state[b]).copy()
        if not _good(row[None], self._setpoint[b : b + 1])[0]:  # nothing good known: on the ground at its spawn
            row = VehicleState.on_ground(np.zeros((1, 3))).data[0]
        row[SL_V] = 0.0
        row[SL_OMEGA] = 0.0
        row[SL_ROTOR] = 0.0
        sp_row = self._setpoint[b].copy() if np.isfinite(self._setpoint[b]).all() else np.zeros_like(self._setpoint[b])
        self._frozen[b] = (row, sp_row)
        self.count += 1
        self.reasons[b] = reason
        v = self.vehicles[b]
        log.error("vehicle %d: isolated (%s): frozen at %s m, disarmed, EMERGENCY until a reboot; the others fly on",
                  v.sysid, reason, np.round(row[SL_X], 2).tolist())  # fmt: skip
        v.isolated = True
        try:
            v.say(mavlink.MAV_SEVERITY_CRITICAL, f"Emergency: {reason}; frozen, reboot to fly")
            v.disarm(True, "isolation")
            v.crashed = True  # EMERGENCY, arming refused until a reboot
            v.announce()
        except Exception:  # noqa: BLE001 - the vehicle's own code is what failed: frozen is enough
            log.exception("vehicle %d: could not disarm it", v.sysid)
        st[b] = row
        self.arrays.setpoint.data[b] = sp_row

    def release(self, b: int) -> None:
        """Vehicle ``b`` rebooted (back on the ground at its spawn point): no longer frozen."""
        if self._frozen.pop(b, None) is not None:
            self.vehicles[b].isolated = False
            log.info("vehicle %d: rebooted; no longer isolated", self.vehicles[b].sysid)
