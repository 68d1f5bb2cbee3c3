"""The MAVLink parameter protocol: list, read and set, with every refusal echoed and explained.

Fixed `param_count` and `param_index` for the whole session (the registry's order, then the sim's
SIM_* parameters); a PARAM_SET always gets a PARAM_VALUE echo, accepted or not (DESIGN §6).
"""
from __future__ import annotations

import math

from ..mavio import mav
from ..params import ParamError


class ParameterProtocol:
    """Mixed into GcsServer: needs `self.ap` (its `params` registry) and `self.links`."""

    def _send_param(self, g, name: str) -> None:
        reg = self.ap.params
        try:
            value = reg.get(name)
        except ParamError:
            return
        ptype = mav.MAV_PARAM_TYPE_INT32 if reg.is_integer(name) else mav.MAV_PARAM_TYPE_REAL32
        g.link.send(mav.MAVLink_param_value_message(name.encode(), value, ptype, reg.count(), reg.index(name)))

    def _on_param_request_list(self, g, msg) -> None:
        for name in self.ap.params.names():
            self._send_param(g, name)

    def _on_param_request_read(self, g, msg) -> None:
        names = self.ap.params.names()
        name = msg.param_id
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                return
            name = names[msg.param_index]
        if name in names:
            self._send_param(g, name)
        else:
            self.statustext(f"unknown parameter {name}", mav.MAV_SEVERITY_WARNING)

    def _on_param_set(self, g, msg) -> None:
        name, value = msg.param_id, msg.param_value
        reg = self.ap.params
        if name in reg.remote:
            if not math.isfinite(value):
                self.statustext(f"{name}: {value} is not a finite number", mav.MAV_SEVERITY_WARNING)
                self._send_param(g, name)
            else:
                self.ap.relay_param_set(name, value, reg.remote_types.get(name, mav.MAV_PARAM_TYPE_REAL32))
            return  # the sim's PARAM_VALUE echo is forwarded to every GCS
        try:
            reg.set(name, value)
            self.ap.on_param_changed(name)
        except ParamError as exc:
            self.statustext(str(exc), mav.MAV_SEVERITY_WARNING)
            if name not in reg.names():
                return
        self._send_param(g, name)

    def broadcast_param(self, name: str) -> None:
        for g in self.links:
            self._send_param(g, name)
