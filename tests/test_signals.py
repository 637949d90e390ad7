"""Every long-running command stops cleanly on the first SIGINT or SIGTERM at any instant of its life, and a second
one during the shutdown is only noted; the children of ``fly`` and of ``sitl --processes`` end when their parent
dies, SIGKILL included (apps/stopping.py, apps/parent_death.py).

Instants: *at once* (the interpreter's own start-up: Python's defaults, nothing of ours to clean up yet), *the
handler's first instant* (the CLI installed it: /proc/PID/status shows SIGTERM caught; the command is importing or
starting), *later in the start-up*, and *running* (the command's ready line). Stop times are measured and printed
(``-s``); the deadlines only bound a hang (generous: the machine may be loaded)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
from proc_helpers import pids_with, wait_for

from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.apps import parent_death, stopping
from flycam_sitl.testing import ZenohRouter
from flycam_sitl.testing.ports import fleet_ports

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
STOP_DEADLINE_S = 60.0  # bounds a hang only; the measured times are printed
READY_DEADLINE_S = 240.0  # a loaded 2-core machine starts a fleet in 5-40 s
TEAM_GONE_S = 30.0  # bounds a hang; the target is 2 s, the measured time is printed


def _caught(pid: int) -> set[int]:
    """The signals process ``pid`` has a handler for (/proc/PID/status SigCgt)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                mask = int(line.split()[1], 16)
                return {s for s in range(1, 65) if mask >> (s - 1) & 1}
    except (OSError, ValueError):
        pass
    return set()


@dataclass
class Command:
    name: str
    argv: Callable[[Path], list[str]]
    ready: str  # printed once it runs
    running_code: int | None  # exit code of a stop once running (None: still starting up, 128 + the signal)


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ZenohRouter]:
    with ZenohRouter(tmp_path_factory.mktemp("router")) as r:
        yield r


def _commands(router: ZenohRouter) -> dict[str, Command]:
    zfile = str(router.client_config_file)

    def sitl(processes: int) -> Callable[[Path], list[str]]:
        def argv(_tmp: Path) -> list[str]:
            return ["sitl", "--vehicles", "2", "--processes", str(processes), *fleet_ports(2).cli_args()]

        return argv

    def agent(_tmp: Path) -> list[str]:  # no vehicle answers: it waits for one (start-up) until stopped
        return ["agent", "--id", "0", "--mavlink", f"udpin:127.0.0.1:{free_udp_block(1)}", "--mission", str(MISSION),
                "--zenoh", zfile, "--fleet", "sigtest"]  # fmt: skip

    def host(_tmp: Path) -> list[str]:  # a multi-agent host: its handler is the host's from the start
        ports = free_udp_block(2)
        return ["agent", "--id", "0-1", "--mavlink", f"udpin:127.0.0.1:{ports},udpin:127.0.0.1:{ports + 1}",
                "--sysid", "1,2", "--mission", str(MISSION), "--zenoh", zfile, "--fleet", "sigtest"]  # fmt: skip

    def target(_tmp: Path) -> list[str]:  # waits for its agents: the publishing loop runs
        return ["target", "--mission", str(MISSION), "--zenoh", zfile, "--fleet", "sigtest", "--wait-agents", "6"]

    return {
        "sitl": Command("sitl", sitl(1), "fleet ready", 0),
        "sitl-processes": Command("sitl-processes", sitl(2), "fleet ready", 0),
        "router": Command(
            "router", lambda _t: ["router", "--listen", f"tcp/127.0.0.1:{session.free_tcp_port()}"], "router ready", 0
        ),  # fmt: skip
        "agent": Command("agent", agent, "waiting for a vehicle", None),
        "agent-host": Command("agent-host", host, "waiting for a vehicle", 0),
        "target": Command("target", target, "waiting for 6 READY agents", 0),
        "view": Command(
            "view",
            lambda t: ["view", "--truth-shm", f"nofleet_{os.getpid()}", "--port", str(session.free_tcp_port())],
            "view: http",
            0,
        ),  # fmt: skip
    }


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as f:
        return subprocess.Popen([sys.executable, "-m", "flycam_sitl", *argv], stdout=f, stderr=subprocess.STDOUT)


