"""Capability handlers of a simulated vehicle; each registers the messages and MAV_CMDs it handles (base.Router).

To add one: write a ``Capability`` subclass with ``register(router)`` and append it to ``CAPABILITIES``.
"""

from __future__ import annotations

from flycam_sitl.apps.sitl.capabilities.actions import ActionCapability
from flycam_sitl.apps.sitl.capabilities.base import Capability
from flycam_sitl.apps.sitl.capabilities.calibration import CalibrationCapability
from flycam_sitl.apps.sitl.capabilities.commands import CommandCapability
from flycam_sitl.apps.sitl.capabilities.datastreams import DataStreamCapability
from flycam_sitl.apps.sitl.capabilities.failure import FailureCapability
from flycam_sitl.apps.sitl.capabilities.logs import LogCapability
from flycam_sitl.apps.sitl.capabilities.manual import ManualControlCapability
from flycam_sitl.apps.sitl.capabilities.mission import MissionCapability
from flycam_sitl.apps.sitl.capabilities.modes import ModeCapability
from flycam_sitl.apps.sitl.capabilities.offboard import OffboardCapability
from flycam_sitl.apps.sitl.capabilities.params import ParamCapability
from flycam_sitl.apps.sitl.capabilities.peers import PeerCapability
from flycam_sitl.apps.sitl.capabilities.services import ServiceCapability
from flycam_sitl.apps.sitl.capabilities.streams import StreamCapability
from flycam_sitl.apps.sitl.capabilities.system import SystemCapability
from flycam_sitl.apps.sitl.capabilities.tasks import TaskCapability

CAPABILITIES: list[type[Capability]] = [
    CommandCapability,
    ActionCapability,
    ModeCapability,
    ParamCapability,
    MissionCapability,
    LogCapability,
    OffboardCapability,
    StreamCapability,
    DataStreamCapability,
    ServiceCapability,
    PeerCapability,
    SystemCapability,
    TaskCapability,
    ManualControlCapability,
    FailureCapability,
    CalibrationCapability,
]

__all__ = ["CAPABILITIES", "Capability"]
