"""Traffic truth and reports (rates, noise, dropout, radar range, pop-up), and ground truth."""

from __future__ import annotations


import numpy as np
import pytest

from sim_vehicle.traffic import TrafficModel
from sim_vehicle.truth import LOG_PERIOD_S
from sim_vehicle.vehicle_sim import VehicleSim
from sv_helpers import scenario

POS = {"north_m": 1000.0, "east_m": 50.0, "alt_m": 120.0}


def _collect(model, t_end, dt, own=np.zeros(3)):
    out, t = [], 0.0
    prev = -0.01
    while t < t_end - 1e-9:
        t = round(t + dt, 9)
        out += model.reports(prev, t, own)
        prev = t
    return out


def test_truth_moves_in_straight_lines_and_pops_up_on_time():
    sc = scenario(traffic=[
        {"id": 1, "sensor": "adsb", "position": POS, "velocity": {"north_mps": -10, "east_mps": 5, "up_mps": 1}},
        {"id": 2, "sensor": "radar", "position": POS, "appear_s": 30, "disappear_s": 60},
    ])
    m = TrafficModel(sc)
    ids, pos, vel = m.truth(10.0)
    assert ids.tolist() == [1]
    assert pos[0] == pytest.approx([900.0, 100.0, -130.0])
    assert vel[0] == pytest.approx([-10.0, 5.0, -1.0])
    assert m.truth(30.0)[0].tolist() == [1, 2]
    assert m.truth(60.0)[0].tolist() == [1]
    reps2 = [r for r in _collect(m, 100, 0.1) if r.track_id == 2]
    assert reps2 and min(r.t_s for r in reps2) >= 30.0 and max(r.t_s for r in reps2) < 60.0


def test_adsb_reports_at_the_configured_rate_with_true_velocity_and_flags():
    sc = scenario(traffic=[{"id": 0xABC, "sensor": "adsb", "callsign": "X1", "position": POS,
                            "velocity": {"north_mps": -40}}], surveillance={"adsb_rate_hz": 2.0})
    reps = _collect(TrafficModel(sc), 50, 0.02)
    assert len(reps) == 101  # t = 0, 0.5, ..., 50 (the first target has phase 0)
    gaps = np.diff([r.t_s for r in reps])
    assert gaps == pytest.approx(np.full(len(gaps), 0.5))
    r = reps[10]
    assert r.source == "adsb" and r.velocity_valid and r.callsign == "X1" and r.emitter_type == 1
    assert r.v_north_mps == -40 and r.north_m == pytest.approx(1000 - 40 * r.t_s)
    assert not r.stationary


def test_stationary_adsb_obstacle_is_a_point_obstacle():
    sc = scenario(traffic=[{"id": 0xB0, "sensor": "adsb", "position": POS}])
    r = _collect(TrafficModel(sc), 2, 0.1)[0]
    assert r.emitter_type == 19 and r.stationary and (r.v_north_mps, r.v_east_mps) == (0, 0)


def test_reports_repeat_exactly_whatever_the_step_pattern():
    sc = scenario(traffic=[{"id": i + 1, "sensor": "adsb" if i % 2 else "radar", "position": POS,
                            "velocity": {"east_mps": 3.0 * i}} for i in range(5)],
                  surveillance={"position_noise_m": 10, "altitude_noise_m": 5, "dropout_prob": 0.2, "seed": 42})
    a = _collect(TrafficModel(sc), 60, 0.02)
    b = _collect(TrafficModel(sc), 60, 0.7)
    key = lambda r: (r.t_s, r.track_id)
    assert sorted(a, key=key) == sorted(b, key=key)
    c = _collect(TrafficModel(scenario(**{**dict(traffic=[{"id": 1, "sensor": "radar", "position": POS}]),
                                          "surveillance": {"position_noise_m": 10, "seed": 43}})), 60, 0.02)
    assert [r.north_m for r in c] != [r.north_m for r in a if r.track_id == 1][: len(c)]


def test_noise_and_dropout_statistics_match_the_surveillance_settings():
    sc = scenario(traffic=[{"id": i + 1, "sensor": "adsb", "position": POS} for i in range(20)],
                  surveillance={"position_noise_m": 8.0, "altitude_noise_m": 4.0, "dropout_prob": 0.25, "seed": 3})
    reps = _collect(TrafficModel(sc), 200, 1.0)
    expected = 20 * 200
    assert len(reps) == pytest.approx(0.75 * expected, rel=0.05)
    dn = np.array([r.north_m - POS["north_m"] for r in reps])
    da = np.array([r.alt_m - POS["alt_m"] for r in reps])
    assert abs(dn.mean()) < 0.5 and dn.std() == pytest.approx(8.0, rel=0.06)
    assert da.std() == pytest.approx(4.0, rel=0.06)


