"""The vehicles' own clocks and origins, the failsafe clock and the realism presets (issue 23, docs/world.md
"Clocks and origins"): options and [world] keys (and their errors), the seeded draws, and what a client sees over
real UDP (SYSTEM_TIME, boot stamps, HOME_POSITION)."""

from __future__ import annotations

import argparse
import random
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.adapters.config.world import FailsafeClock, NoisePreset, Realism, WorldSpec
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.world import World
from flycam_sitl.apps.sitl.world_cli import add_world_arguments, world_args, world_spec

ROOT = Path(__file__).resolve().parents[1]
UTC0 = 1.8e9


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_world_arguments(p)
    return p


def test_options_presets_and_their_errors() -> None:
    p = _parser()
    spec = world_spec(p.parse_args(["--clock-offsets", "0.5", "--clock-drift-ppm", "30", "--home-alt-bias", "0.4",
                                    "--failsafe-clock", "wall", "--px4-param-interval", "1"]))  # fmt: skip
    assert (spec.clock_offset_s, spec.clock_drift_ppm, spec.home_alt_bias_m) == (0.5, 30.0, 0.4)
    assert spec.failsafe_clock is FailsafeClock.WALL and spec.px4_param_interval_s == 1.0
    assert world_spec(p.parse_args(world_args(spec))) == spec
    px4 = world_spec(p.parse_args(["--realism", "px4"]))
    assert px4.noise is NoisePreset.SIH and px4.failsafe_clock is FailsafeClock.WALL and px4.clock_offset_s > 0
    assert px4.home_alt_bias_m > 0 and px4.px4_param_interval_s == 1.0 and px4.clock_drift_ppm > 0
    given = world_spec(p.parse_args(["--realism", "px4", "--clock-offsets", "0", "--noise", "none"]))
    assert given.clock_offset_s == 0.0 and given.noise is NoisePreset.NONE and given.home_alt_bias_m > 0  # given wins
    ardu = world_spec(p.parse_args(["--realism", "ardupilot"]))
    assert ardu.px4_param_interval_s == 0.0 and ardu.clock_offset_s > 0
    assert world_spec(p.parse_args([])) == WorldSpec()
    for bad in (["--clock-offsets", "-1"], ["--clock-offsets", "nan"], ["--clock-drift-ppm", "2000"],
                ["--home-alt-bias", "x"], ["--failsafe-clock", "gps"], ["--realism", "betaflight"],
                ["--px4-param-interval", "-0.1"]):  # fmt: skip
        with pytest.raises(SystemExit):
            p.parse_args(bad)


def test_world_keys_of_a_mission_and_their_errors(tmp_path: Path) -> None:
    m = load_mission(ROOT / "mission" / "world" / "fc6_straight_clocks.toml")
    assert m.world.clock_offset_s == 0.5 and m.world.noise is NoisePreset.NONE
    text = (ROOT / "mission" / "fc6_straight.toml").read_text().replace("../vehicles", str(ROOT / "vehicles"))
    path = tmp_path / "m.toml"
    path.write_text(text + '\n[world]\nrealism = "px4"\nhome_alt_bias_m = 0.1\n')
    w = load_mission(path).world
    assert w.home_alt_bias_m == 0.1 and w.noise is NoisePreset.SIH and w.failsafe_clock is FailsafeClock.WALL
    for body, field in (("clock_offset_s = -0.5", "world.clock_offset_s"), ('clock_offset_s = "1"',
                        "world.clock_offset_s"), ("clock_drift_ppm = 1e9", "world.clock_drift_ppm"),
                        ("home_alt_bias_m = nan", "world.home_alt_bias_m"), ('failsafe_clock = "gps"',
                        "world.failsafe_clock"), ('realism = "best"', "world.realism"),
                        ("px4_param_interval_s = 11", "world.px4_param_interval_s")):  # fmt: skip
        path.write_text(text + f"\n[world]\n{body}\n")
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_mission(path)


def test_draws_are_seeded_in_range_and_the_same_in_a_part_of_the_fleet() -> None:
    spec = WorldSpec(clock_offset_s=0.5, clock_drift_ppm=20.0, home_alt_bias_m=0.6)
    w = World(spec, 8, seed=3)
    assert np.all((0 <= w.clock_offset) & (w.clock_offset <= 0.5)) and np.ptp(w.clock_offset) > 0.1
    assert np.all(np.abs(w.clock_rate - 1) <= 20e-6) and np.all(np.abs(w.home_alt_bias) <= 0.6)
    part = World(spec, 3, seed=3, first=4, total=8)  # `sitl --processes`: a worker's share of the fleet
    assert np.array_equal(part.clock_offset, w.clock_offset[4:7]) and np.array_equal(
        part.home_alt_bias, w.home_alt_bias[4:7]
    )
    assert not np.array_equal(World(spec, 8, seed=4).clock_offset, w.clock_offset)
    still = World(WorldSpec(), 8, seed=3)
    assert not still.clock_offset.any() and np.all(still.clock_rate == 1.0) and not still.home_alt_bias.any()


