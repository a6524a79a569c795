"""QGC WPL 110 plain-text missions (QGroundControl, Mission Planner, MAVProxy ``wp save``).

Format: a first line ``QGC WPL 110``, then one item per line, fields separated by tabs (any
whitespace is accepted on reading)::

    INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE

Blank lines and lines starting with ``#`` are ignored (MAVProxy writes comments that way).
Errors raise :class:`MissionFileError` whose message is ``FILE:LINE: what is wrong``.
Writing is atomic (temporary file + rename): a failed write never leaves half a mission.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from companion.atomic_file import write_atomic
from companion.core.model import MissionItem

HEADER = "QGC WPL 110"


class MissionFileError(ValueError):
    """Malformed mission file; ``str()`` is ``FILE:LINE: message``."""

    def __init__(self, source: str, line: int | None, message: str) -> None:
        self.source = source
        self.line = line
        self.reason = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")


def _int(tok: str, name: str, lo: int, hi: int) -> int:
    try:
        v = int(tok)
    except ValueError:
        try:
            f = float(tok)
        except ValueError:
            raise ValueError(f"{name} {tok!r} is not an integer") from None
        if not f.is_integer():
            raise ValueError(f"{name} {tok!r} is not an integer") from None
        v = int(f)
    if not lo <= v <= hi:
        raise ValueError(f"{name} {v} outside {lo}..{hi}")
    return v


def _float(tok: str, name: str, allow_nan: bool) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise ValueError(f"{name} {tok!r} is not a number") from None
    if math.isinf(v) or (math.isnan(v) and not allow_nan):
        raise ValueError(f"{name} must be finite, got {tok}")
    return v


def parse_mission_text(text: str, *, source: str = "<mission>") -> list[MissionItem]:
    """Items of a QGC WPL 110 text; seq must run 0, 1, 2, ... in file order."""
    items: list[MissionItem] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if not header_seen:
            if line.split() != HEADER.split():
                raise MissionFileError(source, lineno, f"expected first line {HEADER!r}, got {line[:40]!r}")
            header_seen = True
            continue
        toks = line.split()
        if len(toks) != 12:
            raise MissionFileError(source, lineno, f"expected 12 fields (INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 "
                                                   f"LAT LON ALT AUTOCONTINUE), got {len(toks)}")
        try:
            seq = _int(toks[0], "INDEX", 0, 65535)
            current = _int(toks[1], "CURRENT", 0, 255)
            frame = _int(toks[2], "FRAME", 0, 255)
            command = _int(toks[3], "COMMAND", 0, 65535)
            p1, p2, p3, p4 = (_float(t, f"P{i + 1}", True) for i, t in enumerate(toks[4:8]))
            lat = _float(toks[8], "LAT", False)
            lon = _float(toks[9], "LON", False)
            alt = _float(toks[10], "ALT", False)
            autocontinue = _int(toks[11], "AUTOCONTINUE", 0, 255)
        except ValueError as exc:
            raise MissionFileError(source, lineno, str(exc)) from None
        if seq != len(items):
            raise MissionFileError(source, lineno, f"INDEX {seq} out of order: expected {len(items)}")
        items.append(MissionItem(seq=seq, command=command, frame=frame, current=current, autocontinue=autocontinue,
                                 param1=p1, param2=p2, param3=p3, param4=p4, lat_deg=lat, lon_deg=lon, alt_m=alt))
    if not header_seen:
        raise MissionFileError(source, None, f"empty file: expected first line {HEADER!r}")
    return items


def read_mission_file(path: str | Path) -> list[MissionItem]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(str(p), None, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise MissionFileError(str(p), None, "not a UTF-8 text file") from None
    return parse_mission_text(text, source=str(p))


def _num(v: float, fmt: str) -> str:
    return "nan" if math.isnan(v) else format(v, fmt)


def format_mission(items: Iterable[MissionItem]) -> str:
    """QGC WPL 110 text, in MAVProxy's layout (params %f, lat/lon %.8f, alt %f)."""
    lines = [HEADER]
    for it in items:
        lines.append("\t".join([
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            _num(it.param1, ".6f"), _num(it.param2, ".6f"), _num(it.param3, ".6f"), _num(it.param4, ".6f"),
            _num(it.lat_deg, ".8f"), _num(it.lon_deg, ".8f"), _num(it.alt_m, ".6f"), str(it.autocontinue),
        ]))
    return "\n".join(lines) + "\n"


def write_mission_file(path: str | Path, items: Sequence[MissionItem]) -> None:
    """Write atomically: a temporary file in the same directory, fsync, rename."""
    p = Path(path)
    text = format_mission(items)
    try:
        write_atomic(p, text)
    except OSError as exc:
        raise MissionFileError(str(p), None, f"cannot write: {exc.strerror or exc}") from None
