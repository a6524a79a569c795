"""Fast-time closed loop: baseline conflict, determinism, the avoid/upload/restore mechanics.

The loop mechanics are tested with a small scripted planner (a test double defined here) so
that they do not depend on the real planners' tuning; the real strategies are exercised where
they exist (the per-geometry closed-loop separation tests live in tests/planner/).
"""

from __future__ import annotations

import importlib.util
import math
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.cli import main as cli_main
from companion.config import CompanionConfig
from companion.sim.fastsim import FastSimResult, effective_config, run_scenario
from companion.core.model import MAV_CMD_DO_CHANGE_SPEED, Manoeuvre, OwnState, ThreatLevel, Waypoint
from companion.planner import AvoidancePlan, Decision, RouteContext, ThreatInfo
from companion.core.tracking import TrackSet
from sim_vehicle.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[2]
RS = CompanionConfig().safety.radius_m


def head_on(**surv: Any) -> dict[str, Any]:
    d: dict[str, Any] = {
        "name": "head_on",
        "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
        "duration_s": 400,
        "vehicle": {"type": "fixed_wing", "cruise_speed_mps": 20, "start": {"north_m": 0, "east_m": 0, "alt_m": 100}},
        "mission": [{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 4000, "east_m": 0, "alt_m": 100}],
        "traffic": [
            {"id": 0xA1B2C3, "sensor": "adsb", "position": {"north_m": 4000, "east_m": 0, "alt_m": 100},
             "velocity": {"north_mps": -40, "east_mps": 0, "up_mps": 0}},
        ],
    }
    if surv:
        d["surveillance"] = surv
    return d


class ScriptedPlanner:
    """Test double: sidestep ``offset_m`` east (or slow down) once an intruder closes within
    ``trigger_m``; restore once every track is ``clear_m`` behind. Records what it was given."""

    def __init__(self, *, offset_m: float = 300.0, trigger_m: float = 2500.0, clear_m: float = 300.0,
                 slow_mps: float | None = None) -> None:
        self.offset_m, self.trigger_m, self.clear_m, self.slow_mps = offset_m, trigger_m, clear_m, slow_mps
        self.state = "idle"
        self.seen: list[tuple[float, int, RouteContext]] = []

    def decide(self, *, now: float, own: OwnState, tracks: TrackSet, route: RouteContext) -> Decision:
        self.seen.append((now, len(tracks), route))
        if len(tracks) == 0:
            return Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)
        rel_n = float(tracks.pos_ned[0, 0]) - own.north_m
        threat = ThreatInfo(track_id=int(tracks.ids[0]), is_radar=bool(tracks.is_radar[0]),
                            level=ThreatLevel.CORRECTIVE, t_cpa_s=rel_n / 60.0, d_cpa_m=0.0,
                            horizontal_cpa_m=0.0, vertical_cpa_m=0.0, t_entry_s=max(0.0, (rel_n - RS) / 60.0))
        if self.state == "idle" and 0 < rel_n < self.trigger_m:
            self.state = "avoiding"
            if self.slow_mps is not None:
                wps = (Waypoint(north_m=own.north_m + 600, east_m=0.0, alt_m=100.0, speed_mps=self.slow_mps),)
                kind = Manoeuvre.SLOWER
            else:
                wps = (Waypoint(north_m=own.north_m + 300, east_m=self.offset_m, alt_m=100.0),
                       Waypoint(north_m=own.north_m + 1500, east_m=self.offset_m, alt_m=100.0))
                kind = Manoeuvre.RIGHT
            plan = AvoidancePlan(manoeuvre=kind, waypoints=wps, rejoin_index=0, threat_ids=(threat.track_id,),
                                 t_cpa_s=threat.t_cpa_s, d_cpa_m=0.0, distance_to_first_m=424.0, time_to_first_s=21.0,
                                 rate_of_turn_rad_s=0.3, manoeuvre_time_s=3.0, predicted_min_separation_m=self.offset_m,
                                 feasible=True)
            return Decision(action="avoid", plan=plan, threats=(threat,), level=threat.level)
        if self.state == "avoiding":
            if rel_n < -self.clear_m:
                self.state = "done"
                return Decision(action="restore", plan=None, threats=(), level=ThreatLevel.NONE)
            return Decision(action="keep", plan=None, threats=(threat,), level=threat.level)
        return Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)


