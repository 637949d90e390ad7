"""Zenoh beyond loopback (issue 11 §2): TLS, user/password authentication and the mission's access control on the
router, with real sessions on 127.0.0.1 (scouting off, every session closed)."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from proc_helpers import PATIENCE
from zenoh_certs import Pki, make_pki

from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.acl import AclIdentity, acl_for_mission
from flycam_sitl.adapters.zenoh_bus.security import ZenohSecurity, read_users_file, security_from
from flycam_sitl.apps import router
from flycam_sitl.apps.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"  # 6 cameras
#: the cell the test agents publish in (keys by spatial cell; the ACL allows an agent its key in any cell)
CELL = (0, 0, 0)
FLEET = "sec"
PASSWORDS = {"agent0": "pw-a0", "agent1": "pw-a1", "target": "pw-t", "observer": "pw-o", "intruder": "pw-i",
             "traffic": "pw-tr"}


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    return make_pki(tmp_path_factory.mktemp("pki"), clients=("agent0", "agent1", "observer"))


@pytest.fixture(scope="module")
def users(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("users") / "users.txt"
    p.write_text("".join(f"{u}:{pw}\n" for u, pw in PASSWORDS.items()))
    return p


# --- units: the generated access control and the security settings ---------------------------------------------


def test_acl_for_mission_gives_each_agent_only_its_own_keys() -> None:
    acl = acl_for_mission(FLEET, 3, hosts={"hostB": [1, 2]})
    doc = acl.to_json()
    assert doc["default_permission"] == "deny" and doc["enabled"] is True
    rules = {r["id"]: r for r in doc["rules"]}
    assert rules["publish agent0"]["key_exprs"] == [keys.agent_state_any_cell(FLEET, 0)]
    assert rules["publish agent0"]["flows"] == ["ingress"]
    assert rules["token agent0"]["key_exprs"] == [keys.agent_alive_any_cell(FLEET, 0)]
    assert rules["publish hostB"]["key_exprs"] == [keys.agent_state_any_cell(FLEET, i) for i in (1, 2)]
    assert rules["publish target"]["key_exprs"] == [keys.target_state(FLEET)]
    assert rules["token target"]["key_exprs"] == [keys.target_alive(FLEET)]
    assert "put" not in rules["read"]["messages"] and rules["read"]["flows"] == ["ingress"]
    assert sorted(acl.users()) == ["agent0", "hostB", "observer", "router", "target", "traffic"]
    policies = {tuple(p["subjects"]): p["rules"] for p in doc["policies"]}
    assert policies[("user agent0",)] == ["read", "deliver", "publish agent0", "token agent0"]
    assert policies[("observers",)] == ["read", "deliver"]
    assert {"id": "user agent0", "usernames": ["agent0"]} in doc["subjects"]
    by_cert = acl_for_mission(FLEET, 2, identity=AclIdentity.CERT_COMMON_NAME).to_json()
    assert {"id": "user agent1", "cert_common_names": ["agent1"]} in by_cert["subjects"]
    cfg = zenoh.Config()
    acl.apply(cfg)  # zenoh accepts the section
    assert json.loads(cfg.get_json("access_control"))["rules"][0]["id"] == "read"
    for bad, match in (({"h": [3]}, "not a camera"), ({"h": [0], "g": [0]}, "both"), ({"observer": [0]}, "two roles")):
        with pytest.raises(ValueError, match=match):
            acl_for_mission(FLEET, 3, hosts=bad)
    with pytest.raises(ValueError, match="fleet name"):
        acl_for_mission("a/b", 3)


def test_security_settings_from_options_environment_and_files(pki: Pki, users: Path, tmp_path: Path) -> None:
    pw = tmp_path / "pw"
    pw.write_text("from-file\n")
    env = {"FLYCAM_ZENOH_TLS_CA": str(pki.ca), "FLYCAM_ZENOH_USER": "agent0", "FLYCAM_ZENOH_PASSWORD": "from-env"}
    s = security_from(environ=env)
    assert (s.tls_ca, s.user, s.password) == (pki.ca, "agent0", "from-env")
    assert "from-env" not in repr(s)
    assert security_from(user="agent1", password_file=str(pw), environ=env).password == "from-file"
    assert security_from(environ={}) == ZenohSecurity()
    cfg = session.client_config("tls/127.0.0.1:7447")
    cert, key = pki.client("agent0")
    ZenohSecurity(tls_ca=pki.ca, tls_cert=cert, tls_key=key, user="agent0", password="x").apply(cfg)
    assert json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) == str(pki.ca)
    assert json.loads(cfg.get_json("transport/link/tls/connect_certificate")) == str(cert)
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "agent0"
    assert read_users_file(users) == list(PASSWORDS)
    bad_users = tmp_path / "bad_users"
    bad_users.write_text("agent0:x\nno-colon\n")
    not_pem = tmp_path / "x.pem"
    not_pem.write_text("hello")
    for kwargs, match in (
        ({"tls_ca": tmp_path / "missing.pem"}, "cannot read"),
        ({"tls_ca": not_pem}, "not a PEM file"),
        ({"tls_cert": cert}, "go together"),
        ({"user": "agent0"}, "has no password"),
        ({"password": "x"}, "without a user"),
        ({"user": "a:b", "password": "x"}, "must be 1-64"),
        ({"mtls": True, "tls_ca": pki.ca}, "mTLS needs"),
        ({"users_file": bad_users}, "line 2"),
    ):
        with pytest.raises(ValueError, match=match):
            ZenohSecurity(**kwargs)  # type: ignore[arg-type]


def test_router_options_build_a_secure_config(pki: Pki, users: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(["router", "--listen", "tls/127.0.0.1:7447", "--zenoh-tls-cert",
                                      str(pki.server_cert), "--zenoh-tls-key", str(pki.server_key), "--users",
                                      str(users), "--acl-mission", str(MISSION), "--acl-host", "h=4-5"])  # fmt: skip
    cfg, acl = router.router_config(args)
    assert acl is not None and "h" in acl.users() and "agent5" not in acl.users()
    assert json.loads(cfg.get_json("transport/link/tls/listen_certificate")) == str(pki.server_cert)
    assert json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) == str(users)
    assert json.loads(cfg.get_json("access_control/enabled")) is True
    assert router.run(build_parser().parse_args(["router", "--users", str(pki.ca)])) == 2  # not a users file
    assert router.run(build_parser().parse_args(["router", "--print-acl"])) == 2  # needs --acl-mission
    capsys.readouterr()
    assert router.run(build_parser().parse_args(["router", "--acl-mission", str(MISSION), "--print-acl"])) == 0
    printed = json.loads(capsys.readouterr().out)["access_control"]
    assert printed == acl_for_mission("fc6_straight", 6).to_json()


def test_every_session_command_takes_the_security_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_sitl.apps.cli import main

    missing = str(tmp_path / "missing.pem")
    common = ["--mission", str(MISSION), "--zenoh-tls-ca", missing]
    for argv in (["agent", "--id", "0", "--mavlink", "udpin:127.0.0.1:14540", *common], ["target", *common]):
        assert main(argv) == 2, argv
        assert f"TLS CA {missing}: cannot read" in capsys.readouterr().err
    args = build_parser().parse_args(["view", "--truth-shm", "x", "--zenoh-user", "observer",
                                      "--zenoh-password-file", "pw"])  # fmt: skip
    assert (args.zenoh_user, args.zenoh_password_file) == ("observer", "pw")
    for cmd in ("agent", "target", "view", "router"):
        with pytest.raises(SystemExit):  # never a password option on the command line
            build_parser().parse_args([cmd, "--zenoh-password", "x"])
    capsys.readouterr()


# --- real sessions ------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def secure_router(pki: Pki, users: Path, *extra: str) -> Iterator[str]:
    """A router in this process on tls/127.0.0.1:PORT with the users file and the access control of MISSION."""
    ep = f"tls/127.0.0.1:{session.free_tcp_port()}"
    args = build_parser().parse_args(["router", "--listen", ep, "--zenoh-tls-cert", str(pki.server_cert),
                                      "--zenoh-tls-key", str(pki.server_key), "--users", str(users),
                                      "--acl-mission", str(MISSION), "--fleet", FLEET, *extra])  # fmt: skip
    cfg, _ = router.router_config(args)
    with session.open_session(cfg):
        yield ep


def client(ep: str, ca: Path | None, user: str | None = None, password: str | None = None, **tls: Path) -> zenoh.Config:
    cfg = session.client_config(ep)
    ZenohSecurity(tls_ca=ca, user=user, password=password, **tls).apply(cfg)  # type: ignore[arg-type]
    return cfg


def as_user(ep: str, pki: Pki, user: str) -> zenoh.Config:
    return client(ep, pki.ca, user, PASSWORDS[user])


def test_refused_without_credentials_or_with_a_wrong_ca(pki: Pki, users: Path, tmp_path: Path) -> None:
    other = make_pki(tmp_path / "other")
    with secure_router(pki, users) as ep:
        with session.open_session(as_user(ep, pki, "agent0"), timeout_s=10) as z:
            assert str(z.zid())
        for cfg in (client(ep, pki.ca), client(ep, pki.ca, "agent0", "wrong"), client(ep, other.ca, "agent0", "pw-a0"),
                    client(ep.replace("tls/", "tcp/"), None, "agent0", "pw-a0")):  # fmt: skip
            with pytest.raises(ConnectionError, match="refused the session"):
                session.open_session(cfg, timeout_s=20).close()


class Recorder:
    """Every data sample (key -> payloads) from other sessions and liveliness change (key, kind) a session sees on
    the fleet's keys (its own puts would reach it inside the session, not through the router)."""

    def __init__(self, z: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.data: Counter[tuple[str, bytes]] = Counter()
        self.alive: list[tuple[str, str]] = []
        self._subs = [z.declare_subscriber(f"flycam/{FLEET}/**", self._on_data, allowed_origin=zenoh.Locality.REMOTE),
                      z.liveliness().declare_subscriber(f"@flycam/{FLEET}/alive/**", self._on_alive, history=True)]

    def _on_data(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.data[(str(s.key_expr), s.payload.to_bytes())] += 1

    def _on_alive(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.alive.append((str(s.key_expr), str(s.kind).split(".")[-1]))

    def wait(self, what: tuple[str, bytes], n: int = 1, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if self.data[what] >= n:
                    return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def _put_until_seen(pub: zenoh.Session, key: str, rec: Recorder, n: int = 5) -> None:
    for _ in range(200):
        pub.put(key, b"ok")
        if rec.wait((key, b"ok"), n, timeout=0.05):
            return
    raise AssertionError(f"{key} never reached the observer")


def test_agents_cannot_spoof_each_other_nor_the_target(pki: Pki, users: Path) -> None:
    a0_key, a1_key, t_key = keys.agent_state(FLEET, CELL, 0), keys.agent_state(FLEET, CELL, 1), keys.target_state(FLEET)
    with (secure_router(pki, users) as ep, zenoh.open(as_user(ep, pki, "agent0")) as a0,
          zenoh.open(as_user(ep, pki, "agent1")) as a1, zenoh.open(as_user(ep, pki, "target")) as tg,
          zenoh.open(as_user(ep, pki, "observer")) as ob,
          zenoh.open(as_user(ep, pki, "intruder")) as intr):  # fmt: skip
        tokens = [a0.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 0)),
                  a0.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 1)),  # spoofed token
                  tg.liveliness().declare_token(keys.target_alive(FLEET))]  # fmt: skip
        rec, spy = Recorder(ob), Recorder(intr)  # ob declared after the tokens: sees them through history
        try:
            _put_until_seen(a0, a0_key, rec)  # subscriptions are in place once agent 0's own state arrives
            for _ in range(5):
                a1.put(a0_key, b"spoof")  # agent 1 as agent 0
                a1.put(t_key, b"spoof")  # agent 1 as the target
                tg.put(a1_key, b"spoof")  # the target as agent 1
                ob.put(a0_key, b"spoof")  # a read-only observer
                intr.put(a0_key, b"spoof")  # an authenticated user the access control does not know
                intr.put(f"flycam/{FLEET}/agent/7/state", b"spoof")
            _put_until_seen(a1, a1_key, rec)  # each sender's own state after its spoofs: those had their chance
            _put_until_seen(tg, t_key, rec)
            _put_until_seen(a0, a0_key, rec, 10)
            with rec.lock:
                assert not [k for k in rec.data if k[1] == b"spoof"], rec.data
                assert set(rec.alive) == {(keys.agent_alive(FLEET, CELL, 0), "PUT"), (keys.target_alive(FLEET), "PUT")}
            with spy.lock:
                assert not spy.data and not spy.alive  # the intruder cannot subscribe
        finally:
            rec.close()
            spy.close()
            for t in tokens:
                t.undeclare()


