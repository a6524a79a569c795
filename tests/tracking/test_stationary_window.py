"""Stationarity of position-only (radar) tracks by a slope test over the positions of the last
``tracking.stationary_window_s``, instead of the alpha-beta speed alone: a still
obstacle stays still in the picture (no spurious velocity drifting its predicted position into a
plan), a mover is not frozen, and an obstacle that starts to move is released with its velocity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import ConfigError, TrackingConfig, config_from_dict
from companion.core.model import TrafficReport
from companion.core.tracking import STATIONARY_WINDOW_MIN, Tracker, window_slope

CFG = TrackingConfig()
NOISE_M = 3.0  # the bundled scenarios' radar position noise, 1-sigma
P0 = np.array([1500.0, 10.0, -100.0])  # north, east, down


def radar(t: float, p: np.ndarray) -> TrafficReport:
    return TrafficReport(t_s=t, source="radar", track_id=1, north_m=float(p[0]), east_m=float(p[1]),
                         alt_m=float(-p[2]), velocity_valid=False)


def fly(cfg: TrackingConfig, positions: np.ndarray, horizon_s: float = 30.0):  # noqa: ANN201
    """Feed one report per second; per report: (stationary, velocity, position predicted
    ``horizon_s`` ahead: dead-reckoned as the planner does, since predict() past
    ``drop_after_s`` would drop the track)."""
    trk = Tracker(cfg)
    out = []
    for k, p in enumerate(positions):
        assert trk.update(radar(float(k), p), now=float(k))
        ts = trk.predict(float(k))
        out.append((bool(ts.stationary[0]), ts.vel_ned[0].copy(), ts.pos_ned[0] + horizon_s * ts.vel_ned[0]))
    return out


def noisy(path: np.ndarray, seed: int) -> np.ndarray:
    return path + np.random.default_rng(seed).normal(0.0, NOISE_M, path.shape)


def test_window_slope_reference_values() -> None:
    line = [(float(t), 100.0 + 2.0 * t, -3.0 * t, -50.0) for t in range(10)]
    v, chi2 = window_slope(line, 10.0)
    assert v == pytest.approx((2.0, -3.0, 0.0), abs=1e-12)
    assert chi2 == math.inf  # a slope with no scatter: certainly moving
    still = [(float(t), 5.0, 6.0, 7.0) for t in range(10)]
    assert window_slope(still, 10.0) == ((0.0, 0.0, 0.0), 0.0)
    # a 1 m zig-zag about a still point, irregular times: slope ~0, small chi-square
    zig = [(t, 5.0 + (1.0 if k % 2 else -1.0), 6.0, 7.0) for k, t in enumerate((0.0, 0.9, 2.1, 3.0, 4.2, 5.0))]
    v, chi2 = window_slope(zig, 10.0)
    assert abs(v[0]) < 0.5 and chi2 < 3.0
    # scatter above the cap is motion, not noise: capping it makes the same slope significant
    wide = [(float(t), 40.0 * (-1) ** t + 1.0 * t, 0.0, 0.0) for t in range(20)]
    assert window_slope(wide, 10.0)[1] > window_slope(wide, 1e9)[1]


def test_a_still_radar_obstacle_stays_still_and_does_not_drift() -> None:
    positions = noisy(np.tile(P0, (300, 1)), seed=11)
    win = fly(CFG, positions)
    old = fly(dataclasses.replace(CFG, stationary_window_s=0), positions)
    settled = slice(STATIONARY_WINDOW_MIN + 2, None)

    def drift(run) -> np.ndarray:  # noqa: ANN001
        return np.array([np.linalg.norm(p - P0) for _, _, p in run[settled]])

    def flips(run) -> int:  # noqa: ANN001
        s = [st for st, _, _ in run[settled]]
        return sum(a != b for a, b in zip(s, s[1:]))

    # with the window: still nearly always, and its 30 s prediction stays where it is
    assert np.mean([st for st, _, _ in win[settled]]) > 0.97
    assert flips(win) <= 6
    assert np.percentile(drift(win), 99) < 3.0 * NOISE_M
    # the alpha-beta speed alone: a spurious velocity moves the prediction tens of metres
    assert np.percentile(drift(old), 99) > 3.0 * np.percentile(drift(win), 99)
    assert flips(old) > 5 * max(flips(win), 1)


@pytest.mark.parametrize("speed_mps", [1.0, 3.0, 15.0])
def test_a_steady_mover_is_not_frozen(speed_mps: float) -> None:
    v = np.array([0.6, -0.8, 0.0]) * speed_mps
    positions = noisy(P0 + np.arange(120)[:, None] * v, seed=5)
    run = fly(CFG, positions)[STATIONARY_WINDOW_MIN + 12:]  # a full window
    assert np.mean([st for st, _, _ in run]) < 0.05
    # and its velocity is the alpha-beta estimate (0.2 sigma / T of noise per axis)
    assert np.median([np.linalg.norm(vel - v) for _, vel, _ in run]) < 1.0


def test_an_obstacle_that_starts_moving_is_released_with_its_velocity() -> None:
    v = np.array([4.0, 0.0, 0.0])
    path = np.vstack([np.tile(P0, (60, 1)), P0 + np.arange(1, 41)[:, None] * v])
    run = fly(CFG, noisy(path, seed=2))
    assert all(st for st, _, _ in run[STATIONARY_WINDOW_MIN + 2:60])
    released = next(k for k in range(60, 100) if not run[k][0])
    assert released <= 60 + 6  # within a few reports of the start
    assert not any(st for st, _, _ in run[released:])
    assert np.linalg.norm(run[released + 5][1] - v) < 1.5


def test_the_window_is_per_track_and_restarts_with_the_track() -> None:
    trk = Tracker(CFG)
    rng = np.random.default_rng(0)
    for k in range(30):
        trk.update(radar(float(k), P0 + rng.normal(0, NOISE_M, 3)), now=float(k))
    assert trk.predict(29.0).stationary[0]
    # silent past drop_after_s, then back somewhere else and moving: a new track, a new window
    t0 = 30.0 + CFG.drop_after_s + 1.0
    for k in range(STATIONARY_WINDOW_MIN + 4):
        trk.update(radar(t0 + k, P0 + np.array([500.0 + 10.0 * k, 0.0, 0.0])), now=t0 + k)
    ts = trk.predict(t0 + STATIONARY_WINDOW_MIN + 3)
    assert not ts.stationary[0]
    np.testing.assert_allclose(ts.vel_ned[0], [10.0, 0.0, 0.0], atol=1e-6)


def test_the_window_is_in_seconds_whatever_the_report_rate() -> None:
    # 10 Hz reports: the window keeps one position a second (not the last 20 reports, 2 s, whose
    # slope test could not tell a 3 m/s mover from a still obstacle), so a still obstacle settles
    # as it does at 1 Hz and a slow mover is not frozen
    t = np.arange(0.0, 60.0, 0.1)
    still = P0 + np.random.default_rng(4).normal(0.0, NOISE_M, (t.size, 3))
    v = np.array([1.5, 0.0, 0.0])
    mover = P0 + t[:, None] * v + np.random.default_rng(5).normal(0.0, NOISE_M, (t.size, 3))
    for path, want in ((still, True), (mover, False)):
        trk = Tracker(CFG)
        states = []
        for tk, p in zip(t, path):
            trk.update(radar(float(tk), p), now=float(tk))
            states.append(bool(trk.predict(float(tk)).stationary[0]))
        settled = states[int(25 / 0.1):]  # past one full window
        assert np.mean([s == want for s in settled]) > 0.97, (want, np.mean(settled))


def test_a_bad_window_is_named() -> None:
    with pytest.raises(ConfigError, match="tracking.stationary_window_s"):
        config_from_dict({"tracking": {"stationary_window_s": -1}})
    assert config_from_dict({"tracking": {"stationary_window_s": 0}}).tracking.stationary_window_s == 0
