"""Encounter plots (the paper's Figures 4-7): a top view and an altitude profile.

Input is the contract formats of docs/interfaces.md (truth-log rows and the summary's
``closest_approach``) plus the planned route and the avoidance waypoints, so the same function
draws a ``companion simulate`` run, a demo over MAVLink, or a replayed campaign encounter.
matplotlib is an optional dependency (the ``plot`` extra); it is imported only here, lazily.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


@dataclass(frozen=True, kw_only=True)
class PlotInput:
    """Everything one encounter picture needs. Positions are local (north_m, east_m, alt_m)."""

    title: str
    truth_rows: Sequence[Mapping[str, Any]]  # docs/interfaces.md truth log rows
    route: Sequence[Mapping[str, float]]  # the operator's planned waypoints
    avoidance_waypoints: Sequence[Mapping[str, float]] = ()
    closest_approach: Mapping[str, Mapping[str, float]] | None = None  # summary["closest_approach"]
    safety_radius_m: float = 150.0
    safety_half_height_m: float | None = None  # cylinder volume: vertical extent to draw


def _traffic_series(rows: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """id (decimal string) -> (m, 4) array of t_s, north_m, east_m, alt_m."""
    series: dict[str, list[tuple[float, float, float, float]]] = {}
    for row in rows:
        t = float(row["t_s"])
        for tr in row.get("traffic", ()):
            series.setdefault(str(tr["id"]), []).append((t, tr["north_m"], tr["east_m"], tr["alt_m"]))
    return {k: np.asarray(v, dtype=float) for k, v in series.items()}


def render_png(path: str | Path, data: PlotInput, *, dpi: int = 110) -> Path:
    """Draw the top view and altitude profile to ``path`` (PNG). Returns the path written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Circle
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise PlotUnavailable("matplotlib is not installed: pip install 'daa-companion[plot]'") from exc

    rows = data.truth_rows
    if not rows:
        raise ValueError("no truth rows to plot")
    own = np.array([[r["t_s"], r["own"]["north_m"], r["own"]["east_m"], r["own"]["alt_m"]] for r in rows], dtype=float)
    traffic = _traffic_series(rows)
    route = np.array([[w["north_m"], w["east_m"], w["alt_m"]] for w in data.route], dtype=float).reshape(-1, 3)
    avoid = np.array(
        [[w["north_m"], w["east_m"], w["alt_m"]] for w in data.avoidance_waypoints], dtype=float
    ).reshape(-1, 3)
    ca = data.closest_approach or {}

    # Lay the top view out to the route's shape: a long north-south route goes beside the
    # altitude profile, a wide one above it.
    pts0 = np.vstack([own[:, 1:3]] + ([route[:, :2]] if len(route) else []))
    span_n, span_e = np.ptp(pts0, axis=0) + 2.0 * max(3.0 * data.safety_radius_m, 400.0)
    if span_n > 1.3 * span_e:
        fig, (ax_top, ax_alt) = plt.subplots(
            1, 2, figsize=(13.0, 8.0), gridspec_kw={"width_ratios": [max(0.45, span_e / span_n) * 1.6, 1.6]}
        )
    else:
        fig, (ax_top, ax_alt) = plt.subplots(
            2, 1, figsize=(9.0, 10.0), gridspec_kw={"height_ratios": [2.2, 1.0]}
        )
    fig.suptitle(data.title)

    # Top view: east to the right, north up (a map).
    if len(route):
        ax_top.plot(route[:, 1], route[:, 0], "--", color="0.45", lw=1.2, label="planned route", zorder=2)
        ax_top.plot(route[:, 1], route[:, 0], "s", color="0.45", ms=5, zorder=2)
    ax_top.plot(own[:, 2], own[:, 1], "-", color="tab:blue", lw=2.0, label="flown path", zorder=4)
    if len(avoid):
        ax_top.plot(avoid[:, 1], avoid[:, 0], "D", color="tab:green", ms=7, mfc="none", mew=1.8,
                    label="avoidance waypoints", zorder=5)
    moving_labelled = static_labelled = False
    for tid, s in traffic.items():
        extent = np.ptp(s[:, 1:3], axis=0).max() if len(s) > 1 else 0.0
        if extent > 1.0:
            ax_top.plot(s[:, 2], s[:, 1], "-", color="tab:red", lw=1.0, alpha=0.8,
                        label=None if moving_labelled else "intruder tracks", zorder=3)
            ax_top.annotate("", xy=(s[-1, 2], s[-1, 1]), xytext=(s[-2, 2], s[-2, 1]),
                            arrowprops={"arrowstyle": "->", "color": "tab:red"})
            moving_labelled = True
        else:
            ax_top.plot(s[0, 2], s[0, 1], "o", color="black", ms=3,
                        label=None if static_labelled else "stationary obstacles", zorder=3)
            ax_top.add_patch(Circle((s[0, 2], s[0, 1]), data.safety_radius_m, fill=False, color="0.3",
                                    lw=0.6, alpha=0.6, zorder=1))
            static_labelled = True
    # Closest approaches: own position and the intruder's at the moment of minimum distance.
    ca_labelled = False
    for tid, c in ca.items():
        if tid not in traffic:
            continue
        s = traffic[tid]
        t = float(c["t_s"])
        i_own = int(np.argmin(np.abs(own[:, 0] - t)))
        i_tr = int(np.argmin(np.abs(s[:, 0] - t)))
        ax_top.plot([own[i_own, 2], s[i_tr, 2]], [own[i_own, 1], s[i_tr, 1]], ":", color="tab:purple", lw=1.2)
        ax_top.plot(own[i_own, 2], own[i_own, 1], "x", color="tab:purple", ms=8, mew=2,
                    label=None if ca_labelled else "closest approach", zorder=6)
        ax_top.add_patch(Circle((s[i_tr, 2], s[i_tr, 1]), data.safety_radius_m, fill=False,
                                color="tab:red", lw=0.9, ls="--", alpha=0.8, zorder=1))
        ca_labelled = True
    # Frame the vehicle's world: the route, the flown path and what lies near them; long
    # intruder tracks are clipped rather than shrinking everything else.
    pts = [own[:, 1:3]]
    if len(route):
        pts.append(route[:, :2])
    if len(avoid):
        pts.append(avoid[:, :2])
    box = np.vstack(pts)
    margin = max(3.0 * data.safety_radius_m, 400.0)
    lo = box.min(axis=0) - margin
    hi = box.max(axis=0) + margin
    ax_top.set_xlim(lo[1], hi[1])
    ax_top.set_ylim(lo[0], hi[0])
    ax_top.set_xlabel("east (m)")
    ax_top.set_ylabel("north (m)")
    ax_top.set_aspect("equal", adjustable="box")
    ax_top.grid(True, alpha=0.3)
    ax_top.legend(loc="best", fontsize=8)
    ax_top.set_title(f"top view (circles: safety radius RS = {data.safety_radius_m:g} m)", fontsize=9)

    # Altitude profile against time.
    ax_alt.plot(own[:, 0], own[:, 3], "-", color="tab:blue", lw=2.0, label="own altitude")
    for tid, s in traffic.items():
        if np.ptp(s[:, 1:3], axis=0).max() > 1.0 or np.ptp(s[:, 3]) > 1.0:
            ax_alt.plot(s[:, 0], s[:, 3], "-", color="tab:red", lw=0.8, alpha=0.7)
    if data.safety_half_height_m:
        ax_alt.fill_between(own[:, 0], own[:, 3] - data.safety_half_height_m,
                            own[:, 3] + data.safety_half_height_m, color="tab:blue", alpha=0.1,
                            label="safety volume (vertical)")
    # Each traffic's altitude at its closest approach, with the safety extent above and below
    # it: the own altitude line must pass outside the bar or far away horizontally.
    v_extent = data.safety_half_height_m or data.safety_radius_m
    marked = False
    for tid, c in ca.items():
        if tid not in traffic:
            continue
        s = traffic[tid]
        t = float(c["t_s"])
        alt = float(s[int(np.argmin(np.abs(s[:, 0] - t))), 3])
        ax_alt.errorbar([t], [alt], yerr=[[v_extent], [v_extent]], fmt="o", ms=3, color="tab:purple",
                        elinewidth=0.8, capsize=2, alpha=0.7,
                        label=None if marked else "traffic at closest approach (+- safety extent)")
        marked = True
    ax_alt.set_xlabel("time (s)")
    ax_alt.set_ylabel("altitude (m)")
    ax_alt.grid(True, alpha=0.3)
    ax_alt.legend(loc="best", fontsize=8)
    ax_alt.set_title("altitude profile (red: moving traffic)", fontsize=9)

    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    tmp.replace(out)
    return out


def waypoints_from_events(events: Iterable[Mapping[str, Any]]) -> list[dict[str, float]]:
    """Collect the avoidance waypoints announced by ``manoeuvre`` events (deduplicated)."""
    seen: set[tuple[float, float, float]] = set()
    out: list[dict[str, float]] = []
    for ev in events:
        if ev.get("type") != "manoeuvre":
            continue
        for w in ev.get("waypoints", ()) or ():
            key = (round(float(w["north_m"]), 1), round(float(w["east_m"]), 1), round(float(w["alt_m"]), 1))
            if key not in seen:
                seen.add(key)
                out.append({"north_m": key[0], "east_m": key[1], "alt_m": key[2]})
    return out