def run(data: dict[str, Any], **kw: Any) -> FastSimResult:
    return run_scenario(scenario_from_dict(data), CompanionConfig(), **kw)


def test_none_strategy_flies_into_the_conflict() -> None:
    res = run(head_on(), strategy="none")
    s = res.summary
    assert s["completed"] is True
    assert s["min_distance_m"] < RS  # the geometry genuinely conflicts without avoidance
    assert s["mission_uploads"] == 0 and s["strategy"] == "none"
    assert not [e for e in res.events if e["type"] in ("manoeuvre", "upload")]
    # Summary keys of the sim-vehicle format (docs/interfaces.md) plus ours.
    for key in ("scenario", "sim_time_s", "completed", "min_distance_m", "closest_approach", "mission_uploads",
                "final_mission", "path_length_m", "nominal_path_length_m", "max_path_deviation_m", "tracker"):
        assert key in s
    assert s["tracker"]["accepted"] > 50  # the intruder's 1 Hz ADS-B went through the tracker


def test_truth_rows_at_10_hz_with_required_fields() -> None:
    res = run(head_on(), strategy="none")
    rows = res.truth_rows
    assert len(rows) >= 10 * res.summary["sim_time_s"] - 2
    r = rows[100]
    assert set(r) >= {"t_s", "own", "traffic", "mission_seq"}
    assert set(r["own"]) >= {"north_m", "east_m", "alt_m", "speed_mps", "heading_deg"}
    assert run(head_on(), strategy="none", record_truth=False).truth_rows == []


def test_runs_are_deterministic_with_noise_and_dropout() -> None:
    data = head_on(position_noise_m=15.0, altitude_noise_m=5.0, dropout_prob=0.2, seed=7)
    a = run(data, planner=ScriptedPlanner())
    b = run(data, planner=ScriptedPlanner())
    assert a.summary == b.summary and a.events == b.events
    assert json.dumps(a.summary)  # JSON-able


def test_scripted_avoidance_is_uploaded_flown_and_restored() -> None:
    planner = ScriptedPlanner()
    res = run(head_on(), planner=planner)
    s = res.summary
    kinds = [e["type"] for e in res.events]
    assert kinds.count("manoeuvre") == 1 and kinds.count("upload") == 1 and kinds.count("restore") == 1
    assert kinds.index("threat") < kinds.index("manoeuvre") < kinds.index("upload") < kinds.index("restore")
    man = next(e for e in res.events if e["type"] == "manoeuvre")
    for key in ("t_s", "track_id", "t_cpa_s", "d_cpa_m", "manoeuvre", "waypoints", "distance_to_first_m",
                "time_to_first_s", "rate_of_turn_rad_s", "manoeuvre_time_s"):
        assert key in man
    assert man["manoeuvre"] == "right" and man["track_id"] == 0xA1B2C3
    up = next(e for e in res.events if e["type"] == "upload")
    assert up["t_s"] == pytest.approx(man["t_s"] + 0.3)  # the modelled transfer delay
    # Separation held (300 m sidestep vs RS 150 m), the mission completed, the operator's route back.
    assert s["min_distance_m"] > RS
    assert s["completed"] and s["mission_uploads"] == 2
    assert len(s["final_mission"]) == 3  # home + the operator's two waypoints
    assert s["final_mission"][-1]["lat_deg"] == pytest.approx(47.397742 + 4000 / 111_200, abs=2e-4)
    assert 250.0 < s["max_path_deviation_m"] < 400.0
    # The planner always saw the operator's route (operator numbering), never the spliced one.
    for _, _, route in planner.seen:
        assert route.waypoints[-1].north_m == pytest.approx(4000.0, abs=0.01)
    # While the avoidance was flown the vehicle was actually out to the side.
    t_up = up["t_s"]
    beside = [r for r in res.truth_rows if t_up + 25 < r["t_s"] < t_up + 45]
    assert beside and all(r["own"]["east_m"] > 200 for r in beside)


