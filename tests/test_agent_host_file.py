"""Agent files (``flycam-sitl agent --config FILE``): what fly hands its agent processes, and what people may write.

The file and the people's command line (``--id 0-2 --mavlink '...{14540+i}' --sysid '{1+i}'``) load into the same
typed AgentHost; a bad file fails with its name and the dotted field, exit code 2 and one line.
"""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import pytest
from proc_helpers import cli_in_process

from flycam_sitl.adapters.config.agents import (
    AGENT_KEYS,
    AgentHost,
    AgentSettings,
    SetpointKind,
    dump_agent_host,
    load_agent_host,
)
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
from flycam_sitl.apps.agent import hostspec as hs
from flycam_sitl.apps.agent.agent import AgentConfig
from flycam_sitl.apps.agent.cli import agent_configs
from flycam_sitl.apps.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"

HEAD = f'format = 1\nmission = "{MISSION}"\n'
GOOD = HEAD + '[defaults]\nsetpoint = "pva"\n\n[[agent]]\nid = 0\nmavlink = "udpin:127.0.0.1:14540"\n'


def _file(tmp_path: Path, text: str, name: str = "agents.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_dump_and_load_give_back_the_same_agents(tmp_path: Path) -> None:
    host = AgentHost(mission=MISSION, zenoh=tmp_path / "z.json5", fleet="fc6_straight", agents=(
        AgentSettings(agent_id=3, mavlink_url='udpin:127.0.0.1:14543 "q"', sysid=4, local_origin=(0.1, -2.5, 1e-17),
                      geo_origin=(47.1, 8.2, 488.0), takeoff_altitude=6.123456789012345, duration_s=25.0,
                      setpoint_kind=SetpointKind.PVA, accel_lead_s=0.2, signing_key=tmp_path / "key.txt"),
        AgentSettings(agent_id=4, mavlink_url="/dev/ttyACM0,921600"),
    ))  # fmt: skip
    path = dump_agent_host(host, tmp_path / "a.toml")
    back = load_agent_host(path)
    assert back == dataclasses.replace(host, path=path)
    assert back.agents[0].signing_key == tmp_path / "key.txt" and back.agents[1].signing_key is None
    assert back.agents[1].geo_origin == DEFAULT_HOME and back.agents[1].setpoint_kind is SetpointKind.VA


def test_the_command_line_and_the_file_load_into_the_same_host(tmp_path: Path) -> None:
    args = build_parser().parse_args(["agent", "--id", "0-2", "--mavlink", "udpin:127.0.0.1:{14540+i}", "--sysid",
                                      "{1+i}", "--mission", str(MISSION), "--takeoff-alt", "6.5,7,7.5",
                                      "--setpoint", "pva"])  # fmt: skip
    cli = hs.host_from_args(args)
    text = HEAD + '[defaults]\nsetpoint = "pva"\n' + "".join(
        f'\n[[agent]]\nid = {i}\nmavlink = "udpin:127.0.0.1:{14540 + i}"\nsysid = {1 + i}\n'
        f"takeoff_alt_m = {6.5 + i / 2}\n" for i in range(3))  # fmt: skip
    from_file = load_agent_host(_file(tmp_path, text))
    assert from_file.agents == cli.agents and from_file.mission == cli.mission
    assert [a.sysid for a in cli.agents] == [1, 2, 3] and cli.agents[2].mavlink_url == "udpin:127.0.0.1:14542"
    # a bare command line keeps AgentSettings' defaults (one home), which are AgentConfig's own
    bare = hs.host_from_args(build_parser().parse_args(["agent", "--id", "2", "--mavlink", "u", "--mission", "m"]))
    assert bare.agents == (AgentSettings(agent_id=2, mavlink_url="u"),)


def test_a_relative_signing_key_is_relative_to_the_file(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    host = load_agent_host(_file(tmp_path, GOOD + 'signing_key = "keys/k.txt"\n', "sub/a.toml"))
    assert host.agents[0].signing_key == tmp_path / "sub" / "keys" / "k.txt"
    args = build_parser().parse_args(["agent", "--id", "0", "--mavlink", "u", "--mission", "m", "--signing-key", "k"])
    assert hs.host_from_args(args).agents[0].signing_key == Path("k")


def test_every_setting_is_an_agent_config_field_with_the_same_default() -> None:
    cfg_fields = {f.name: f for f in dataclasses.fields(AgentConfig)}
    for f in dataclasses.fields(AgentSettings):
        assert f.name in cfg_fields, f.name
        assert f.default == cfg_fields[f.name].default, f.name
    assert {k.field for k in AGENT_KEYS} == {f.name for f in dataclasses.fields(AgentSettings)} - {"agent_id"}
    from flycam_sitl.adapters.config.mission import load_mission

    host = AgentHost(MISSION, (AgentSettings(agent_id=1, mavlink_url="u", sysid=2, accel_lead_s=0.3),))
    (cfg,) = agent_configs(host, load_mission(MISSION), "fc6")
    assert (cfg.agent_id, cfg.mavlink_url, cfg.sysid, cfg.accel_lead_s, cfg.fleet) == (1, "u", 2, 0.3, "fc6")


BAD = [
    ('[[agent]]\nid = 0\nmavlink = "u"\nsysid = 300\n', "agent[0].sysid", "<= 255"),
    ('[[agent]]\nid = 0\nmavlink = "u"\n[[agent]]\nid = 1\nmavlink = "v"\nsysidd = 2\n', "agent[1].sysidd",
     "unknown field"),
    ('[[agent]]\nid = 0\nmavlink = "u"\n[[agent]]\nid = 0\nmavlink = "v"\n', "agent[1].id", "twice"),
    ('[[agent]]\nid = 0\n', "agent[0].mavlink", "missing"),
    ('[[agent]]\nid = 0\nmavlink = "u"\nlocal_origin = [1.0, 2.0]\n', "agent[0].local_origin", "array of 3"),
    ('[defaults]\nsetpoint = "pv"\n[[agent]]\nid = 0\nmavlink = "u"\n', "defaults.setpoint", "one of"),
    ('[defaults]\naccel_lead_s = 3.0\n[[agent]]\nid = 0\nmavlink = "u"\n', "defaults.accel_lead_s", "<= 2"),
    ("", "agent", "1..256 [[agent]]"),
]


@pytest.mark.parametrize(("body", "field", "reason"), BAD)
def test_bad_agent_files_name_file_and_field(tmp_path: Path, body: str, field: str, reason: str) -> None:
    path = _file(tmp_path, HEAD + body)
    with pytest.raises(ConfigError) as info:
        load_agent_host(path)
    assert info.value.field == field and reason in str(info.value) and str(info.value).startswith(str(path))
    with pytest.raises(ConfigError, match="mission: missing"):
        load_agent_host(_file(tmp_path, 'format = 1\n[[agent]]\nid = 0\nmavlink = "u"\n', "nomission.toml"))


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return cli_in_process("agent", *argv)


def test_the_agent_command_rejects_a_bad_file_in_one_line(tmp_path: Path) -> None:
    cases = [
        (["--config", str(_file(tmp_path, HEAD + '[[agent]]\nid = 6\nmavlink = "u"\n', "six.toml"))],
         ["six.toml", "agent[0].id", "cameras 0..5"]),
        (["--config", str(_file(tmp_path, GOOD + "sysid = 0\n", "s.toml"))],
         ["s.toml", "agent[0].sysid", ">= 1"]),
        (["--config", str(tmp_path / "none.toml")], ["none.toml", "file not found"]),
        (["--config", str(_file(tmp_path, GOOD)), "--id", "0"], ["--config", "--id"]),
        (["--id", "0", "--mission", str(MISSION)], ["--mavlink"]),
    ]  # fmt: skip
    for argv, needles in cases:
        r = _run(*argv)
        assert r.returncode == 2, (argv, r.stdout, r.stderr)
        assert all(n in r.stderr for n in needles) and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
