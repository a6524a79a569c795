"""Tracker.update_many: a burst folded at once leaves exactly the state of update() on each
report in turn; and the write-behind storage (Python rows, numpy arrays synced before reads)
stays consistent through creations, evictions, shadows, re-initialisations and drops.

Deterministic in CI through the ``ci`` Hypothesis profile (tests/conftest.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.config import TrackingConfig
from companion.core.model import OwnState, TrafficReport
from companion.core.tracking import Tracker

OWN = OwnState(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)


@st.composite
def report(draw: st.DrawFn, t: float) -> TrafficReport:
    radar = draw(st.booleans())
    tid = draw(st.integers(1, 6))
    # A track's "true" course (so most reports fold in) plus noise, jumps and the odd NaN.
    n = tid * 400.0 + 30.0 * t + draw(st.sampled_from([0.0, 0.0, 0.0, 3.0, -2.0, 4000.0, -9000.0]))
    e = -tid * 300.0 + draw(st.floats(-5.0, 5.0))
    alt = draw(st.sampled_from([100.0, 100.0, 120.0, math.nan, 1e6]))
    vel = draw(st.booleans()) and not radar
    return TrafficReport(
        t_s=t - draw(st.sampled_from([0.0, 0.0, 0.0, 0.5, 3.0])), source="radar" if radar else "adsb", track_id=tid,
        north_m=n, east_m=e, alt_m=alt, v_north_mps=draw(st.sampled_from([30.0, 30.0, 31.0, 0.0, 90.0, 400.0])),
        v_east_mps=0.0, v_up_mps=0.0, velocity_valid=vel, stationary=draw(st.booleans()) and draw(st.booleans()))


@st.composite
def bursts(draw: st.DrawFn) -> list[tuple[float, list[TrafficReport], bool]]:
    """(now, reports, predict after) triples with time moving forward (sometimes a long gap)."""
    out, now = [], 0.0
    for _ in range(draw(st.integers(1, 12))):
        now += draw(st.sampled_from([0.0, 0.1, 0.5, 1.0, 2.0, 25.0]))
        reps = draw(st.lists(report(now), min_size=0, max_size=10))
        out.append((now, reps, draw(st.booleans())))
    return out


def _state(tr: Tracker, now: float) -> tuple:
    ts = tr.predict(now)
    arrays = tuple(np.asarray(getattr(ts, f.name)).tolist() for f in dataclasses.fields(ts) if f.name != "t_s")
    return (len(tr), dict(tr.counters), repr(arrays), [dataclasses.astuple(e) for e in tr.suspect_events])


def _check_storage(tr: Tracker) -> None:
    """After a sync the arrays hold exactly the Python rows, and the row map is a bijection."""
    tr._sync()
    n = len(tr)
    assert len(tr._fr) == len(tr._ir) == len(tr._sr) == n
    if n:
        assert np.array_equal(tr._f[:n], np.array(tr._fr, dtype=float), equal_nan=True)
        assert tr._i[:n].tolist() == tr._ir and tr._stationary[:n].tolist() == tr._sr
    assert sorted(tr._rows.values()) == list(range(n))
    assert set(tr._adsb) <= set(tr._rows)  # the ADS-B filter's state lives and dies with its row
    for (radar, tid), row in tr._rows.items():
        assert bool(tr._radar[row]) == radar and int(tr._ids[row]) == tid


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bursts(), st.sampled_from([3, 5, 1000]), st.booleans(), st.sampled_from([1.0, 0.2]))
def test_update_many_is_update_in_turn(plan: list, max_tracks: int, with_own: bool, gain: float) -> None:
    cfg = TrackingConfig(max_tracks=max_tracks, adsb_position_gain=gain)
    one, many = Tracker(cfg), Tracker(cfg)
    for tr in (one, many):
        tr.set_popup_volume(500.0, 100.0, sphere=False)
    own = OWN if with_own else None
    for now, reps, predict in plan:
        expected = [one.update(r, now, own) for r in reps]
        assert many.update_many(reps, now, own) == expected
        if predict:
            assert _state(one, now) == _state(many, now)
        _check_storage(many)
    end = plan[-1][0]
    assert _state(one, end) == _state(many, end)


def test_update_many_accepts_any_iterable_and_an_empty_burst() -> None:
    tr = Tracker(TrackingConfig())
    assert tr.update_many([], 0.0) == []
    reps = (TrafficReport(t_s=0.0, source="adsb", track_id=k, north_m=100.0 * k, east_m=0.0, alt_m=100.0,
                          v_north_mps=10.0) for k in range(1, 4))
    assert tr.update_many(reps, 0.0) == [True, True, True] and len(tr) == 3


def test_predict_sees_rows_changed_since_the_last_predict() -> None:
    """The arrays lag the Python rows until predict syncs them: predict must never see stale rows."""
    tr = Tracker(TrackingConfig())
    rep = TrafficReport(t_s=0.0, source="adsb", track_id=1, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=10.0)
    tr.update(rep, 0.0)
    assert tr.predict(0.0).pos_ned[0].tolist() == [0.0, 0.0, -100.0]
    tr.update(dataclasses.replace(rep, t_s=1.0, north_m=10.0), 1.0)
    ts = tr.predict(2.0)
    assert ts.pos_ned[0].tolist() == [20.0, 0.0, -100.0] and ts.age_s[0] == 1.0
