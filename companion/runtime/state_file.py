"""Persistent avoidance state: the operator's mission and whether an avoidance is active.

Written before the first change to the vehicle's mission, so that a companion restarted (or
killed) mid-avoidance can put the operator's mission back. Writes are atomic: a temporary file
in the same directory, fsync, rename over the old file, fsync of the directory. A reader therefore
sees either the previous complete state or the new complete state, never a mixture. A file that
fails to parse or validate is reported as :class:`StateFileError` (the caller decides whether to
quarantine it); it is never silently treated as "no avoidance".
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.core.model import MissionItem

FORMAT_VERSION = 1


class StateFileError(ValueError):
    """The state file exists but is unreadable or invalid; the message names the file."""


@dataclass(frozen=True, kw_only=True)
class AvoidanceState:
    """What must survive a restart.

    ``operator_mission`` is the operator's full mission as downloaded (ArduPilot: item 0 home).
    ``avoidance_active`` is True from just before an avoidance upload starts until the operator's
    mission has been restored and verified. ``resume_seq`` is the operator item to make current
    when restoring (the next unflown original waypoint, as last known).
    """

    operator_mission: tuple[MissionItem, ...]
    avoidance_active: bool = False
    resume_seq: int | None = None
    vehicle_system_id: int | None = None
    flavour: str = "ardupilot"
    t_s: float = 0.0  # wall/epoch time of the write, for humans reading the file


# Strict JSON has no NaN or infinity, but mission params carry them routinely (PX4 reports NaN
# yaw, "keep heading", in param4): they are written as these strings and read back as floats.
_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _json_number(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return v


def _item_to_json(item: MissionItem) -> dict[str, Any]:
    return {k: _json_number(v) for k, v in dataclasses.asdict(item).items()}


def _item_from_json(d: Any, where: str) -> MissionItem:
    if not isinstance(d, dict):
        raise StateFileError(f"{where}: expected an object")
    fields = {f.name: f for f in dataclasses.fields(MissionItem)}
    unknown = set(d) - set(fields)
    if unknown:
        raise StateFileError(f"{where}: unknown keys {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in d.items():
        is_int = fields[name].type in ("int", int)
        if isinstance(value, str) and value in _NON_FINITE and not is_int:
            kwargs[name] = _NON_FINITE[value]
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise StateFileError(f"{where}.{name}: expected a number, got {value!r}")
        kwargs[name] = int(value) if is_int else float(value)
    return MissionItem(**kwargs)


def dump_state(state: AvoidanceState) -> str:
    doc = {
        "format_version": FORMAT_VERSION,
        "operator_mission": [_item_to_json(i) for i in state.operator_mission],
        "avoidance_active": state.avoidance_active,
        "resume_seq": state.resume_seq,
        "vehicle_system_id": state.vehicle_system_id,
        "flavour": state.flavour,
        "t_s": state.t_s,
    }
    return json.dumps(doc, indent=1, allow_nan=False)


def parse_state(text: str, source: str = "<state>") -> AvoidanceState:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StateFileError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise StateFileError(f"{source}: expected a JSON object")
    if doc.get("format_version") != FORMAT_VERSION:
        raise StateFileError(f"{source}: format_version {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    items = doc.get("operator_mission")
    if not isinstance(items, list):
        raise StateFileError(f"{source}: operator_mission must be a list")
    mission = tuple(_item_from_json(d, f"{source}: operator_mission[{i}]") for i, d in enumerate(items))
    if [m.seq for m in mission] != list(range(len(mission))):
        raise StateFileError(f"{source}: operator_mission seq numbers are not 0..{len(mission) - 1}")
    active = doc.get("avoidance_active")
    if not isinstance(active, bool):
        raise StateFileError(f"{source}: avoidance_active must be true or false")
    resume = doc.get("resume_seq")
    if resume is not None and (isinstance(resume, bool) or not isinstance(resume, int)):
        raise StateFileError(f"{source}: resume_seq must be an integer or null")
    sysid = doc.get("vehicle_system_id")
    if sysid is not None and (isinstance(sysid, bool) or not isinstance(sysid, int)):
        raise StateFileError(f"{source}: vehicle_system_id must be an integer or null")
    flavour = doc.get("flavour", "ardupilot")
    if not isinstance(flavour, str):
        raise StateFileError(f"{source}: flavour must be a string")
    t_s = doc.get("t_s", 0.0)
    if isinstance(t_s, bool) or not isinstance(t_s, (int, float)):
        raise StateFileError(f"{source}: t_s must be a number")
    return AvoidanceState(
        operator_mission=mission,
        avoidance_active=active,
        resume_seq=resume,
        vehicle_system_id=sysid,
        flavour=flavour,
        t_s=float(t_s),
    )


def write_state(path: str | Path, state: AvoidanceState) -> None:
    """Atomically replace ``path`` with ``state`` (temp file + fsync + rename + dir fsync)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    data = dump_state(state).encode("utf-8")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        view = memoryview(data)
        while view:  # os.write may write less than asked
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, p)
    try:
        dfd = os.open(p.parent, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def read_state(path: str | Path) -> AvoidanceState | None:
    """The saved state, or None if there is no file. Raises StateFileError if it is invalid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise StateFileError(f"{p}: cannot read ({exc})") from None
    return parse_state(text, str(p))


def quarantine(path: str | Path) -> Path:
    """Move an invalid state file aside (``NAME.corrupt``) so it is kept for inspection."""
    p = Path(path)
    dest = p.with_name(p.name + ".corrupt")
    os.replace(p, dest)
    return dest
