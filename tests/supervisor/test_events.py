"""The events file is a contract: every typed event serialises to the documented keys."""

from __future__ import annotations

import json
import re
from pathlib import Path

from companion.core.events import (
    ALL_EVENTS,
    EVENT_TYPES,
    ErrorEvent,
    RestoreEvent,
    ThreatEvent,
    UploadEvent,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "events.md"


def test_to_json_keeps_the_historical_keys() -> None:
    th = ThreatEvent(t_s=12.34567, track_id=0xA1B2C3, is_radar=False, level="warning", t_cpa_s=20.0,
                     d_cpa_m=float("inf"), horizontal_cpa_m=10.0, vertical_cpa_m=1.0, t_entry_s=15.0)
    assert th.to_json() == {"t_s": 12.346, "type": "threat", "track_id": 0xA1B2C3, "is_radar": False,
                            "level": "warning", "t_cpa_s": 20.0, "d_cpa_m": None, "horizontal_cpa_m": 10.0,
                            "vertical_cpa_m": 1.0, "t_entry_s": 15.0}
    up = UploadEvent(t_s=1.0, items=6, current_seq=2, waypoints=({"north_m": 1.0, "east_m": 2.0, "alt_m": 3.0},))
    assert up.to_json() == {"t_s": 1.0, "type": "upload", "items": 6, "current_seq": 2,
                            "waypoints": [{"north_m": 1.0, "east_m": 2.0, "alt_m": 3.0}]}  # unset extras omitted
    assert RestoreEvent(t_s=2.0, items=3, current_seq=1, transfer_s=0.5).to_json()["transfer_s"] == 0.5
    err = ErrorEvent(t_s=None, what="download", reason="timeout").to_json()
    assert err == {"t_s": None, "type": "error", "what": "download", "reason": "timeout"}
    json.dumps(th.to_json(), allow_nan=False)


def test_every_event_type_is_documented() -> None:
    text = DOC.read_text()
    documented = set(re.findall(r"^### `([a-z_]+)`", text, flags=re.M))
    assert documented == set(EVENT_TYPES), set(EVENT_TYPES) ^ documented
    assert len(EVENT_TYPES) == len(ALL_EVENTS)