def test_radar_reports_only_within_range_and_without_velocity():
    sc = scenario(traffic=[{"id": 9, "sensor": "radar", "position": {"north_m": 3000, "east_m": 0, "alt_m": 100},
                            "velocity": {"north_mps": -20}}], surveillance={"radar_range_m": 1000})
    m = TrafficModel(sc)
    own = np.array([0.0, 0.0, -100.0])
    assert m.reports(0.0, 50.0, own) == []  # 3000 -> 2000 m: out of range
    near = m.reports(100.0, 120.0, own)  # 1000 -> 600 m
    assert len(near) == 20 and all(not r.velocity_valid and r.source == "radar" for r in near)
    assert m.reports(100.0, 120.0, None) == []


def test_truth_recorder_closest_approach_matches_the_geometry():
    # Head-on, 30 m lateral and 40 m vertical offset: CPA 50 m when abeam at north = 1333.3 m.
    sc = scenario(traffic=[{"id": 0xA1, "sensor": "adsb", "position": {"north_m": 4000, "east_m": 30, "alt_m": 140},
                            "velocity": {"north_mps": -40}}], duration_s=120)
    sim = VehicleSim(sc)
    while not sim.finished(0):
        sim.step(0.5)
    s = sim.summary()
    ca = s["closest_approach"][str(0xA1)]
    assert ca["distance_m"] == pytest.approx(50.0, abs=0.01)
    assert ca["horizontal_m"] == pytest.approx(30.0, abs=0.01)
    assert ca["vertical_m"] == pytest.approx(40.0, abs=0.01)
    assert ca["t_s"] == pytest.approx(4000 / 60, abs=0.02)
    assert s["min_distance_m"] == ca["distance_m"]
    assert set(s) >= {"scenario", "sim_time_s", "completed", "min_distance_m", "closest_approach", "mission_uploads",
                      "final_mission", "path_length_m", "nominal_path_length_m"}
    assert s["sim_time_s"] == pytest.approx(120.0)
    assert s["path_length_m"] == pytest.approx(2400.0, rel=1e-3)
    assert s["nominal_path_length_m"] == pytest.approx(4000.0)
    rows = sim.truth.rows
    ts = np.array([r["t_s"] for r in rows])
    assert np.diff(ts).max() <= LOG_PERIOD_S + 1e-6  # at least 10 Hz
    r = rows[100]
    assert set(r) == {"t_s", "own", "traffic", "mission_seq"}
    assert set(r["own"]) == {"north_m", "east_m", "alt_m", "speed_mps", "heading_deg"}
    assert r["traffic"][0]["id"] == 0xA1 and r["traffic"][0]["north_m"] == pytest.approx(4000 - 40 * r["t_s"], abs=1e-3)


def test_truth_uses_true_positions_not_the_noisy_reports():
    sc = scenario(traffic=[{"id": 5, "sensor": "radar", "position": {"north_m": 500, "east_m": 10, "alt_m": 100}}],
                  surveillance={"position_noise_m": 50.0}, duration_s=60)
    sim = VehicleSim(sc)
    while not sim.finished(0):
        sim.step(1.0)
        sim.reports_due()
    assert sim.summary()["closest_approach"]["5"]["distance_m"] == pytest.approx(10.0, abs=0.01)


def test_sim_clock_float_drift_never_duplicates_or_skips_a_report():
    sc = scenario(traffic=[{"id": i + 1, "sensor": "adsb", "position": POS} for i in range(3)])
    sim = VehicleSim(sc)
    reps = []
    for _ in range(3000):  # 60 s in 50 Hz steps: t accumulates float error
        sim.step(0.02)
        reps += sim.reports_due()
    keys = [(round(r.t_s, 6), r.track_id) for r in reps]
    assert len(keys) == len(set(keys))
    assert all(sum(1 for k in keys if k[1] == i + 1) in (60, 61) for i in range(3))


def test_truth_reduced_in_blocks_equals_step_by_step(monkeypatch):
    """The recorder folds blocks of steps into its minima at once; the result must be exactly
    the step-at-a-time one (first minimum wins, absent targets never count, gates included),
    across block boundaries and with targets appearing and disappearing mid-block."""
    import sim_vehicle.truth as truth

    sc = scenario(traffic=[
        {"id": 1, "sensor": "adsb", "position": {"north_m": 3000, "east_m": 40, "alt_m": 110},
         "velocity": {"north_mps": -30, "up_mps": 0.5}},
        {"id": 2, "sensor": "radar", "position": {"north_m": 800, "east_m": -20, "alt_m": 100},
         "appear_s": 13.37, "disappear_s": 41.01},
        # closest while absent: it must not count before it appears
        {"id": 3, "sensor": "adsb", "position": {"north_m": 400, "east_m": 5, "alt_m": 100},
         "velocity": {"east_mps": 2}, "appear_s": 29.99},
    ], duration_s=90)

    def run():  # noqa: ANN202
        sim = VehicleSim(sc, truth_vertical_gates_m=(30.5, 5.0))
        while not sim.finished(0):
            sim.step(0.7)
        return sim.summary()

    blocked = run()
    monkeypatch.setattr(truth, "_BLOCK_STEPS", 1)
    assert run() == blocked
    monkeypatch.setattr(truth, "_BLOCK_STEPS", 7)
    assert run() == blocked
    assert blocked["closest_approach"]["3"]["t_s"] >= 29.99