def _stop_and_time(proc: subprocess.Popen[bytes], sig: int, again: int | None = None) -> float:
    """Stop time after ``sig``; ``again``: a second signal 0.05 s later, while it shuts down."""
    proc.send_signal(sig)
    t0 = time.monotonic()
    if again is not None:
        time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(again)
    try:
        proc.wait(STOP_DEADLINE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"still running {STOP_DEADLINE_S:g} s after {signal.Signals(sig).name}")
    return time.monotonic() - t0


def _tree_gone(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


# (signal, instant): both signals at the handler's first instant, then one each later in the start-up and running
CASES = [(signal.SIGINT, "handler"), (signal.SIGTERM, "handler"), (signal.SIGTERM, "startup"),
         (signal.SIGINT, "running")]  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(("sig", "instant"), CASES, ids=[f"{s.name}-{i}" for s, i in CASES])
@pytest.mark.parametrize("name", ["sitl", "sitl-processes", "router", "agent", "agent-host", "target", "view"])
def test_the_first_signal_stops_a_command_at_any_instant(name: str, sig: int, instant: str, router: ZenohRouter,
                                                          tmp_path: Path) -> None:  # fmt: skip
    cmd = _commands(router)[name]
    log = tmp_path / f"{name}.log"
    proc = _start(cmd.argv(tmp_path), log)
    try:
        assert wait_for(lambda: signal.SIGTERM in _caught(proc.pid) or proc.poll() is not None, 60, 0.002), log
        assert proc.poll() is None, log.read_text()
        if instant == "startup":
            time.sleep(0.5)  # importing, loading kernels, opening sockets or a session
        elif instant == "running":
            ok = wait_for(lambda: cmd.ready in log.read_text(errors="replace") or proc.poll() is not None,
                          READY_DEADLINE_S, 0.05)  # fmt: skip
            assert ok and proc.poll() is None, log.read_text()[-2000:]
        kids = _tree_gone(proc.pid)
        other = signal.SIGTERM if sig == signal.SIGINT else signal.SIGINT
        took = _stop_and_time(proc, sig, other if instant == "running" else None)  # running: a second one too
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text(errors="replace")
    print(f"{name} {signal.Signals(sig).name} at {instant}: stopped in {took:.2f} s, exit {proc.returncode}")
    assert "Traceback" not in text and "Exception ignored" not in text, text[-3000:]
    if cmd.ready in text and cmd.running_code is not None:
        assert proc.returncode == cmd.running_code, (proc.returncode, text[-2000:])
    else:
        assert proc.returncode == 128 + sig and f"stopped by {signal.Signals(sig).name}" in text, text[-2000:]
    assert wait_for(lambda: not any(k.is_running() and k.status() != psutil.STATUS_ZOMBIE for k in kids), 30), kids


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_sigterm_at_once_ends_the_interpreter_before_any_of_our_code_runs(tmp_path: Path) -> None:
    """Before the CLI's handler is installed SIGTERM has the kernel's default: the process ends at once."""
    proc = _start(["sitl", "--vehicles", "1", *fleet_ports(1).cli_args()], tmp_path / "sitl.log")
    took = _stop_and_time(proc, signal.SIGTERM)
    print(f"sitl SIGTERM at once: stopped in {took:.2f} s, exit {proc.returncode}")
    assert proc.returncode in (-signal.SIGTERM, 128 + signal.SIGTERM)


def test_a_second_signal_is_noted_and_never_interrupts(capfd: pytest.CaptureFixture[str]) -> None:
    """In-process: the first signal raises (start-up) or calls the stop callback (running); the next ones are
    written to stderr and ignored; a signal before the callback is registered is handed to it at once."""
    with stopping.installed("t"):
        with pytest.raises(stopping.Interrupted) as err:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        assert err.value.signum == signal.SIGTERM and stopping.requested() == signal.SIGTERM
        os.kill(os.getpid(), signal.SIGINT)  # shutting down: no KeyboardInterrupt
        time.sleep(0.01)
        got: list[int] = []
        stopping.on_stop(got.append)  # the stop came before: handed over at once
        assert got == [signal.SIGTERM]
    assert "t: SIGINT while stopping: ignored" in capfd.readouterr().err
    with stopping.installed("t"):
        ev = stopping.stop_event()
        os.kill(os.getpid(), signal.SIGINT)
        assert ev.wait(5)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # pytest's handler is back


def test_a_first_signal_swallowed_in_a_weakref_callback_is_raised_after_it(capfd: pytest.CaptureFixture[str]) -> None:
    """A signal whose handler runs inside a weakref callback (as importlib's module-lock callback during an import
    at start-up): Python cannot raise Interrupted there and would print "Exception ignored" and go on; the signal
    is delivered again and raised just after the callback, and nothing is printed."""
    import weakref

    class Obj:
        pass

    def callback(_ref: object) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)  # the handler runs here, inside the callback

    with stopping.installed("t"):
        obj = Obj()
        ref = weakref.ref(obj, callback)
        with pytest.raises(stopping.Interrupted) as err:
            del obj  # the callback runs now
            time.sleep(2)
        assert err.value.signum == signal.SIGTERM and stopping.requested() == signal.SIGTERM
        assert ref() is None
        os.kill(os.getpid(), signal.SIGINT)  # the first one was taken: this one is only noted
        time.sleep(0.01)
    err_text = capfd.readouterr().err
    assert "Exception ignored" not in err_text and "Traceback" not in err_text, err_text
    assert "t: SIGINT while stopping: ignored" in err_text
    assert sys.unraisablehook is sys.__unraisablehook__ or sys.unraisablehook is not stopping._unraisable


