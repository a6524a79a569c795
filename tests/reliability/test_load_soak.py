"""Quick CI variants of the load and soak benchmarks (bench/load.py, bench/soak.py: the full
10,000-track flood and the 1-hour soak are run from there); each prints its figures."""

from __future__ import annotations

from bench.load import run_load
from bench.soak import run_soak


def test_flood_of_tracks_and_telemetry_keeps_the_cycle_in_its_period_and_ages_out() -> None:
    res = run_load(tracks=2000, telemetry_hz=1000.0, duration_s=4.0, drop_after_s=2.0)
    print(f"\nload (CI): {res}")
    assert res["tracks_max"] == 2000  # every distinct track was decoded and tracked
    assert res["cycles"] >= 6  # kept deciding at ~2 Hz through the flood
    assert res["cycle_p99_s"] < res["period_s"] and res["late_p99_s"] < res["period_s"]
    assert res["tracks_left"] == 0  # stale tracks evicted once the flood stopped
    assert res["bus_drops"] == 0
    assert res["rss_growth_mib"] < 64  # 2,000 tracks cost about 1 MiB here


def test_fast_time_soak_has_no_growth_in_memory_or_cycle_time() -> None:
    res = run_soak(900.0, seed=2, window_s=150.0)
    print(f"\nsoak (CI): {res}")
    # enough avoidance to exercise the loop: 3 avoid decisions with the 25 s manoeuvre time (9 with
    # 35 s; the later trigger waits out passes that stay clear), among 42 intruders
    assert res["intruders"] >= 30 and res["avoidances"] >= 3
    assert res["tracks_max"] < 40  # tracks of departed traffic are dropped, not accumulated
    assert res["rss_growth_mib"] < 8.0
    assert res["cycle_p99_last_ms"] < max(3.0 * res["cycle_p99_first_ms"], 50.0)
    assert res["min_distance_m"] > 150.0
