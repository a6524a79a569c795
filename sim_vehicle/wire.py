"""MAVLink 2 bytes <-> :class:`~sim_vehicle.messages.Msg`: the only sim_vehicle module that
imports pymavlink (dialect ``ardupilotmega``, a superset of common with OBSTACLE_DISTANCE_3D)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_vehicle.messages import Msg

_BYTES_FIELDS = {"callsign", "text", "param_id", "name"}


class Encoder:
    """Encodes outgoing messages as one system/component, keeping the MAVLink sequence."""

    def __init__(self, system_id: int = 1, component_id: int = 1) -> None:
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def encode(self, msg: Msg) -> bytes:
        fn = getattr(self._mav, msg.type.lower() + "_encode", None)
        if fn is None:
            raise ValueError(f"unknown MAVLink message {msg.type}")
        fields: dict[str, Any] = dict(msg.fields)
        for k in _BYTES_FIELDS & fields.keys():
            if isinstance(fields[k], str):
                fields[k] = fields[k].encode("ascii", "replace")
        m = fn(**fields)
        buf = m.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return bytes(buf)


class Decoder:
    """Parses a byte stream from one peer (one per remote address, so frames never interleave).
    Frames with bad CRCs or unknown ids are dropped, as an autopilot would."""

    def __init__(self) -> None:
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True

    def decode(self, data: bytes) -> list[Msg]:
        out: list[Msg] = []
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            return out
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                continue
            fields = m.to_dict()
            fields.pop("mavpackettype", None)
            out.append(Msg(type=t, fields=fields, src_system=m.get_srcSystem(), src_component=m.get_srcComponent()))
        return out