def test_a_child_whose_parent_died_before_it_watched_stops_at_once() -> None:
    """The race: the parent died before the child asked for the parent-death signal; it stops at once."""
    code = ("import os, signal, time\n"
            "from flycam_sitl.apps import parent_death, stopping\n"
            "with stopping.installed('c'):\n"
            "    try:\n"
            "        parent_death.watch_parent()\n"
            "        time.sleep(30)\n"
            "    except stopping.Interrupted as exc:\n"
            "        print('stopped by', exc, parent_death.orphaned())\n")  # fmt: skip
    env = {**os.environ, parent_death.ENV: "1"}  # a "parent" that is not ours: as if ours had died already
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "stopped by SIGTERM True", out
    assert parent_death.child_env({}) == {parent_death.ENV: str(os.getpid())}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_sitl_processes_workers_end_when_the_parent_is_killed(tmp_path: Path) -> None:
    log = tmp_path / "sitl.log"
    proc = _start(["sitl", "--vehicles", "4", "--processes", "2", *fleet_ports(4).cli_args()], log)
    try:
        ok = wait_for(lambda: "fleet ready" in log.read_text() or proc.poll() is not None, READY_DEADLINE_S, 0.05)
        assert ok and proc.poll() is None, log.read_text()[-2000:]
        workers = [k for k in psutil.Process(proc.pid).children() if "sitl.worker" in " ".join(k.cmdline())]
        assert len(workers) == 2
    finally:
        proc.kill()
        proc.wait()
    t0 = time.monotonic()
    _gone, alive = psutil.wait_procs(workers, timeout=TEAM_GONE_S)
    print(f"sitl --processes 2: workers gone {time.monotonic() - t0:.2f} s after kill -9 of the parent")
    assert alive == [], alive


