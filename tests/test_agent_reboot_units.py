"""The agent's reboot detection (apps/agent/riding.py BootWatch): pure, no I/O."""

from __future__ import annotations

from flycam_sitl.apps.agent.riding import BootEvent, BootWatch


def test_boot_time_going_back_is_one_reboot_and_a_stale_position_is_not_ticked() -> None:
    w = BootWatch()
    assert [w.update(t, 0) for t in (5.0, 5.02, 5.04, 5.04)] == [BootEvent.NONE] * 4
    # the vehicle clock reset (an attitude stamp of the new boot came first): the position is still the old one
    assert w.update(5.04, 1) is BootEvent.PENDING
    assert w.update(5.04, 1) is BootEvent.PENDING
    assert w.update(0.3, 1) is BootEvent.REBOOTED  # the first fresh position of the new boot
    assert (w.before, w.reboots) == (5.04, 1)
    assert [w.update(t, 1) for t in (0.32, 0.34)] == [BootEvent.NONE] * 2
    # a restarted SITL seen through the positions alone (no reset count change): the same event
    assert w.update(0.01, 1) is BootEvent.NONE  # 0.33 s back: jitter, not a reboot (threshold 1 s)
    assert w.update(9.0, 1) is BootEvent.NONE
    assert w.update(0.2, 1) is BootEvent.REBOOTED and w.reboots == 2


def test_a_clock_reset_without_a_position_going_back_clears_itself() -> None:
    w = BootWatch()
    w.update(3.0, 0)
    assert w.update(3.0, 1) is BootEvent.PENDING
    assert w.update(3.02, 1) is BootEvent.NONE  # the position went on forward: no reboot
    assert w.reboots == 0