def _client_sees(spec: WorldSpec, n: int, frames: int) -> dict[int, dict[str, list[mavlink.MAVLink_message]]]:
    """Step a fleet of ``n`` frame by frame; every message its GCS-less API links sent, by sysid and type."""
    rng = random.Random()
    base, api_local = free_udp_block(n, rng), free_udp_block(n, rng)
    cfg = FleetConfig(vehicles=n, base_port=base, api_local_base=api_local, gcs_port=0, seed=7, world=spec,
                      utc_start=UTC0)  # fmt: skip
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        socks.append(s)
    fleet = Fleet(cfg)
    got: dict[int, dict[str, list[mavlink.MAVLink_message]]] = {}
    parser = [mavlink.MAVLink(None) for _ in range(n)]
    try:
        for _ in range(frames):
            fleet.step_frame()
            for i, s in enumerate(socks):
                while True:
                    try:
                        data = s.recv(65535)
                    except BlockingIOError:
                        break
                    for m in parser[i].parse_buffer(data) or []:
                        got.setdefault(m.get_srcSystem(), {}).setdefault(m.get_type(), []).append(m)
    finally:
        fleet.close()
        for s in socks:
            s.close()
    return got


def test_each_vehicle_boots_apart_reports_one_utc_and_its_own_home_altitude() -> None:
    spec = WorldSpec(clock_offset_s=0.5, clock_drift_ppm=200.0, home_alt_bias_m=0.6)
    n, frames = 3, 350  # 3.5 s of sim time: SYSTEM_TIME at 1 Hz, HOME_POSITION at 0.5 Hz
    world = World(spec, n, seed=7)
    got = _client_sees(spec, n, frames)
    alt0 = FleetConfig().home[2]
    for i in range(n):
        msgs = got[i + 1]
        st = msgs["SYSTEM_TIME"]
        assert len(st) >= 2
        for m in st:  # UTC of sim t = utc - UTC0; the boot clock = (t + offset) * rate, whole ms
            t_sim = m.time_unix_usec * 1e-6 - UTC0
            boot = (t_sim + world.clock_offset[i]) * world.clock_rate[i]
            assert 0 <= boot - m.time_boot_ms / 1000.0 < 1.1e-3
        pos = msgs["LOCAL_POSITION_NED"][-1]
        # the position's stamp is on the same boot clock: a frame's sim time (10 ms grid) near the end
        t_sim = pos.time_boot_ms / 1000.0 / world.clock_rate[i] - world.clock_offset[i]
        assert frames * 0.01 - 0.1 < t_sim < frames * 0.01 + 1e-3
        assert abs(t_sim * 100 - round(t_sim * 100)) < 0.12
        home = msgs["HOME_POSITION"][-1]
        assert home.altitude == pytest.approx((alt0 + world.home_alt_bias[i]) * 1000.0, abs=1.0)
        gpi = msgs["GLOBAL_POSITION_INT"][-1]
        assert gpi.alt == pytest.approx(home.altitude - pos.z * 1000.0, abs=2.0)  # the same origin error
    # two vehicles' stamps of one instant differ by their boot offsets
    a, b = got[1]["SYSTEM_TIME"][-1], got[2]["SYSTEM_TIME"][-1]
    d_boot = (a.time_boot_ms - b.time_boot_ms) / 1000.0 - (a.time_unix_usec - b.time_unix_usec) * 1e-6
    assert d_boot == pytest.approx(world.clock_offset[0] - world.clock_offset[1], abs=2e-3)


def test_failsafe_clock_wall_counts_wall_time_times_speed() -> None:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

    v = Vehicle.__new__(Vehicle)  # the timer alone: no fleet needed
    v.clock = lambda: 10.0  # type: ignore[method-assign]
    v.failsafe_wall_rate = None
    now = time.monotonic()
    assert v.timer_elapsed(9.0, now - 5.0) == pytest.approx(1.0, abs=1e-3)  # the smaller: a starved fleet waits
    assert v.timer_elapsed(5.0, now - 0.5) == pytest.approx(0.5, abs=1e-2)  # a speed-up does not fire it early
    v.failsafe_wall_rate = 2.0
    assert v.timer_elapsed(9.9, now - 1.0) == pytest.approx(2.0, abs=1e-2)  # wall x speed, whatever sim time says


def test_realism_table_names_real_fields() -> None:
    for preset in Realism:
        WorldSpec().with_realism(preset)  # every key is a WorldSpec field (replace would raise)
