"""What the native-MAVSDK client scripts (client_*native*.py, run as subprocesses from this directory) share."""

from __future__ import annotations

from mavsdk import ComponentType, Configuration, Mavsdk

from flycam_sitl.testing.waiting import PATIENCE, WaitTimeout, wait_until


def until(pred, timeout: float, what: str):  # type: ignore[no-untyped-def]
    """Poll ``pred`` every 50 ms until it returns something truthy (returned); exit the script after ``timeout``
    stretched by the suite's PATIENCE (a loaded machine starves the SITL's real-time factor)."""
    try:
        return wait_until(pred, PATIENCE * timeout, what, lambda: "(not met)", period=0.05)
    except WaitTimeout:
        raise SystemExit(f"timeout: {what}") from None


def first_autopilot(port: int, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    """A ground-station Mavsdk listening on udpin PORT and its first autopilot; keep the Mavsdk alive with it."""
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://0.0.0.0:{port}")
    s = m.first_autopilot(timeout)
    if s is None:
        raise SystemExit("no autopilot")
    return m, s