def test_the_traffic_bridge_publishes_traffic_only_and_nobody_else_can(pki: Pki, users: Path) -> None:
    """User ``traffic`` (the bridge) may publish traffic states and nothing else; no agent may publish traffic."""
    tr_key, a0_key = keys.traffic_state(FLEET, CELL, 1), keys.agent_state(FLEET, CELL, 0)
    with (secure_router(pki, users) as ep, zenoh.open(as_user(ep, pki, "agent0")) as a0,
          zenoh.open(as_user(ep, pki, "traffic")) as tr, zenoh.open(as_user(ep, pki, "observer")) as ob):  # fmt: skip
        rec = Recorder(ob)
        try:
            _put_until_seen(tr, tr_key, rec)
            for _ in range(5):
                a0.put(keys.traffic_state(FLEET, CELL, 0), b"spoof")  # an agent as traffic (even its own vehicle)
                tr.put(a0_key, b"spoof")  # the bridge as an agent
                tr.put(keys.target_state(FLEET), b"spoof")  # the bridge as the target
            token = tr.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 1))  # the bridge as agent 1: denied
            _put_until_seen(a0, a0_key, rec)
            _put_until_seen(tr, tr_key, rec, 10)
            with rec.lock:
                assert not [k for k in rec.data if k[1] == b"spoof"], rec.data
                assert (keys.agent_alive(FLEET, CELL, 1), "PUT") not in rec.alive
            token.undeclare()
        finally:
            rec.close()


