"""A neutral MAVLink message value, so that the autopilot logic needs no pymavlink.

``Msg.type`` is the MAVLink message name (``"MISSION_COUNT"``) and ``fields`` its fields by
their MAVLink XML names, in MAVLink units (degE7, mm, cdeg...). Only :mod:`sim_vehicle.wire`
turns these into bytes and back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

Peer = tuple[int, int]  # (system id, component id)


@dataclass(frozen=True, kw_only=True)
class Msg:
    """One MAVLink message. Incoming: ``src_system``/``src_component`` name the sender.
    Outgoing: ``peer`` None broadcasts to every link and peer; a ``(sys, comp)`` delivers only
    where that peer has been heard (replies, "flight plan received" to the uploader)."""

    type: str
    fields: Mapping[str, Any] = field(default_factory=dict)
    src_system: int = 0
    src_component: int = 0
    peer: Peer | None = None

    def get(self, name: str, default: Any = None) -> Any:
        return self.fields.get(name, default)

    @property
    def source(self) -> Peer:
        return (self.src_system, self.src_component)


def out(type_: str, peer: Peer | None = None, **fields: Any) -> Msg:
    """Build an outgoing message."""
    return Msg(type=type_, fields=fields, peer=peer)
