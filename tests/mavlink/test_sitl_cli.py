"""The `flycam-sitl sitl` command: bad arguments, start-up lines, clean exit on SIGTERM/SIGINT, subprocess API."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import PATIENCE, cli_in_process
from sitl_gcs import MockGCS, fleet_ports

from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

CMD = [sys.executable, "-m", "flycam_sitl", "sitl"]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--vehicles", "0"], "--vehicles"),
        (["--vehicles", "many"], "--vehicles"),
        (["--speed", "fast"], "--speed"),
        (["--speed", "-1"], "--speed"),
        (["--home", "47.3,8.5"], "--home"),
        (["--home", "95,8.5,400"], "--home"),
        (["--base-port", "70000"], "--base-port"),
        (["--vehicles", "10", "--base-port", "65530"], "--base-port"),
        (["--vehicles", "260", "--sysid-base", "7"], "--sysid-base 7"),
        (["--vehicles", "10", "--sysid-base", "247"], "--sysid-base 247"),
        (["--sysid-base", "0"], "--sysid-base"),
        (["--sysid-base", "256"], "--sysid-base"),
        (["--vehicles", "20", "--base-port", "14580"], "ports collide"),
        (["--vehicles", "300", "--gcs-port", "65535"], "--gcs-port: GCS ports 65535..65536"),
        (["--airframe", "/nonexistent/frame.toml"], "frame.toml"),
        (["--signing-key", "/nonexistent/key"], "/nonexistent/key"),
        (["--physics-rate", "nan"], "--physics-rate"),
        (["--telemetry-encoder", "fast"], "--telemetry-encoder"),
        (["--inbound", "numba"], "--inbound"),
        (["--flight-log", "-1"], "--flight-log"),
        (["--flight-log", "1e9"], "--flight-log"),
        (["--flight-log", "nan"], "--flight-log"),
    ],
)
def test_bad_arguments_one_line_exit_2(args, needle):
    out = cli_in_process("sitl", *args)
    assert out.returncode == 2
    err = out.stderr.strip().splitlines()
    assert len(err) == 1 and "error" in err[0] and needle in err[0], out.stderr


def test_bad_airframe_field_names_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    src = (Path(__file__).resolve().parents[2] / "vehicles" / "x500.toml").read_text()
    bad.write_text(src.replace("mass = 2.0", "mass = -1.0"))
    out = cli_in_process("sitl", "--airframe", str(bad))
    assert out.returncode == 2 and "bad.toml" in out.stderr and "mass" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_prints_vehicles_and_exits_cleanly_on_signal(sig):
    ports = fleet_ports(3)
    gcs = MockGCS(ports["gcs_port"])
    args = [*CMD, "--vehicles", "3", *[f"--{k.replace('_', '-')}={v}" for k, v in ports.items()]]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(5)]
        assert lines[0].startswith("address rule: vehicle i -> block b = i // 250, sysid 1 + i % 250")
        assert [x.split()[3] for x in lines[1:4]] == ["1", "2", "3"]  # "vehicle i: sysid N ..."
        assert f"-> 127.0.0.1:{ports['base_port'] + 2}" in lines[3]
        assert lines[4].startswith("fleet ready")
        for s in (1, 2, 3):
            gcs.wait_heartbeat(s)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=PATIENCE * 15)
        assert proc.returncode == 0, err
        assert "fleet stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
        gcs.close()


def test_fleet_process_publishes_ground_truth():
    ports = fleet_ports(2)
    gcs = MockGCS(ports["gcs_port"])
    try:
        with FleetProcess(FleetConfig(vehicles=2, speed=3.0, **ports)) as proc:
            gcs.wait_heartbeat(1)
            assert gcs.arm(1) == 0 and gcs.command(1, 22, *[math.nan] * 7) == 0
            gcs.wait(lambda: proc.truth()[1][0, 2] < -2.4, 15, "truth shows the climb")
            t, data, spawn = proc.truth()
            assert data.shape == (2, 23) and spawn.shape == (2, 3) and np.isfinite(data).all()
            assert t > 0 and abs(data[1, 1] - spawn[1, 1]) < 1e-9 and data[1, 22] == 1.0  # vehicle 2 on its spot
            rc = proc.stop()
            assert rc == 0
    finally:
        gcs.close()