def test_mutual_tls_names_clients_by_certificate(pki: Pki, users: Path) -> None:
    with secure_router(pki, users, "--zenoh-tls-ca", str(pki.ca), "--zenoh-mtls", "--acl-by-cert") as ep:
        with pytest.raises(ConnectionError, match="refused the session"):  # no client certificate
            session.open_session(as_user(ep, pki, "agent0"), timeout_s=20).close()

        def with_cert(name: str) -> zenoh.Config:
            cert, key = pki.client(name)
            return client(ep, pki.ca, name, PASSWORDS[name], tls_cert=cert, tls_key=key)

        with zenoh.open(with_cert("agent0")) as a0, zenoh.open(with_cert("observer")) as ob:
            rec = Recorder(ob)
            try:
                a0.put(keys.agent_state(FLEET, CELL, 1), b"spoof")
                _put_until_seen(a0, keys.agent_state(FLEET, CELL, 0), rec)
                with rec.lock:
                    assert (keys.agent_state(FLEET, CELL, 1), b"spoof") not in rec.data
            finally:
                rec.close()


@pytest.mark.slow
def test_router_and_target_processes_over_tls_with_users_and_acl(pki: Pki, users: Path, tmp_path: Path) -> None:
    """`flycam-sitl router` and `flycam-sitl target` as processes: TLS, the password from the environment only."""
    import os
    import signal
    import subprocess
    import sys

    from flycam_sitl.adapters.zenoh_bus import codec

    ep = f"tls/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "client.json5", ep)
    cli = [sys.executable, "-m", "flycam_sitl"]
    rproc = subprocess.Popen([*cli, "router", "--listen", ep, "--zenoh-tls-cert", str(pki.server_cert),
                              "--zenoh-tls-key", str(pki.server_key), "--users", str(users),
                              "--acl-mission", str(MISSION), "--fleet", FLEET],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    target_argv = [*cli, "target", "--mission", str(MISSION), "--fleet", FLEET, "--zenoh", str(zfile),
                   "--zenoh-tls-ca", str(pki.ca), "--wait-agents", "0", "--speed", "4"]  # fmt: skip
    env = {**os.environ, "FLYCAM_ZENOH_USER": "target"}
    tproc = None
    try:
        assert rproc.stdout is not None and rproc.stdout.readline().strip() == "router ready"
        wrong = subprocess.run(target_argv, env={**env, "FLYCAM_ZENOH_PASSWORD": "wrong"}, capture_output=True,
                               text=True, timeout=60)  # fmt: skip
        assert wrong.returncode == 1 and "refused the session" in wrong.stderr, wrong.stderr
        tproc = subprocess.Popen(target_argv, env={**env, "FLYCAM_ZENOH_PASSWORD": PASSWORDS["target"]},
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
        with zenoh.open(as_user(ep, pki, "observer")) as ob:
            rec = Recorder(ob)
            try:
                end = time.monotonic() + PATIENCE * 30
                while time.monotonic() < end and not any(k == keys.target_state(FLEET) for k, _ in rec.data):
                    time.sleep(0.05)
                with rec.lock:
                    payloads = [p for (k, p) in rec.data if k == keys.target_state(FLEET)]
                    alive = list(rec.alive)
            finally:
                rec.close()
        assert payloads, "the observer never heard the target"
        assert codec.decode_target(payloads[0]).size[0] > 0
        assert (keys.target_alive(FLEET), "PUT") in alive
    finally:
        for p in (tproc, rproc):
            if p is not None:
                p.send_signal(signal.SIGTERM)
                p.wait(10)
    assert tproc is not None and tproc.returncode == 0, tproc.stderr.read() if tproc.stderr else ""
    assert rproc.returncode == 0, rproc.stderr.read() if rproc.stderr else ""


def test_two_linked_routers_enforce_the_acl_on_both_hosts(pki: Pki, users: Path, tmp_path: Path) -> None:
    """Host A's router (TLS) and host B's router, which connects to A as user `router` and knows A by the common
    name of A's certificate: an agent on A reaches an observer on B, and B's agent 1 cannot spoof agent 0."""
    routers_users = tmp_path / "users.txt"
    routers_users.write_text(users.read_text() + "router:pw-r\n")
    (tmp_path / "pw-r").write_text("pw-r\n")
    b_ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with secure_router(pki, routers_users) as a_ep:
        args = build_parser().parse_args(["router", "--listen", b_ep, "--connect", a_ep, "--zenoh-tls-ca", str(pki.ca),
                                          "--zenoh-user", "router", "--zenoh-password-file", str(tmp_path / "pw-r"),
                                          "--users", str(routers_users), "--acl-mission", str(MISSION), "--fleet",
                                          FLEET, "--acl-router-cert", "localhost"])  # fmt: skip
        b_cfg, _ = router.router_config(args)
        with (session.open_session(b_cfg), zenoh.open(as_user(a_ep, pki, "agent0")) as a0,
              zenoh.open(client(b_ep, None, "agent1", PASSWORDS["agent1"])) as b1,
              zenoh.open(client(b_ep, None, "observer", PASSWORDS["observer"])) as ob):  # fmt: skip
            rec = Recorder(ob)
            try:
                _put_until_seen(a0, keys.agent_state(FLEET, CELL, 0), rec)  # A -> B
                for _ in range(5):
                    b1.put(keys.agent_state(FLEET, CELL, 0), b"spoof")
                _put_until_seen(b1, keys.agent_state(FLEET, CELL, 1), rec)
                with rec.lock:
                    assert (keys.agent_state(FLEET, CELL, 0), b"spoof") not in rec.data
            finally:
                rec.close()


def test_the_agents_bus_code_works_through_the_acl(pki: Pki, users: Path) -> None:
    """The agents' own bus pieces (state publisher, liveliness token, NeighbourTable) over the secure router: an
    observer's table holds agents 0 and 1, and never agent 1's forged state of agent 0."""
    import numpy as np

    from flycam_sitl.adapters.zenoh_bus import codec
    from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable

    def state(i: int, t: float, x: float) -> bytes:
        return codec.encode_agent(codec.AgentState(agent_id=i, t=t, x=np.array([x, 0.0, -5.0]), v=np.zeros(3)))

    with (secure_router(pki, users) as ep, zenoh.open(as_user(ep, pki, "agent0")) as a0,
          zenoh.open(as_user(ep, pki, "agent1")) as a1, zenoh.open(as_user(ep, pki, "observer")) as ob,
          NeighbourTable(own_id=-1, stale_after_s=5.0).attached(ob, FLEET) as table):  # fmt: skip
        tokens = [a0.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 0)),
                  a1.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 1))]  # fmt: skip
        pubs = [session.state_publisher(a0, keys.agent_state(FLEET, CELL, 0)),
                session.state_publisher(a1, keys.agent_state(FLEET, CELL, 1)),
                session.state_publisher(a1, keys.agent_state(FLEET, CELL, 0))]  # agent 1's forgery of agent 0
        try:
            for k in range(250):
                t = 0.04 * k
                pubs[2].put(state(0, t + 100.0, 99.0))  # newer than agent 0's own: would win if it arrived
                pubs[0].put(state(0, t, 1.0))
                pubs[1].put(state(1, t, 2.0))
                if table.present_ids() == [0, 1] and table.accepted >= 20:
                    break
                time.sleep(0.02)
            got = table.last_states()
            assert sorted(got) == [0, 1], got
            assert float(got[0].x[0]) == 1.0 and float(got[1].x[0]) == 2.0
            assert table.rejected == 0
        finally:
            for p in pubs:
                p.undeclare()
            for tok in tokens:
                tok.undeclare()
