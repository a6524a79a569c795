"""The static path oracle (companion/sim/eval/oracle.py): its feasible answers are proofs (a
polyline clear of every sphere by RS, inside the band, within the climb limits), it finds gaps
and climbs over walls when they exist, and says infeasible when the field is closed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.sim.eval.arena import arena_scenario, load_arena
from companion.sim.eval.metrics import oracle_row
from companion.sim.eval.oracle import arena_oracle, segment_clearance_m, static_oracle

RS = 150.0
START = np.array([0.0, 0.0, 100.0])
GOAL = np.array([5000.0, 0.0, 100.0])
CLIMB, DESCENT = 5.0 / 20.0, 4.0 / 20.0


def _oracle(obs, *, max_alt_m: float = 200.0, margin_m: float | None = None, start=START, goal=GOAL):
    return static_oracle(np.asarray(obs, dtype=float).reshape(-1, 3), start, goal, rs_m=RS, min_alt_m=30.0,
                         max_alt_m=max_alt_m, climb_gradient=CLIMB, descent_gradient=DESCENT, margin_m=margin_m)


def _assert_proof(res, obs, max_alt_m: float = 200.0) -> None:
    """What feasible promises, checked independently of the oracle's own check."""
    wp = res.waypoints
    assert res.feasible and len(wp) >= 2
    assert np.allclose(wp[0], START) and np.allclose(wp[-1], GOAL)
    assert (wp[:, 2] >= 30.0 - 1e-9).all() and (wp[:, 2] <= max_alt_m + 1e-9).all()
    obs = np.asarray(obs, dtype=float).reshape(-1, 3)
    for a, b in zip(wp, wp[1:]):
        assert segment_clearance_m(a, b, obs) >= RS - 1e-9
        h = math.hypot(*(b[:2] - a[:2]))
        assert b[2] - a[2] <= CLIMB * h + 1e-6 and a[2] - b[2] <= DESCENT * h + 1e-6
    assert res.path_length_m == pytest.approx(float(np.sum(np.linalg.norm(np.diff(wp, axis=0), axis=1))))


def _wall(north_m: float, east_from: float, east_to: float, alt_m: float = 100.0, step_m: float = 100.0):
    return [[north_m, e, alt_m] for e in np.arange(east_from, east_to + 1e-9, step_m)]


