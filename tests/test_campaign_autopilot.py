"""The campaign through an autopilot (``--autopilot px4|ardupilot``): the agents' setpoints written and flown as the
SITL fleet writes and flies them, the autopilots' parameters as their vehicles have them, the limits felt, and the
report's side-by-side comparison."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.agents import SetpointKind
from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.adapters.mavlink.offboard import KIND_VELOCITY, OffboardTarget
from flycam_sitl.apps.campaign.autopilot import Autopilot, EnvelopeFeed, Feeding, envelope_overrides
from flycam_sitl.apps.campaign.engine import Reference, initial_state, simulate
from flycam_sitl.apps.cli import main
from flycam_sitl.apps.sitl.arrays import FleetArrays
from flycam_sitl.core.accel_lead import lead_acceleration
from flycam_sitl.core.formation import Neighbours, formation_command
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace

ROOT = Path(__file__).resolve().parent.parent


def _mission(name: str, duration: float) -> Mission:
    return dataclasses.replace(load_mission(ROOT / "mission" / f"{name}.toml"), duration_s=duration)


def test_parameters_are_those_the_vehicles_fly_with() -> None:
    m = _mission("fc6_straight", 1.0)
    af = load_airframe(m.airframe_path)
    px4 = envelope_overrides(Autopilot.PX4, m, af)
    assert px4["MPC_XY_P"] == 2.0 and px4["MPC_XY_VEL_P_ACC"] == 5.0 and px4["MPC_Z_VEL_I_ACC"] == 3.0  # PARAM_SET
    assert px4["MPC_Z_VEL_P_ACC"] == 4.0  # not in the mission: PX4's default
    assert px4["MPC_TILTMAX_AIR"] == 45.0 and px4["MPC_XY_VEL_MAX"] == 12.0  # PX4's defaults
    assert px4["MPC_THR_HOVER"] == pytest.approx(1.0 / af.thrust_to_weight)
    ardu = envelope_overrides(Autopilot.ARDUPILOT, m, af)
    # ArduCopter's defaults in its units through its map (ANGLE_MAX 3000 cdeg, WPNAV_SPEED 1000 cm/s) ...
    assert ardu["MPC_TILTMAX_AIR"] == pytest.approx(30.0) and ardu["MPC_XY_VEL_MAX"] == pytest.approx(10.0)
    assert ardu["MPC_XY_P"] == 1.0 and ardu["MPC_XY_VEL_D_ACC"] == 0.5
    # ... with the mission's [ardupilot_params], never its PX4 [autopilot_params]
    assert ardu["MPC_XY_VEL_P_ACC"] == 5.0 and ardu["MPC_XY_VEL_I_ACC"] == 5.0
    assert "MPC_Z_VEL_I_ACC" not in ardu  # ArduCopter's map has no vertical gains: PX4's defaults stay
    # a PARAM_SET outside the parameter's range is refused, as the SITL refuses it: the default stays
    odd = dataclasses.replace(m, autopilot_params=(("MPC_XY_VEL_P_ACC", 50.0), ("MPC_TILTMAX_AIR", 35.0)))
    got = envelope_overrides(Autopilot.PX4, odd, af)
    assert got["MPC_XY_VEL_P_ACC"] == 1.8 and got["MPC_TILTMAX_AIR"] == 35.0


def test_the_feed_flies_exactly_as_the_sitl_fleet_writes_and_flies_offboard_targets() -> None:
    """One run of FC-6 for 1 s: the campaign's batched feed against FleetArrays.offboard (the SITL's row writer for
    an accepted SET_POSITION_TARGET_LOCAL_NED, velocity + acceleration + yaw + yaw rate) with the fleet's frame
    loop (envelope_frame, then the physics) - the same states to rounding."""
    m = _mission("fc6_straight", 1.0)
    af = load_airframe(m.airframe_path)
    ref = Reference.of(m)
    n = m.formation.cameras
    feed = EnvelopeFeed(Feeding(Autopilot.PX4), m, af, n)
    ours = initial_state(m, af, m.seed, 0, 1)
    sp = Setpoint.zeros(n)
    fleet = FleetArrays(initial_state(m, af, m.seed, 0, 1), af)
    fleet.envelope.params, fleet.envelope.packed = feed.env.params, feed.env.packed
    packed = af.packed()
    buf = (np.empty((n, 4)), np.empty((n, 4)), np.empty(n, dtype=np.bool_))
    sat = np.empty(n, dtype=np.bool_)
    a_prev = None
    for k in range(m.steps):
        cmds = []
        for st in (ours, fleet.state):
            x, v = st.x.reshape(1, n, 3), st.v.reshape(1, n, 3)
            cmds.append(
                formation_command(
                    k * m.dk,
                    x,
                    v,
                    st.R.reshape(1, n, 3, 3),
                    ref.goals_at(k, 1),
                    Neighbours.from_states(x, v, m.law.rho),
                    ref.heading[k][None],
                    m.law,
                )
            )
        feed.send(k * m.dk, cmds[0], ours, sp)
        feed.fly(ours, sp, packed, False, *buf, sat)
        c = cmds[1]
        a_d = c.a_d[0]
        a_sent = a_d if a_prev is None else lead_acceleration(a_d, a_prev, m.dk, 0.2)  # the agent's lead
        a_prev = a_d.copy()
        for i in range(n):
            b1, b1_dot = c.b1_d[0, i], c.b1_d_dot[0, i]
            target = OffboardTarget(KIND_VELOCITY, velocity=tuple(c.v_d[0, i]), acceleration=tuple(a_sent[i]),
                                    has_velocity=True, has_acceleration=True, yaw=float(np.arctan2(b1[1], b1[0])),
                                    yaw_rate=float(b1[0] * b1_dot[1] - b1[1] * b1_dot[0]))  # fmt: skip
            fleet.offboard(i, target, True)
        for _ in range(feed.frames):
            fleet.envelope_frame(feed.frame_dt)
            advance_inplace(fleet.state, fleet.setpoint, packed, m.dt, 5, True, False)
    assert np.max(np.abs(ours.x - fleet.state.x)) < 1e-9
    assert np.max(np.abs(ours.v - fleet.state.v)) < 1e-9
    assert np.max(np.linalg.norm(ours.x - ours.x[0], axis=1)) > 0.0  # they moved


def test_runs_are_independent_of_the_batch_and_the_envelope_limits_are_felt() -> None:
    """A run flies the same alone and in a batch; through ArduCopter's envelope no camera tilts past ANGLE_MAX
    (its default 30 deg; the sinusoid missions' 60 deg), while the Lee controller alone tilts far past it on the
    weave."""
    shipped = _mission("fc6_sinusoid", 6.0)
    m = dataclasses.replace(shipped, ardupilot_params=())  # ArduCopter's defaults
    ardu = Feeding(Autopilot.ARDUPILOT)
    two = simulate(m, count=2, feeding=ardu, record_positions=True)
    one = simulate(m, run_start=1, count=1, feeding=ardu)
    np.testing.assert_array_equal(two.dist[1:], one.dist)
    wide = simulate(shipped, count=2, feeding=ardu, record_positions=True)
    lee = simulate(m, count=2, record_positions=True)

    def max_tilt(r: object) -> float:
        att = r.att  # type: ignore[attr-defined]
        return float(np.degrees(np.arccos(np.clip(att[..., 2, 2], -1.0, 1.0))).max())

    assert max_tilt(two) < 31.0, max_tilt(two)
    assert 45.0 < max_tilt(wide) < 61.0, max_tilt(wide)
    assert max_tilt(lee) > 61.0, max_tilt(lee)


def test_pva_gives_the_envelope_the_position_and_va_does_not() -> None:
    m = _mission("fc6_straight", 0.2)
    af = load_airframe(m.airframe_path)
    ref = Reference.of(m)
    st = initial_state(m, af, m.seed, 0, 1)
    n = m.formation.cameras
    x, v = st.x.reshape(1, n, 3), st.v.reshape(1, n, 3)
    cmd = formation_command(0.0, x, v, st.R.reshape(1, n, 3, 3), ref.goals_at(0, 1),
                            Neighbours.from_states(x, v, m.law.rho), ref.heading[0][None], m.law)  # fmt: skip
    for kind, used in ((SetpointKind.VA, 0.0), (SetpointKind.PVA, 1.0)):
        feed = EnvelopeFeed(Feeding(Autopilot.PX4, kind), m, af, n)
        feed.send(0.0, cmd, st, Setpoint.zeros(n))
        assert np.all(feed.env.command.pos_used == used) and np.all(feed.env.command.vel_used == 1.0)
        np.testing.assert_array_equal(feed.env.command.vel, cmd.v_d[0])
        if used:
            np.testing.assert_array_equal(feed.env.command.pos, cmd.x_d[0])


def test_cli_autopilot_campaign_and_the_side_by_side_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = str(ROOT / "mission" / "fc6_straight.toml")
    for ap in ("lee", "px4"):
        assert main(["campaign", mission, "--runs", "2", "--autopilot", ap, "--out", str(tmp_path / ap),
                     "--quiet"]) == 0  # fmt: skip
    meta = json.loads((tmp_path / "px4" / "campaign.json").read_text())
    assert meta["autopilot"] == "px4" and meta["setpoint"] == "va" and meta["accel_lead_s"] == 0.2
    assert main(["report", str(tmp_path / "lee"), "--compare", str(tmp_path / "px4")]) == 0
    text = (tmp_path / "lee" / "report.md").read_text()
    assert "## Autopilots side by side" in text and "| claim | config | lee | px4 |" in text
    for name in ("compare_fig3_distance_to_goal.png", "compare_fig4_stabilization.png",
                 "compare_fig5_views_straight.png"):  # fmt: skip
        assert (tmp_path / "lee" / name).stat().st_size > 10_000
    summary = json.loads((tmp_path / "lee" / "summary.json").read_text())
    assert [c["autopilot"] for c in summary["comparison"]["campaigns"]] == ["lee", "px4"]
    reached = next(c for c in summary["comparison"]["claims"] if c["config"] == "straight" and "reaches" in c["claim"])
    assert len(reached["verdicts"]) == 2
    with pytest.raises(SystemExit):
        main(["campaign", mission, "--runs", "1", "--autopilot", "px4", "--accel-lead", "-1", "--out",
              str(tmp_path / "bad")])  # fmt: skip
    assert "--accel-lead must be in [0, 2] s" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["campaign", mission, "--runs", "1", "--autopilot", "inav", "--out", str(tmp_path / "bad")])
    with pytest.raises(SystemExit):
        main(["report", str(tmp_path / "lee"), "--compare", str(tmp_path / "missing")])
