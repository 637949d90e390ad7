"""What every Zenoh-speaking sub-command reads first: its mission, its fleet name and its zenoh configuration."""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flycam_sitl.adapters.config.mission import Mission


@dataclass(frozen=True)
class BusSetup:
    mission: Mission
    fleet: str
    zenoh_config: Any  # zenoh.Config


def configure_logging(level: str) -> None:
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)


def load_bus_setup(args: argparse.Namespace, command: str) -> BusSetup | None:
    """``--mission``, ``--fleet`` and ``--zenoh`` checked; on a bad value one error line on stderr and None."""
    return load_bus(args.mission, args.fleet, args.zenoh, command)


def load_bus(mission_path: str | Path, fleet: str | None, zenoh: str | Path | None, command: str) -> BusSetup | None:
    """The mission file, fleet name (default: the mission name) and zenoh config checked; on a bad value one error
    line on stderr (``flycam-sitl COMMAND: error: ...``) and None."""
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.adapters.zenoh_bus import keys, session

    try:
        mission = load_mission(mission_path)
        fleet_name = keys.check_fleet(fleet or mission.name)
        zcfg = session.config_for(zenoh)
    except (ConfigError, ValueError, OSError) as exc:
        sys.stderr.write(f"flycam-sitl {command}: error: {exc}\n")
        return None
    return BusSetup(mission, fleet_name, zcfg)
