"""The optimal planner is calm: few mission uploads, no side reversals against one threat.

Closed loop in fast time (``companion.sim.fastsim``). Pass sides are recomputed here independently
of ``companion.planner.sides``: each committed plan is flown as straight legs (own position ->
plan waypoints -> route from the rejoin index) at its speeds, against the scenario's true
straight-line traffic, and the side is the sign of the horizontal miss across the relative
path at the closest approach (``> 0``: the threat passes on our left).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometries import base, mover

from companion.config import CompanionConfig
from companion.sim.fastsim import effective_config, run_scenario
from companion.core.model import Manoeuvre, Waypoint
from companion.planner import RouteContext
from companion.planner.route import RouteFrame
from companion.planner.optimal import OptimalPlanner
from sim_vehicle.scenario import load_scenario, scenario_from_dict

SCENARIOS = Path(__file__).resolve().parents[2] / "config" / "scenarios"
RS = CompanionConfig().safety.radius_m
SIDE_MIN_M = 0.5 * RS  # a smaller lateral miss is a pass above/below, not a side

# upload targets (the fastsim summary's mission_uploads, restore included)
MAX_UPLOADS = {"obstacle_field": 4, "demo": 5}
SINGLE_THREAT = ("head_on", "overtaking", "climbing_intruder", "crossing_right", "stationary_obstacle", "popup")
MAX_UPLOADS_SINGLE = 2  # one avoidance and one restore


class Recorder(OptimalPlanner):
    """The optimal planner, recording what it was given when it committed a plan."""

    def __init__(self, cfg: CompanionConfig) -> None:
        super().__init__(cfg)
        self.commits: list[tuple[float, np.ndarray, tuple, object]] = []  # (t, own pos NED, route wps, plan)
        # per commit: the track keys (id * 2 + is_radar) whose pass sides the planner remembered
        # before that cycle, i.e. the encounters still going on
        self.remembered: list[frozenset[int]] = []

    def decide(self, *, now, own, tracks, route):  # noqa: ANN001, ANN201
        before = frozenset(self.sides.keys())
        d = super().decide(now=now, own=own, tracks=tracks, route=route)
        if d.action == "avoid":
            self.commits.append((now, own.pos_ned.copy(), route.waypoints, d.plan))
            self.remembered.append(before)
        return d


def fly(scenario_dict_or_path, transfer_delay_s: float = 0.3) -> tuple[dict, Recorder, list[dict]]:  # noqa: ANN001
    """Run a scenario (a path or a dict) with the recording planner in the loop. A longer
    ``transfer_delay_s`` stands in for a slow radio: the vehicle flies the old mission meanwhile."""
    if isinstance(scenario_dict_or_path, Path):
        sc = load_scenario(scenario_dict_or_path)
        raw = yaml.safe_load(scenario_dict_or_path.read_text())
    else:
        sc = scenario_from_dict(scenario_dict_or_path)
        raw = scenario_dict_or_path
    cfg = effective_config(CompanionConfig(), sc)
    rec = Recorder(cfg)
    res = run_scenario(sc, cfg, planner=rec, record_truth=False, transfer_delay_s=transfer_delay_s)
    return res.summary, rec, raw["traffic"]


def mission_leg(pos: np.ndarray, mission: list[dict]) -> int:
    """Index of the scenario mission's leg (from item i to i + 1) that ``pos`` projects onto, by
    the planner's own route frame."""
    wps = [Waypoint(north_m=m["north_m"], east_m=m["east_m"], alt_m=m["alt_m"]) for m in mission]
    frame = RouteFrame(RouteContext(leg_start=wps[0], waypoints=tuple(wps[1:])))
    return int(frame.leg_index(frame.project(pos)[0]))


def true_motion(traffic: list[dict]) -> dict[int, tuple[np.ndarray, np.ndarray, float]]:
    """Track id -> (position NED at appear_s, velocity NED, appear_s) for straight-line traffic."""
    out = {}
    for t in traffic:
        assert "manoeuvres" not in t, "the independent side check assumes straight-line traffic"
        p, v = t["position"], t.get("velocity") or {}
        pos = np.array([p["north_m"], p["east_m"], -p["alt_m"]], float)
        vel = np.array([v.get("north_mps", 0.0), v.get("east_mps", 0.0), -v.get("up_mps", 0.0)], float)
        out[int(t["id"])] = (pos, vel, float(t.get("appear_s", 0.0)))
    return out


