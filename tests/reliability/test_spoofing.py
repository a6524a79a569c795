"""ADS-B spoofing defence in the tracker: teleports, one address in two places, velocity that
disagrees with the positions, pop-ups inside the safety volume. Suspect tracks stay in the
picture (they are avoided) and each raises one SuspectEvent with its reason."""

from __future__ import annotations

import numpy as np

from companion.config import TrackingConfig
from companion.core.model import OwnState, TrafficReport
from companion.core.tracking import TWIN_BIT, Tracker, base_track_id, is_shadow_id

CFG = TrackingConfig()
ICAO = 0xA1B2C3


def adsb(t: float, n: float, e: float = 0.0, alt: float = 100.0, vn: float = -40.0, ve: float = 0.0,
         icao: int = ICAO) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=icao, north_m=n, east_m=e, alt_m=alt,
                         v_north_mps=vn, v_east_mps=ve, v_up_mps=0.0)


def own_at(t: float) -> OwnState:
    return OwnState(t_s=t, north_m=20.0 * t, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)


def reasons(tr: Tracker) -> list[tuple[int, str]]:
    return [(ev.row_id, ev.reason) for ev in tr.drain_suspect_events()]


def test_teleport_keeps_both_positions_as_tracks_and_flags_the_new_one() -> None:
    tr = Tracker(CFG)
    assert tr.update(adsb(0.0, n=5000.0), now=0.0)
    assert tr.update(adsb(1.0, n=4960.0), now=1.0)
    # The address is suddenly 3 km east, right where it would hurt.
    assert not tr.update(adsb(2.0, n=600.0, e=40.0), now=2.0)
    ts = tr.predict(2.0)
    assert len(ts) == 2
    shadow = ts.index_of(ICAO | TWIN_BIT)
    assert shadow is not None and ts.suspect[shadow] and is_shadow_id(int(ts.ids[shadow]))
    assert base_track_id(int(ts.ids[shadow])) == ICAO
    np.testing.assert_allclose(ts.pos_ned[shadow], [600.0, 40.0, -100.0])
    assert not ts.suspect[ts.index_of(ICAO)]  # the old track carries on, dead-reckoned
    assert reasons(tr) == [(ICAO | TWIN_BIT, "teleport")]
    assert tr.counters["shadow_tracks"] == 1 and tr.counters["suspect_teleport"] == 1


def test_teleport_that_persists_becomes_the_track_and_the_shadow_merges_away() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=5000.0), now=0.0)
    tr.update(adsb(1.0, n=4960.0), now=1.0)
    for k in range(3):
        tr.update(adsb(2.0 + k, n=600.0 - 40 * k, e=40.0), now=2.0 + k)
    ts = tr.predict(4.0)
    assert len(ts) == 1 and int(ts.ids[0]) == ICAO and ts.suspect[0]
    np.testing.assert_allclose(ts.pos_ned[0, :2], [520.0, 40.0])
    assert [r for _, r in reasons(tr)] == ["teleport", "teleport"]  # shadow, then the track itself


def test_one_address_in_two_places_is_a_duplicate_and_both_are_kept() -> None:
    """Two transmitters with the same ICAO (a spoofer copying a real aircraft): whichever was
    heard first, both positions stay tracks, so the real one is never lost."""
    tr = Tracker(CFG)
    for k in range(8):
        t = 0.5 * k
        if k % 2 == 0:
            tr.update(adsb(t, n=8000.0 - 40.0 * t, e=-3000.0), now=t)  # far away, heard first
        else:
            tr.update(adsb(t, n=900.0 - 40.0 * t, e=20.0), now=t)  # head-on, close
    ts = tr.predict(3.5)
    assert len(ts) == 2
    near = ts.index_of(ICAO | TWIN_BIT)
    np.testing.assert_allclose(ts.pos_ned[near, :2], [900.0 - 40.0 * 3.5, 20.0], atol=1e-6)
    got = reasons(tr)
    assert got == [(ICAO | TWIN_BIT, "teleport"), (ICAO | TWIN_BIT, "duplicate")]
    assert tr.counters["suspect_duplicate"] == 1


def test_same_time_report_far_away_goes_to_the_shadow() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(1.0, n=5000.0), now=1.0)
    assert not tr.update(adsb(1.0, n=300.0), now=1.0)
    ts = tr.predict(1.0)
    assert len(ts) == 2 and ts.suspect[ts.index_of(ICAO | TWIN_BIT)]


def test_velocity_disagreeing_with_positions_is_flagged_with_its_reason() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=1000.0, vn=-40.0), now=0.0)
    tr.update(adsb(1.0, n=1040.0, vn=-40.0), now=1.0)  # claims south, moves north
    assert reasons(tr) == [(ICAO, "velocity")]


def test_popup_inside_the_safety_volume_is_suspect_once_we_have_been_listening() -> None:
    tr = Tracker(CFG)
    tr.set_popup_volume(150.0, 50.0, sphere=True)
    # Straight after start-up everything is new: a close aircraft then is not "out of nowhere".
    assert tr.update(adsb(0.0, n=100.0, icao=0x111111), now=0.0, own=own_at(0.0))
    assert not tr.predict(0.0).suspect[0]
    t = CFG.drop_after_s + 1.0
    assert tr.update(adsb(t, n=20.0 * t + 80.0, icao=0x222222), now=t, own=own_at(t))
    assert tr.update(adsb(t, n=20.0 * t + 2000.0, icao=0x333333), now=t, own=own_at(t))  # far: normal
    ts = tr.predict(t)
    assert ts.suspect[ts.index_of(0x222222)] and not ts.suspect[ts.index_of(0x333333)]
    assert [(ev.track_id, ev.reason) for ev in tr.drain_suspect_events()] == [(0x222222, "popup")]


def test_radar_popups_are_normal_and_restart_listening_suspends_popup_judgement() -> None:
    tr = Tracker(CFG)
    tr.set_popup_volume(150.0, 50.0, sphere=False)
    tr.update(adsb(0.0, n=9000.0, icao=0x111111), now=0.0, own=own_at(0.0))
    t = 20.0
    radar = TrafficReport(t_s=t, source="radar", track_id=5, north_m=20.0 * t + 50, east_m=0.0, alt_m=100.0)
    assert tr.update(radar, now=t, own=own_at(t))
    tr.restart_listening()  # e.g. the link just came back: every track is new again
    assert tr.update(adsb(t, n=20.0 * t + 60.0, icao=0x444444), now=t, own=own_at(t))
    assert not tr.predict(t).suspect.any()
    assert tr.drain_suspect_events() == []


def test_suspect_event_queue_is_bounded() -> None:
    tr = Tracker(CFG)
    for i in range(2000):
        tr.update(adsb(0.0, n=1000.0, icao=i + 1), now=0.0)
        tr.update(adsb(1.0, n=1040.0, icao=i + 1), now=1.0)  # velocity disagrees
    assert tr.counters["suspect_velocity"] == 2000
    assert len(tr.drain_suspect_events()) <= 256