def _fly(out: Path) -> tuple[subprocess.Popen[bytes], Path]:
    stdout = out.parent / f"{out.name}.out"
    with open(stdout, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out),
                                 "--speed", "2"], stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    return proc, stdout


def _team(out: Path, fly_pid: int) -> list[int]:
    """The processes of a fly run (fly, SITL, target, agents: their command lines name the output directory)."""
    return [p for p in pids_with(str(out)) if p != os.getpid() and _alive(p)] + ([fly_pid] if _alive(fly_pid) else [])


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("when", ["start-up", "target started"])
def test_kill_9_of_fly_leaves_no_process_of_its_team(when: str, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc, stdout = _fly(out)
    try:
        ok = wait_for(lambda: when in stdout.read_text(errors="replace") or proc.poll() is not None,
                      READY_DEADLINE_S, 0.05)  # fmt: skip
        assert ok and proc.poll() is None, stdout.read_text()[-3000:]
        assert wait_for(lambda: len(pids_with(str(out))) >= 8, 60), pids_with(str(out))  # sitl, target, agents
    finally:
        proc.kill()
        proc.wait()
    t0 = time.monotonic()
    gone = wait_for(lambda: _team(out, proc.pid) == [], TEAM_GONE_S, 0.02)
    took = time.monotonic() - t0
    print(f"fly kill -9 at {when!r}: team gone {took:.2f} s later")
    assert gone, [" ".join(psutil.Process(p).cmdline()) for p in _team(out, proc.pid)]
    logs = {p.name: p.read_text(errors="replace") for p in (out / "logs").glob("*.log")}
    assert not [n for n, t in logs.items() if "Traceback" in t], {n: t[-1500:] for n, t in logs.items()}


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("hosts", [0, 2], ids=["agents", "agent-hosts"])
def test_signals_during_fly_s_shutdown_are_noted_and_the_outputs_are_whole(hosts: int, tmp_path: Path) -> None:
    """SIGTERM once the agents are up, then SIGTERM and SIGINT again while fly stops its processes and writes its
    outputs: exit 130, every output whole, no traceback anywhere, no process left; with multi-agent hosts too."""
    out = tmp_path / "twice"
    stdout = tmp_path / "twice.out"
    extra = ["--agent-hosts", str(hosts)] if hosts else []
    with open(stdout, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out),
                                 "--speed", "2", *extra], stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    try:

        def agents_up() -> bool:  # every child runs our code (an agent looks for its vehicle, the target for time)
            logs = {p: p.stem.split("_")[0] for p in (out / "logs").glob("*.log") if p.stem.startswith(("agent", "t"))}
            said = [name in p.read_text(errors="replace") for p, name in logs.items()]
            return len(said) == (hosts or 6) + 1 and all(said)

        ok = wait_for(lambda: agents_up() or proc.poll() is not None, READY_DEADLINE_S, 0.05)
        assert ok and proc.poll() is None, stdout.read_text()[-3000:]
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGTERM):
            time.sleep(0.2)
            if proc.poll() is None:
                proc.send_signal(sig)
        assert proc.wait(STOP_DEADLINE_S * 2) == 130, stdout.read_text()[-3000:]
        print(f"fly (agent hosts {hosts}) stopped {time.monotonic() - t0:.2f} s after the first SIGTERM")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = stdout.read_text(errors="replace")
    assert "interrupted; every process stopped" in text and "Traceback" not in text, text[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["exit"] == "INTERRUPTED" and "SIGTERM" in m["reason"], m["reason"]
    assert all(code in (0, 128 + signal.SIGTERM) for code in m["exit_codes"].values()), m["exit_codes"]
    logs = {p.name: p.read_text(errors="replace") for p in (out / "logs").glob("*.log")}
    assert not [n for n, t in logs.items() if "Traceback" in t], {n: t[-1500:] for n, t in logs.items()}
    assert wait_for(lambda: _team(out, proc.pid) == [], TEAM_GONE_S), _team(out, proc.pid)