def planned_positions(own_pos: np.ndarray, plan, route_wps: tuple, cruise: float, dt: float, n: int) -> np.ndarray:  # noqa: ANN001
    """(n, 3) NED positions every ``dt`` along straight legs own -> plan -> route tail."""
    pts = [own_pos] + [w.pos_ned for w in plan.waypoints] + [w.pos_ned for w in route_wps[plan.rejoin_index :]]
    speeds = [cruise]
    cur = cruise
    for w in list(plan.waypoints) + list(route_wps[plan.rejoin_index :]):
        cur = w.speed_mps or cur
        speeds.append(cur)
    out = np.empty((n, 3))
    i, p = 0, np.array(pts[0], float)
    for k in range(n):
        out[k] = p
        step = dt
        while step > 1e-9:
            if i + 1 >= len(pts):  # past the last point: straight on
                d = np.array(pts[-1]) - np.array(pts[-2]) if len(pts) > 1 else np.array([1.0, 0.0, 0.0])
                d = d / max(np.linalg.norm(d[:2]), 1e-9)
                p = p + d * speeds[-1] * step
                break
            leg = np.array(pts[i + 1], float) - p
            dist = float(np.linalg.norm(leg))
            can = speeds[i + 1] * step
            if can >= dist:
                p = np.array(pts[i + 1], float)
                step -= dist / speeds[i + 1]
                i += 1
            else:
                p = p + leg / dist * can
                step = 0.0
    return out


def lateral_side(t_s: float, own_pos: np.ndarray, plan, route_wps: tuple, motion, cruise: float) -> int:  # noqa: ANN001
    """+1 / -1: the threat passes on our left / right at the closest approach; 0: no lateral side."""
    dt, n = 0.5, 300
    own = planned_positions(own_pos, plan, route_wps, cruise, dt, n)
    p0, v, appear = motion
    tt = t_s + dt * np.arange(n)
    trk = p0 + v * np.maximum(tt - appear, 0.0)[:, None]
    r = trk - own
    k = int(np.argmin(np.linalg.norm(r, axis=1)))
    if k == 0 or k == n - 1:
        return 0  # already past, or beyond the window
    w = (r[k + 1] - r[k - 1]) / (2 * dt)
    wh = math.hypot(w[0], w[1])
    lat = (w[0] * r[k, 1] - w[1] * r[k, 0]) / max(wh, 1e-9)
    return 0 if abs(lat) < SIDE_MIN_M else (1 if lat > 0 else -1)


def side_reversals(rec: Recorder, traffic: list[dict], cruise: float) -> dict[tuple[int, int], list[int]]:
    """Per encounter ``(threat id, encounter number)``: the sequence of true lateral sides of the
    plans committed against it. An encounter ends when the planner forgets the threat's side
    (it was passed: behind, diverging and clear), so a track met twice in one flight (the demo's
    pop-up, crossed again after a later detour) is two encounters, each of which must keep its
    side."""
    motion = true_motion(traffic)
    seq: dict[tuple[int, int], list[int]] = {}
    for (t_s, own_pos, route_wps, plan), numbers in zip(rec.commits, encounter_numbers(rec, traffic)):
        for tid in plan.threat_ids:
            if tid in motion:
                s = lateral_side(t_s, own_pos, plan, route_wps, motion[tid], cruise)
                if s:
                    seq.setdefault((tid, numbers[tid]), []).append(s)
    return seq


def encounter_numbers(rec: Recorder, traffic: list[dict]) -> list[dict[int, int]]:
    """Per commit of ``rec``: for each of its threat ids, the number of the encounter with that
    threat (0, 1, ...): a new one starts when the planner no longer remembered its side."""
    radar = {int(t["id"]): t.get("sensor") == "radar" for t in traffic}
    current: dict[int, int] = {}
    out: list[dict[int, int]] = []
    for (_, _, _, plan), remembered in zip(rec.commits, rec.remembered):
        for tid in plan.threat_ids:
            if tid not in current or tid * 2 + int(radar.get(tid, False)) not in remembered:
                current[tid] = current.get(tid, -1) + 1
        out.append({tid: current[tid] for tid in plan.threat_ids})
    return out