def test_transfer_delay_zero_and_px4_flavour() -> None:
    res = run(head_on(), planner=ScriptedPlanner(), transfer_delay_s=0.0, flavour="px4")
    man = next(e for e in res.events if e["type"] == "manoeuvre")
    up = next(e for e in res.events if e["type"] == "upload")
    assert up["t_s"] == man["t_s"]
    assert res.summary["min_distance_m"] > RS and res.summary["completed"]
    assert len(res.summary["final_mission"]) == 2  # PX4: no home item
    with pytest.raises(ValueError, match="transfer_delay_s"):
        run(head_on(), strategy="none", transfer_delay_s=-1.0)


def test_speed_manoeuvre_changes_speed_and_restore_gives_it_back() -> None:
    res = run(head_on(), planner=ScriptedPlanner(slow_mps=14.0))
    up = next(e for e in res.events if e["type"] == "upload")
    rows = res.truth_rows
    slow = [r["own"]["speed_mps"] for r in rows if up["t_s"] + 8 < r["t_s"] < up["t_s"] + 15]
    assert slow and max(slow) < 15.0
    assert rows[-1]["own"]["speed_mps"] == pytest.approx(20.0, abs=0.5)  # back to cruise after restore
    assert res.summary["completed"]
    assert all(item["command"] != MAV_CMD_DO_CHANGE_SPEED for item in res.summary["final_mission"])


def test_scenario_vehicle_limits_override_config() -> None:
    data = head_on()
    data["vehicle"].update({"cruise_speed_mps": 25, "max_bank_deg": 25, "max_speed_mps": 33})
    cfg = effective_config(CompanionConfig(), scenario_from_dict(data))
    assert (cfg.vehicle.cruise_speed_mps, cfg.vehicle.max_bank_deg, cfg.vehicle.max_speed_mps) == (25, 25, 33)
    assert cfg.vehicle.min_alt_m == CompanionConfig().vehicle.min_alt_m


@pytest.mark.skipif(importlib.util.find_spec("companion.planner.optimal") is None, reason="optimal planner not built")
def test_optimal_strategy_is_deterministic_on_head_on() -> None:
    a = run(head_on(), strategy="optimal", record_truth=False)
    b = run(head_on(), strategy="optimal", record_truth=False)
    assert a.summary == b.summary and a.events == b.events


# ----------------------------------------------------------------------------- CLI


def write_yaml(path: Path, data: dict[str, Any]) -> Path:
    import yaml

    path.write_text(yaml.safe_dump(data))
    return path


