"""docker/: the compose file parses, every service runs a valid flycam-sitl command, referenced files exist.
(No Docker engine on CI: this is what can be checked without one.)"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.apps.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker" / "compose.yaml"


def _services() -> dict[str, dict]:  # type: ignore[type-arg]
    doc = yaml.safe_load(COMPOSE.read_text())
    return doc["services"]  # type: ignore[no-any-return]


def test_every_command_is_a_valid_cli_invocation() -> None:
    services = _services()
    assert {"router", "sitl", "target"} <= set(services)
    parser = build_parser()
    for name, svc in services.items():
        cmd = svc["command"]
        assert isinstance(cmd, list) and all(isinstance(a, str) for a in cmd), name
        args = parser.parse_args(cmd)  # exits (SystemExit) on an invalid invocation
        assert args.command == cmd[0], name
        for value in cmd:  # relative paths resolve inside the image's /app = the repository root
            if re.match(r"^(mission|vehicles|docker)/", value):
                assert (ROOT / value).is_file(), f"{name}: {value} missing"
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["flycam-sitl"]' in dockerfile
    for d in ("flycam_sitl", "vehicles", "mission", "docker"):
        assert f"COPY {d} ./{d}" in dockerfile


def test_agents_cover_the_mission_and_match_the_fleet() -> None:
    services = _services()
    parser = build_parser()
    agents = {n: parser.parse_args(s["command"]) for n, s in services.items() if s["command"][0] == "agent"}
    sitl = parser.parse_args(services["sitl"]["command"])
    target = parser.parse_args(services["target"]["command"])
    mission = load_mission(ROOT / target.mission)
    assert sorted(a.id for a in agents.values()) == list(range(mission.formation.cameras))
    assert sitl.vehicles == mission.formation.cameras
    assert sitl.bind == "0.0.0.0"  # reachable from the other containers
    for a in agents.values():
        assert a.mission == target.mission
        assert a.mavlink == f"udpout:sitl:{14580 + a.id}"  # vehicle i's API link (PX4 port convention)
        assert services[f"agent{a.id}"]["depends_on"] == ["router", "sitl"]
        assert a.zenoh == target.zenoh
    router = parser.parse_args(services["router"]["command"])
    assert router.listen == ["tcp/0.0.0.0:7447"]
    cfg = session.load_config_file(ROOT / target.zenoh)
    assert cfg.get_json("mode") == '"client"'
    assert "tcp/router:7447" in cfg.get_json("connect/endpoints")
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("transport/link/tx/lease") == "1000"


SECURE = ROOT / "docker" / "compose.secure.yaml"


def test_secure_overlay_is_consistent_and_keeps_secrets_out_of_commands() -> None:
    """compose.secure.yaml over compose.yaml: TLS router with users and the mission's ACL; each client's user is the
    one the ACL lets publish its keys; passwords only as compose secrets; no secret baked into the image."""
    base, secure = _services(), yaml.safe_load(SECURE.read_text())
    parser = build_parser()
    router = parser.parse_args(secure["services"]["router"]["command"])
    assert router.listen == ["tls/0.0.0.0:7447"] and router.users and router.zenoh_tls_cert and router.zenoh_tls_key
    target = parser.parse_args(base["target"]["command"])
    assert router.acl_mission == target.mission
    mission = load_mission(ROOT / router.acl_mission)
    from flycam_sitl.adapters.zenoh_bus.acl import acl_for_mission

    acl_users = set(acl_for_mission(mission.name, mission.formation.cameras).users())
    declared = set(secure["secrets"])
    assert {"router_key", "zenoh_users"} <= declared and set(secure["services"]["router"]["secrets"]) <= declared
    for name, svc in secure["services"].items():
        if name == "router":
            continue
        env, cmd = svc["environment"], base[name]["command"]
        user = env["FLYCAM_ZENOH_USER"]
        assert user == ("target" if name == "target" else f"agent{parser.parse_args(cmd).id}"), name
        assert user in acl_users and svc["secrets"] == [user] and user in declared, name
        assert env["FLYCAM_ZENOH_PASSWORD_FILE"] == f"/run/secrets/{user}"
        assert "FLYCAM_ZENOH_PASSWORD" not in env and env["FLYCAM_ZENOH_TLS_CA"] == "/certs/ca.pem"
        assert "./zenoh-client-tls.json5:/app/docker/zenoh-client.json5:ro" in svc["volumes"]
    for svc in secure["services"].values():
        assert not any("password" in a.lower() and "file" not in a.lower() for a in svc.get("command", []))
    cfg = session.load_config_file(ROOT / "docker" / "zenoh-client-tls.json5")
    assert cfg.get_json("connect/endpoints") == '["tls/router:7447"]'
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    ignored = (ROOT / "docker" / "Dockerfile.dockerignore").read_text().split()
    assert {"docker/secrets", "docker/certs"} <= set(ignored)