def n_reversals(sides: list[int]) -> int:
    return sum(1 for a, b in zip(sides, sides[1:]) if a != b)


@pytest.mark.parametrize("name", sorted(MAX_UPLOADS))
def test_upload_budget_on_the_busy_scenarios(name: str) -> None:
    summary, rec, traffic = fly(SCENARIOS / f"{name}.yaml")
    assert summary["min_distance_m"] >= RS, f"{name}: min separation {summary['min_distance_m']:.1f} m"
    assert summary["completed"]
    assert summary["mission_uploads"] <= MAX_UPLOADS[name], f"{name}: {summary['mission_uploads']} uploads"
    assert all(p.manoeuvre is not Manoeuvre.NONE for _, _, _, p in rec.commits), "an avoidance named 'none'"


@pytest.mark.parametrize("transfer_delay_s", [0.3, 2.0])
def test_demo_never_reverses_sides_against_a_threat(transfer_delay_s: float) -> None:
    # With a 2 s transfer the previous planner passed the crossing intruder left, left, then right.
    summary, rec, traffic = fly(SCENARIOS / "demo.yaml", transfer_delay_s)
    assert summary["min_distance_m"] >= RS
    seq = side_reversals(rec, traffic, 20.0)
    assert seq, "no lateral passes found: the side check saw nothing"
    assert all(n_reversals(s) == 0 for s in seq.values()), f"pass sides per threat: {seq}"
    # the reported manoeuvre (side of the route) does not alternate against one threat within
    # one encounter on one leg either ("left" of the north leg is west, of the east leg south;
    # the demo's pop-up, avoided on the north leg, is met again, as a new encounter, after a
    # later detour: with the rules of the air on, passing behind the second crossing aircraft
    # takes the vehicle back across the pop-up's path)
    mission = yaml.safe_load((SCENARIOS / "demo.yaml").read_text())["mission"]
    kinds: dict[tuple[int, int, int], list[str]] = {}
    for (_, pos, _, p), numbers in zip(rec.commits, encounter_numbers(rec, traffic)):
        if p.manoeuvre in (Manoeuvre.LEFT, Manoeuvre.RIGHT):
            leg = mission_leg(pos, mission)
            for tid in p.threat_ids:
                kinds.setdefault((tid, numbers[tid], leg), []).append(p.manoeuvre.value)
    assert all(n_reversals(k) == 0 for k in kinds.values()), f"manoeuvres per threat: {kinds}"
    assert rec.counters["side_reversals"] == 0


@pytest.mark.parametrize("name", SINGLE_THREAT)
def test_single_threat_avoid_adjust_at_most_once_restore(name: str) -> None:
    summary, rec, _ = fly(SCENARIOS / f"{name}.yaml")
    assert summary["min_distance_m"] >= RS
    assert summary["mission_uploads"] <= MAX_UPLOADS_SINGLE, f"{name}: {summary['mission_uploads']} uploads"


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_noisy_head_on_keeps_the_first_side(seed: int) -> None:
    # nearly dead ahead (20 m right of the route), so that the side is a close call, with noisy,
    # dropping-out surveillance
    sc = base("noisy_head_on", [mover(1, 3600, 20, 100, -30, 0)])
    sc["surveillance"].update({"position_noise_m": 10.0, "altitude_noise_m": 5.0, "dropout_prob": 0.15, "seed": seed})
    summary, rec, traffic = fly(sc)
    assert summary["min_distance_m"] >= RS
    assert summary["completed"]
    seq = side_reversals(rec, traffic, 20.0)
    assert seq and all(n_reversals(s) == 0 for s in seq.values()), f"seed {seed}: sides {seq}"
    assert summary["mission_uploads"] <= MAX_UPLOADS_SINGLE, f"seed {seed}: {summary['mission_uploads']} uploads"
