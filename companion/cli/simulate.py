"""``companion simulate``: fly a scenario in fast time, in-process (no sockets).

    companion simulate --scenario FILE [--config FILE] [--strategy seed|optimal|none]
                       [--summary FILE] [--truth FILE] [--events FILE]
                       [--flavour ardupilot|px4] [--transfer-delay-s S]

Writes the same summary (JSON object) and truth (JSON lines) formats as ``sim-vehicle``
(docs/interfaces.md), each atomically (temporary file, fsync, rename), and the companion's
events as JSON lines; prints a short human report. Exit 0 after a run (whatever the
separation: the report says), 1 with a one-line error for a bad scenario/config/output path.
``--config`` may be given before or after ``simulate``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from companion.atomic_file import write_atomic
from companion.config import ConfigError, load_config


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="FILE", required=True, help="scenario YAML (docs/interfaces.md)")
    # SUPPRESS keeps a top-level `companion --config FILE simulate ...` from being overwritten.
    parser.add_argument("--config", metavar="FILE", default=argparse.SUPPRESS,
                        help="companion YAML config (default: built-in defaults)")
    parser.add_argument("--strategy", choices=("seed", "optimal", "none"), default=None,
                        help="planner strategy (default: planner.strategy from the config)")
    parser.add_argument("--summary", metavar="FILE", help="write the run summary (JSON)")
    parser.add_argument("--truth", metavar="FILE", help="write the ground-truth log (JSON lines, 10 Hz)")
    parser.add_argument("--events", metavar="FILE", default=argparse.SUPPRESS,
                        help="write the companion's decisions (JSON lines)")
    parser.add_argument("--plot", metavar="PNG", help="draw the run (top view + altitude profile) to PNG")
    parser.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot",
                        help="autopilot mission semantics to emulate (default ardupilot)")
    parser.add_argument("--transfer-delay-s", type=float, default=None, metavar="S",
                        help="sim seconds between a decision and the new mission taking effect (default 0.3)")


def write_json(path: str | Path, obj: Any) -> None:
    write_atomic(path, [json.dumps(obj, indent=2, sort_keys=False), "\n"])


def write_json_lines(path: str | Path, rows: Iterable[dict[str, Any]]) -> None:
    write_atomic(path, (json.dumps(r, separators=(",", ":")) + "\n" for r in rows))


def _check_writable(path: str | None, flag: str) -> None:
    if path is None:
        return
    parent = Path(path).parent
    if not parent.is_dir():
        raise ConfigError(f"directory {str(parent)!r} does not exist", source=flag)
    if Path(path).is_dir():
        raise ConfigError(f"{path!r} is a directory", source=flag)


def report_lines(summary: dict[str, Any], events: list[dict[str, Any]]) -> list[str]:
    """The short human report."""
    rs = float(summary.get("safety_radius_m", 0.0))
    out = [
        f"scenario {summary.get('scenario')}: strategy {summary.get('strategy')}, "
        f"{summary.get('sim_time_s')} s simulated, "
        f"{'completed' if summary.get('completed') else 'NOT completed'}",
    ]
    ca = summary.get("closest_approach") or {}
    for tid, rec in sorted(ca.items(), key=lambda kv: kv[1]["distance_m"]):
        d = rec["distance_m"]
        verdict = "ok" if d >= rs else "LOSS OF SEPARATION"
        out.append(
            f"  traffic {int(tid):#x}: min separation {d:.1f} m (h {rec['horizontal_m']:.1f}, "
            f"v {rec['vertical_m']:.1f}) at t={rec['t_s']:.1f} s vs RS {rs:.0f} m: {verdict}"
        )
    if len(ca) > 12:
        out = out[:13] + [f"  ... and {len(ca) - 12} more"]
    man = [e for e in events if e.get("type") == "manoeuvre"]
    kinds: dict[str, int] = {}
    for e in man:
        kinds[e["manoeuvre"]] = kinds.get(e["manoeuvre"], 0) + 1
    restores = sum(1 for e in events if e.get("type") == "restore")
    out.append(
        f"  manoeuvres: {len(man)}"
        + (f" ({', '.join(f'{k} x{v}' for k, v in sorted(kinds.items()))})" if kinds else "")
        + f", restores: {restores}, mission uploads: {summary.get('mission_uploads')}"
    )
    path = float(summary.get("path_length_m") or 0.0)
    nominal = float(summary.get("nominal_path_length_m") or 0.0)
    out.append(
        f"  path {path:.0f} m vs nominal {nominal:.0f} m ({path - nominal:+.0f} m), "
        f"max deviation from the route {summary.get('max_path_deviation_m', 0.0):.0f} m"
    )
    return out


def run(args: argparse.Namespace) -> int:
    from companion.sim.fastsim import DEFAULT_TRANSFER_DELAY_S, load_scenario, run_scenario

    cfg = load_config(getattr(args, "config", None))
    scenario = load_scenario(args.scenario)
    events_path = getattr(args, "events", None) or cfg.logging.events_file
    for path, flag in ((args.summary, "--summary"), (args.truth, "--truth"), (events_path, "--events"),
                       (args.plot, "--plot")):
        _check_writable(path, flag)
    delay = DEFAULT_TRANSFER_DELAY_S if args.transfer_delay_s is None else args.transfer_delay_s
    if not (delay >= 0 and delay < 60):
        raise ConfigError(f"must be in [0, 60) seconds, got {delay}", source="--transfer-delay-s")
    result = run_scenario(scenario, cfg, args.strategy, flavour=args.flavour, transfer_delay_s=delay,
                          record_truth=args.truth is not None or args.plot is not None)
    try:
        if args.summary:
            write_json(args.summary, result.summary)
        if args.truth:
            write_json_lines(args.truth, result.truth_rows)
        if events_path:
            write_json_lines(events_path, result.events)
    except OSError as exc:
        print(f"companion: error: cannot write output: {exc}", file=sys.stderr)
        return 1
    for line in report_lines(result.summary, result.events):
        print(line)
    if args.plot:
        from companion.sim.plot import PlotInput, render_png, waypoints_from_events

        strategy = result.summary.get("strategy", "?")
        render_png(args.plot, PlotInput(
            title=f"{scenario.name}: strategy {strategy}, fast-time simulation",
            truth_rows=result.truth_rows,
            route=[{"north_m": w.north_m, "east_m": w.east_m, "alt_m": w.alt_m} for w in scenario.mission],
            avoidance_waypoints=waypoints_from_events(result.events),
            closest_approach=result.summary.get("closest_approach"),
            safety_radius_m=cfg.safety.radius_m,
            safety_half_height_m=cfg.safety.height_m if cfg.safety.volume == "cylinder" else None,
        ))
        print(f"  plot: {args.plot}")
    return 0


__all__ = ["configure", "report_lines", "run", "write_json", "write_json_lines"]
