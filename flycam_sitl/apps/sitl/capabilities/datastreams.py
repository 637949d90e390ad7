"""REQUEST_DATA_STREAM and the SRx_* stream-rate parameters (ArduPilot's stream groups).

Only a personality with ``stream_groups`` (ArduCopter) answers: a request sets the SRx_<group> parameter of the link
it came on (SR0_ = API link, SR1_ = GCS link), and any change of an SRx_ parameter (by request or by PARAM_SET) sets
the interval of every message of that group on that link; rate 0 stops them. PX4 ignores the message, as PX4 does.
"""

from __future__ import annotations

import re

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.copter_modes import ALL_STREAMS, DataStream, stream_param
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

MAX_RATE = 50  # Hz, the SRx_ parameters' maximum
_SR = re.compile(r"SR(\d)_(\w+)$")
_BY_SUFFIX = {s.param_suffix: s for s in DataStream}


class DataStreamCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM, self._on_request)
        self.v.params.on_change.append(self._changed)

    def _on_request(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        v = self.v
        if v.personality.stream_groups is None:
            return
        sid = int(msg.req_stream_id)
        if sid == ALL_STREAMS:
            groups = list(DataStream)
        elif sid in DataStream._value2member_map_:
            groups = [DataStream(sid)]
        else:
            return
        rate = min(int(msg.req_message_rate), MAX_RATE) if int(msg.start_stop) else 0
        for g in groups:
            name = stream_param(link_index, g)
            if name in v.params:
                v.params.set(name, float(rate))
            else:
                self._apply(link_index, g, rate)

    def _changed(self, name: str, value: float) -> None:
        m = _SR.match(name)
        group = _BY_SUFFIX.get(m.group(2)) if m else None
        if m is not None and group is not None:
            self._apply(int(m.group(1)), group, value)

    def _apply(self, link: int, group: DataStream, rate: float) -> None:
        v = self.v
        groups = v.personality.stream_groups
        if groups is None or link >= len(v.links):
            return
        us = 1e6 / rate if rate > 0 else -1.0
        for mid in groups.get(group, ()):
            v.streams.set_interval(v.index, link, mid, us, v.clock())