def test_segment_clearance_reference_values() -> None:
    a, b = np.array([0.0, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    assert segment_clearance_m(a, b, [[5.0, 3.0, 4.0]]) == pytest.approx(5.0)  # perpendicular foot inside
    assert segment_clearance_m(a, b, [[-3.0, 4.0, 0.0]]) == pytest.approx(5.0)  # nearest point is the end a
    assert segment_clearance_m(a, a, [[3.0, 4.0, 0.0]]) == pytest.approx(5.0)  # a degenerate segment
    assert segment_clearance_m(a, b, np.zeros((0, 3))) == math.inf


def test_empty_field_is_the_straight_line() -> None:
    res = _oracle([])
    _assert_proof(res, np.zeros((0, 3)))
    assert res.path_length_m == pytest.approx(5000.0)
    assert len(res.waypoints) == 2


def test_a_closed_wall_is_infeasible_and_a_gap_in_it_is_found() -> None:
    # A wall across the whole lattice (margin 100 m: no way round its ends) at 100 m altitude; the
    # band's ceiling (200 m) is too low to pass over it (it would need 250 m).
    closed = _wall(2500.0, -2000.0, 2000.0)
    assert not _oracle(closed, margin_m=100.0).feasible
    # A gap between sphere centres 360 m apart (180 m either side of the middle): passable.
    gap = _wall(2500.0, -2000.0, -180.0) + _wall(2500.0, 180.0, 2000.0)
    res = _oracle(gap, margin_m=100.0)
    _assert_proof(res, gap)
    crossing = res.waypoints[np.argmin(np.abs(res.waypoints[:, 0] - 2500.0))]
    assert abs(crossing[1]) < 40.0  # through the gap, not round the end (which the margin forbids)
    # 290 m between centres is passable in 3-D: 60 m below the centres (alt 40 m, inside the
    # band), the middle of the gap is hypot(145, 60) = 157 m from both.
    narrow = _wall(2500.0, -2000.0, -145.0) + _wall(2500.0, 145.0, 2000.0)
    res = _oracle(narrow, margin_m=100.0)
    _assert_proof(res, narrow)
    assert res.waypoints[:, 2].min() <= 100.0 - math.sqrt(RS**2 - 145.0**2) + 1e-6
    # 200 m between centres is not, anywhere in the band: hypot(100, 70) = 122 m at the floor.
    closed_gap = _wall(2500.0, -2000.0, -100.0) + _wall(2500.0, 100.0, 2000.0)
    assert not _oracle(closed_gap, margin_m=100.0).feasible


def test_it_climbs_over_a_wall_when_the_band_allows() -> None:
    closed = _wall(2500.0, -2000.0, 2000.0)
    res = _oracle(closed, max_alt_m=400.0, margin_m=100.0)
    _assert_proof(res, closed, max_alt_m=400.0)
    assert res.waypoints[:, 2].max() >= 250.0 - 1e-6  # 150 m above the wall's centres


def test_around_the_end_of_a_wall_with_the_default_margin() -> None:
    wall = _wall(2500.0, -1000.0, 1000.0)
    res = _oracle(wall)
    _assert_proof(res, wall)
    assert res.waypoints[:, 1].__abs__().max() >= 1000.0 + RS - 1e-6
    # Round one end: the path crosses north 2500 at least sqrt(RS^2 - 100^2) east of the last
    # centre (100 m above it at the ceiling is the most vertical offset the band allows), so
    # nothing can be shorter than twice the hypotenuse to there; the level way round (1150 m
    # out) is about 5 % longer than that bound, and the oracle must not do worse than 5 % over it.
    bound = 2.0 * math.hypot(2500.0, 1000.0 + math.sqrt(RS**2 - 100.0**2))
    level = 2.0 * math.hypot(2500.0, 1000.0 + RS)
    assert bound - 1e-6 <= res.path_length_m <= 1.05 * level


@pytest.mark.parametrize("seed", range(6))
def test_random_fields_feasible_answers_are_proofs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 200))
    obs = np.column_stack([rng.uniform(300.0, 4700.0, n), rng.uniform(-1000.0, 1000.0, n),
                           rng.uniform(50.0, 150.0, n)])
    res = _oracle(obs)
    if res.feasible:
        _assert_proof(res, obs)
        assert res.path_length_m >= 5000.0 - 1e-6
    else:
        assert res.path_length_m is None and len(res.waypoints) == 0


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="start: closer than rs_m"):
        _oracle([[10.0, 0.0, 100.0]])
    with pytest.raises(ValueError, match="goal: altitude 300.0 m is outside"):
        _oracle([], goal=np.array([5000.0, 0.0, 300.0]))
    with pytest.raises(ValueError, match="rs_m: must be a finite number > 0"):
        static_oracle(np.zeros((0, 3)), START, GOAL, rs_m=0.0, min_alt_m=30.0, max_alt_m=200.0,
                      climb_gradient=CLIMB, descent_gradient=DESCENT)


def test_table1_arena_oracle_and_row_figures() -> None:
    arena = load_arena()
    sc = arena_scenario(arena, 60, 0, 0, 1)
    obs = np.array([[t.position.north_m, t.position.east_m, t.position.alt_m] for t in sc.traffic])
    o = arena_oracle(arena, obs)
    assert o["feasible"] and o["legs"] == 1 and 5000.0 <= o["path_length_m"] <= 6000.0
    records = [
        {"oracle": o, "runs": {"optimal": {"success": True, "path_length_m": 1.1 * o["path_length_m"]}}},
        {"oracle": {**o, "feasible": False, "path_length_m": None}, "runs": {"optimal": {"success": False}}},
        {"oracle": o, "runs": {"optimal": {"success": False, "path_length_m": 9000.0}}},
    ]
    row = oracle_row(records, "optimal")
    assert row is not None
    assert row["arenas"] == 3 and row["feasible"] == 2
    assert row["success_among_feasible"]["k"] == 1 and row["success_among_feasible"]["n"] == 2
    assert row["path_ratio_median"] == pytest.approx(1.1)
    assert oracle_row([{**records[0], "oracle": None}], "optimal") is None  # a record without an oracle (an older results file)
