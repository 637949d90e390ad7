"""The parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET) over the vehicle's ParamTable; FC_* airframe
parameters are written through to the vehicle's packed airframe row."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.sitl.capabilities.base import Capability, Router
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
        self.v.params.on_change.append(self._changed)

    def _on_message(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        v = self.v
        if not v.personality.answers_params(link_index):
            return  # ArduPilot: no parameter traffic on a link whose streams are all off
        v.params.handle(msg, v.links[link_index].queue, lambda text: v.warn(link_index, "param", text))

    def _changed(self, name: str, value: float) -> None:
        spec = AIRFRAME_PARAMS.get(name)
        if spec is not None:
            self.v.arrays.params[self.v.index, spec[0]] = value