def test_cli_writes_summary_truth_events(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = write_yaml(tmp_path / "head_on.yaml", head_on())
    out = tmp_path / "o"
    out.mkdir()
    rc = cli_main(["simulate", "--scenario", str(scen), "--strategy", "none", "--summary", str(out / "s.json"),
                   "--truth", str(out / "t.jsonl"), "--events", str(out / "e.jsonl")])
    assert rc == 0
    summary = json.loads((out / "s.json").read_text())
    assert summary["scenario"] == "head_on" and summary["min_distance_m"] < RS
    lines = (out / "t.jsonl").read_text().splitlines()
    assert len(lines) > 1000 and json.loads(lines[0])["t_s"] == 0.0
    assert (out / "e.jsonl").exists()
    assert sorted(p.name for p in out.iterdir()) == ["e.jsonl", "s.json", "t.jsonl"]  # no temp files left
    text = capsys.readouterr().out
    assert "LOSS OF SEPARATION" in text and "completed" in text and "max deviation" in text


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda d: d["traffic"][0]["velocity"].update(north_mps="fast"), "traffic[0].velocity"),
        (lambda d: d.pop("mission"), "mission"),
        (lambda d: d.update(duration_s=-1), "duration_s"),
    ],
)
def test_cli_bad_scenario_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Any,
                                            words: str) -> None:
    data = head_on()
    mutate(data)
    scen = write_yaml(tmp_path / "bad.yaml", data)
    rc = cli_main(["simulate", "--scenario", str(scen), "--summary", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert "\n" not in err and "bad.yaml" in err and words in err
    assert not (tmp_path / "s.json").exists()


def test_cli_missing_files_and_bad_output_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["simulate", "--scenario", str(tmp_path / "nope.yaml")]) == 1
    assert "nope.yaml" in capsys.readouterr().err
    scen = write_yaml(tmp_path / "h.yaml", head_on())
    assert cli_main(["simulate", "--scenario", str(scen), "--summary", str(tmp_path / "no" / "s.json")]) == 1
    err = capsys.readouterr().err
    assert "--summary" in err and "does not exist" in err
    bad_cfg = tmp_path / "c.yaml"
    bad_cfg.write_text("safety: {radius_m: -1}\n")
    assert cli_main(["simulate", "--scenario", str(scen), "--config", str(bad_cfg)]) == 1
    assert "safety.radius_m" in capsys.readouterr().err


SHIPPED = sorted((ROOT / "config" / "scenarios").glob("*.yaml"))


@pytest.mark.skipif(not SHIPPED, reason="scenarios not shipped")
@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_runs_and_conflicts_without_avoidance(path: Path) -> None:
    from sim_vehicle.scenario import load_scenario

    res = run_scenario(load_scenario(path), CompanionConfig(), "none", record_truth=False)
    assert res.summary["min_distance_m"] < RS  # each shipped geometry is a genuine conflict
    assert res.summary["sim_time_s"] > 0 and json.dumps(res.summary)


def test_cli_config_before_subcommand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = write_yaml(tmp_path / "h.yaml", head_on())
    cfg = tmp_path / "c.yaml"
    cfg.write_text("safety: {radius_m: 400}\n")
    assert cli_main(["--config", str(cfg), "simulate", "--scenario", str(scen), "--strategy", "none"]) == 0
    assert "vs RS 400 m" in capsys.readouterr().out


def _per_point_distance(p: tuple[float, float], poly: np.ndarray) -> float:
    """The per-point distance the fast-time loop computed in every cycle before the reduction at
    the end of a run (kept here as the reference)."""
    if len(poly) == 1:
        return math.hypot(p[0] - poly[0, 0], p[1] - poly[0, 1])
    a = poly[:-1]
    ab = poly[1:] - a
    ap = np.asarray(p) - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    u = np.clip(np.einsum("ij,ij->i", ap, ab) / denom, 0.0, 1.0)
    closest = a + ab * u[:, None]
    return float(np.min(np.hypot(*(np.asarray(p) - closest).T)))


def test_the_largest_deviation_is_the_per_point_one() -> None:
    """The run's ``max_path_deviation_m`` is reduced once at the end over every cycle's position
    (``_max_distance_to_polyline``): the same figure, bit for bit, as the largest of the
    per-point distances it replaced, on routes of one point, one leg and several."""
    from companion.sim.fastsim import _max_distance_to_polyline

    rng = np.random.default_rng(11)
    for n_vertices in (1, 2, 5):
        for _ in range(20):
            poly = rng.uniform(-3000.0, 3000.0, (n_vertices, 2))
            if n_vertices == 5:
                poly[2] = poly[1]  # a zero-length leg
            pts = [tuple(p) for p in rng.uniform(-4000.0, 4000.0, (int(rng.integers(1, 50)), 2))]
            assert _max_distance_to_polyline(pts, poly) == max(_per_point_distance(p, poly) for p in pts)
    assert _max_distance_to_polyline([], np.zeros((2, 2))) == 0.0
