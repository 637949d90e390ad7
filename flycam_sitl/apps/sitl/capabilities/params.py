"""The parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET) over the vehicle's ParamTable; FC_* airframe
parameters are written through to the vehicle's packed airframe row, the personality's envelope parameters
(``Personality.envelope_map``) and FC_ENVELOPE to the fleet's position-control envelope (apps/sitl/envelope.py)."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.sitl.capabilities.base import Capability, Router
from flycam_sitl.apps.sitl.envelope import SWITCH
from flycam_sitl.apps.sitl.parameters import AIRFRAME_PARAMS

_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_PARAM_SET,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
)


class ParamCapability(Capability):
    def register(self, router: Router) -> None:
        for mid in _MESSAGES:
            router.on_message(mid, self._on_message)
        v = self.v
        v.params.checks.append(self._check)
        v.params.on_change.append(self._changed)
        for name, binding in v.personality.envelope_map.items():  # the table's values, not the stage's defaults
            if name in v.params:
                problem = v.arrays.envelope.bind(v.index, binding, v.params[name])
                if problem is not None:
                    raise ValueError(f"parameter {name}: {problem}")
        if SWITCH in v.params:
            v.arrays.envelope.enabled[v.index] = v.params[SWITCH] > 0.5

    def _check(self, name: str, value: float) -> str | None:
        """An envelope parameter is written (and refused if the set becomes unusable) before the table stores it."""
        binding = self.v.personality.envelope_map.get(name)
        if binding is None:
            return None
        problem = self.v.arrays.envelope.bind(self.v.index, binding, value)
        return None if problem is None else f"{name}: {problem}"

    def _on_message(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        v = self.v
        if not v.personality.answers_params(link_index):
            return  # ArduPilot: no parameter traffic on a link whose streams are all off
        v.params.handle(msg, v.links[link_index].queue, lambda text: v.warn(link_index, "param", text))

    def _changed(self, name: str, value: float) -> None:
        spec = AIRFRAME_PARAMS.get(name)
        if spec is not None:
            self.v.arrays.params[self.v.index, spec[0]] = value
        elif name == SWITCH:
            self.v.arrays.set_envelope(self.v.index, value > 0.5)
