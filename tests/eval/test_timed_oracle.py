"""The path oracle with moving traffic (companion/sim/eval/timed_oracle.py): its closed-form
pieces against brute force, its feasible answers as proofs checked independently (the path
sampled densely in time against every obstacle and mover), a crossing mover avoided, a wait
flown as a loiter where nothing else gets through, and the arena glue for the mixed rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.sim.eval.arena import arena_scenario, load_arena
from companion.sim.eval.oracle import arena_oracle, static_oracle
from companion.sim.eval.timed_oracle import (
    departure_blocks,
    loiter_clearance_m,
    timed_oracle,
    timed_segment_clearance_m,
)

RS = 150.0
V = 20.0
CLIMB, DESCENT = 5.0 / V, 4.0 / V
TURN_R = 58.0
NONE = np.zeros((0, 3))


def _oracle(obs, m0, vm, start, goal, *, min_alt_m=30.0, max_alt_m=200.0, t_max_s=500.0, turn_radius_m=TURN_R,
            **kw):
    return timed_oracle(np.asarray(obs, float).reshape(-1, 3), np.asarray(m0, float).reshape(-1, 3),
                        np.asarray(vm, float).reshape(-1, 3), start, goal, rs_m=RS, min_alt_m=min_alt_m,
                        max_alt_m=max_alt_m, climb_gradient=CLIMB, descent_gradient=DESCENT, speed_mps=V,
                        min_speed_mps=14.0, turn_radius_m=turn_radius_m, t_max_s=t_max_s, **kw)


def _sampled_separation(res, obs, m0, vm, dt_s: float = 0.05) -> float:
    """The path flown at its times, sampled every ``dt_s`` (loiters as the node point), against
    every obstacle and mover: the smallest 3-D distance (m). Independent of the oracle's proof."""
    obs = np.asarray(obs, float).reshape(-1, 3)
    m0, vm = np.asarray(m0, float).reshape(-1, 3), np.asarray(vm, float).reshape(-1, 3)
    wp, ts = res.waypoints, res.times_s
    t_all, p_all = [], []
    for i in range(len(wp)):
        t_all.append(np.arange(ts[i, 0], ts[i, 1], dt_s))
        p_all.append(np.repeat(wp[i][None, :], len(t_all[-1]), axis=0))
        if i + 1 < len(wp):
            t = np.arange(ts[i, 1], ts[i + 1, 0] + 1e-9, dt_s)
            f = (t - ts[i, 1]) / (ts[i + 1, 0] - ts[i, 1])
            t_all.append(t)
            p_all.append(wp[i] + f[:, None] * (wp[i + 1] - wp[i]))
    t, p = np.concatenate(t_all), np.vstack(p_all)
    d = math.inf
    if len(obs):
        d = min(d, float(np.min(np.linalg.norm(p[:, None, :] - obs[None, :, :], axis=2))))
    if len(m0):
        mpos = m0[None, :, :] + vm[None, :, :] * t[:, None, None]
        d = min(d, float(np.min(np.linalg.norm(p[:, None, :] - mpos, axis=2))))
    return d


def _assert_flyable(res, start, goal, *, min_alt_m=30.0, max_alt_m=200.0, t_max_s=500.0) -> None:
    wp, ts = res.waypoints, res.times_s
    assert res.feasible and len(wp) >= 2
    assert np.allclose(wp[0], start) and np.allclose(wp[-1], goal)
    assert (wp[:, 2] >= min_alt_m - 1e-9).all() and (wp[:, 2] <= max_alt_m + 1e-9).all()
    assert (ts[:, 1] >= ts[:, 0] - 1e-9).all() and res.time_s == pytest.approx(ts[-1, 0]) and res.time_s <= t_max_s
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    speed = seg / (ts[1:, 0] - ts[:-1, 1])
    assert (speed <= V + 1e-6).all() and (speed >= 14.0 - 1e-6).all()
    for a, b in zip(wp, wp[1:]):
        h = math.hypot(*(b[:2] - a[:2]))
        assert b[2] - a[2] <= CLIMB * h + 1e-6 and a[2] - b[2] <= DESCENT * h + 1e-6
    assert res.loiter_s == pytest.approx(float(np.sum(ts[:, 1] - ts[:, 0])))
    assert res.path_length_m == pytest.approx(float(seg.sum()) + V * res.loiter_s)


def test_timed_clearance_reference_values() -> None:
    # head-on, offset 200 m: they meet at 25 s, 200 m apart
    assert timed_segment_clearance_m([0, 0, 0], [1000, 0, 0], 0.0, 50.0, [[1000, 200, 0]], [[-20, 0, 0]]) \
        == pytest.approx(200.0)
    # the vehicle starting 10 s later: they meet at 30 s (north 400 m), still 200 m apart
    assert timed_segment_clearance_m([0, 0, 0], [1000, 0, 0], 10.0, 60.0, [[1000, 200, 0]], [[-20, 0, 0]]) \
        == pytest.approx(200.0)
    # a mover the vehicle flies away from: the closest is at the segment's start
    assert timed_segment_clearance_m([0, 0, 0], [100, 0, 0], 0.0, 5.0, [[-30, 40, 0]], [[0, 0, 0]]) \
        == pytest.approx(50.0)
    assert loiter_clearance_m([0, 0, 0], 0.0, 100.0, [[-1000, 300, 0]], [[10, 0, 0]]) == pytest.approx(300.0)
    assert loiter_clearance_m([0, 0, 0], 0.0, 10.0, [[-1000, 300, 0]], [[10, 0, 0]]) \
        == pytest.approx(math.hypot(900.0, 300.0))
    assert timed_segment_clearance_m([0, 0, 0], [1, 0, 0], 0.0, 1.0, NONE, NONE) == math.inf


@pytest.mark.parametrize("seed", range(5))
def test_departure_blocks_against_brute_force(seed: int) -> None:
    """Inside the returned interval exactly when the mover comes within R of the edge flown from
    that departure (sampled densely in the edge's own time)."""
    rng = np.random.default_rng(seed)
    r_m = 150.0
    for _ in range(40):
        a = rng.uniform(-300, 300, 3)
        m0 = rng.uniform(-2000, 2000, 3)
        vm = rng.uniform(-40, 40, 3) * (rng.random() > 0.1)  # some at rest
        delta = rng.uniform(-70, 70, 3)
        dur = float(np.linalg.norm(delta)) / V
        lo, hi = departure_blocks(a - m0, -vm, -(delta - vm * dur), r_m)
        s = np.linspace(0.0, 1.0, 401)
        for tau in rng.uniform(-200, 200, 60):
            own = a + s[:, None] * delta
            mov = m0 + vm * (tau + s[:, None] * dur)
            dmin = float(np.min(np.linalg.norm(own - mov, axis=1)))
            if abs(dmin - r_m) < 0.5:  # at the boundary the sampling decides, not the geometry
                continue
            assert (lo < tau < hi) == (dmin < r_m), (tau, lo, hi, dmin)


def test_an_empty_sky_is_the_straight_line_at_cruise() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([3000.0, 0.0, 100.0])
    res = _oracle(NONE, NONE, NONE, start, goal)
    _assert_flyable(res, start, goal)
    assert len(res.waypoints) == 2 and res.path_length_m == pytest.approx(3000.0) and res.time_s == pytest.approx(150.0)
    assert res.loiter_s == 0.0


def test_without_movers_it_agrees_with_the_static_oracle() -> None:
    rng = np.random.default_rng(3)
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([5000.0, 0.0, 100.0])
    obs = np.column_stack([rng.uniform(300, 4700, 60), rng.uniform(-1000, 1000, 60), rng.uniform(50, 150, 60)])
    st = static_oracle(obs, start, goal, rs_m=RS, min_alt_m=30.0, max_alt_m=200.0, climb_gradient=CLIMB,
                       descent_gradient=DESCENT)
    res = _oracle(obs, NONE, NONE, start, goal)
    _assert_flyable(res, start, goal)
    assert st.feasible and _sampled_separation(res, obs, NONE, NONE) >= RS - 1e-6
    # the same lattice; the shortening keeps times (a shortcut flown no slower than 14 m/s), so it
    # can keep a few more corners
    assert st.path_length_m - 1e-6 <= res.path_length_m <= 1.03 * st.path_length_m


def test_a_crossing_mover_on_a_collision_course_is_avoided() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([4000.0, 0.0, 100.0])
    # crosses the route at 2,000 m north at 100 s, exactly when the vehicle flying straight gets there
    m0, vm = np.array([[2000.0, -3000.0, 100.0]]), np.array([[0.0, 30.0, 0.0]])
    assert timed_segment_clearance_m(start, goal, 0.0, 200.0, m0, vm) < 1.0
    res = _oracle(NONE, m0, vm, start, goal)
    _assert_flyable(res, start, goal)
    assert _sampled_separation(res, NONE, m0, vm) >= RS - 1e-6
    assert res.path_length_m > 4000.0 + 1.0  # not the straight line


def test_it_waits_for_a_mover_to_cross_a_corridor_it_cannot_leave() -> None:
    """A corridor one lattice row wide (walls 190 m either side of the route, in a 20 m band),
    and a mover crossing it when the vehicle would be there: within RS of the corridor's middle
    from 42.5 to 57.5 s, while flying straight the vehicle gets there at 50 s and cannot be faster.
    It has to lose time before the corridor (a loiter, or a loop of lattice moves: the turn limit
    rules out a back and forth) and pass behind."""
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([2000.0, 0.0, 100.0])
    walls = [[n, e, 100.0] for n in np.arange(400.0, 1600.0 + 1e-9, 20.0) for e in (-190.0, 190.0)]
    m0, vm = np.array([[1000.0, -1000.0, 100.0]]), np.array([[0.0, 20.0, 0.0]])
    kw = dict(min_alt_m=90.0, max_alt_m=110.0)
    res = _oracle(walls, m0, vm, start, goal, **kw)
    _assert_flyable(res, start, goal, **kw)
    assert _sampled_separation(res, walls, m0, vm) >= RS - 1e-6
    assert res.time_s >= 57.5 + 1000.0 / V - 1e-6  # behind the mover, then the corridor's second half at most at cruise
    for p, (ta, td) in zip(res.waypoints, res.times_s):  # any loiter keeps RS plus the circle's reach
        if td > ta:
            assert float(np.min(np.linalg.norm(np.asarray(walls) - p, axis=1))) >= RS + 2 * TURN_R
            assert loiter_clearance_m(p, ta, td, m0, vm) >= RS + 2 * TURN_R - 1e-6
    # a vehicle that must arrive before the mover can have passed has no way through
    assert not _oracle(walls, m0, vm, start, goal, t_max_s=105.0, **kw).feasible


def test_an_explicit_loiter_where_there_is_no_room_to_fly_loops() -> None:
    """The corridor again, its mouth inside a ring of obstacles 270 m round the start: too tight
    for the lattice's loops (45 degrees a cell), wide enough for an orbit (RS + 2 turn radii,
    266 m). The vehicle circles at the start for one orbit or more, then flies the corridor behind
    the mover."""
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([2100.0, 0.0, 100.0])
    ring = [[270.0 * math.cos(a), 270.0 * math.sin(a), 100.0] for a in np.radians(np.arange(40.0, 321.0, 5.0))]
    walls = ring + [[n, e, 100.0] for n in np.arange(200.0, 1600.0 + 1e-9, 20.0) for e in (-190.0, 190.0)]
    m0, vm = np.array([[1000.0, -1000.0, 100.0]]), np.array([[0.0, 20.0, 0.0]])
    kw = dict(min_alt_m=90.0, max_alt_m=110.0)
    res = _oracle(walls, m0, vm, start, goal, **kw)
    _assert_flyable(res, start, goal, **kw)
    assert _sampled_separation(res, walls, m0, vm) >= RS - 1e-6
    orbit_s = 2.0 * math.pi * TURN_R / V
    assert res.times_s[0, 1] - res.times_s[0, 0] >= orbit_s - 1e-6  # the wait: at the start, at least one orbit
    assert res.path_length_m == pytest.approx(2100.0 + V * res.loiter_s)
    assert res.time_s >= 57.5 + 1100.0 / V - 1e-6
    # without the room to circle (a 10 km turn radius) there is no way through
    assert not _oracle(walls, m0, vm, start, goal, turn_radius_m=10_000.0, **kw).feasible


def test_weighted_search_is_still_a_proof_and_within_its_bound() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([2500.0, 0.0, 100.0])
    obs = [[900.0, e, 100.0] for e in (-200.0, 0.0, 200.0)] + [[1700.0, 150.0, 100.0]]
    m0, vm = np.array([[1250.0, -1875.0, 100.0]]), np.array([[0.0, 30.0, 0.0]])
    kw = dict(min_alt_m=80.0, max_alt_m=120.0)  # a thin band keeps the exact search small
    exact = _oracle(obs, m0, vm, start, goal, **kw)
    quick = _oracle(obs, m0, vm, start, goal, weight=1.5, **kw)
    _assert_flyable(quick, start, goal, **kw)
    assert _sampled_separation(quick, obs, m0, vm) >= RS - 1e-6
    assert exact.feasible and exact.time_s <= quick.time_s + 1.0 and quick.time_s <= 1.5 * exact.time_s
    with pytest.raises(ValueError, match="weight"):
        _oracle(NONE, NONE, NONE, start, goal, weight=0.9)


def test_a_budget_exhausted_is_infeasible_and_says_so() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([4000.0, 0.0, 100.0])
    m0, vm = np.array([[2000.0, -3000.0, 100.0]]), np.array([[0.0, 30.0, 0.0]])
    res = _oracle(NONE, m0, vm, start, goal, max_expansions=10)
    assert not res.feasible and res.exhausted


def test_a_mover_at_the_start_makes_it_infeasible() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([4000.0, 0.0, 100.0])
    res = _oracle(NONE, [[50.0, 0.0, 100.0]], [[0.0, 10.0, 0.0]], start, goal)
    assert not res.feasible and not res.exhausted


def test_bad_arguments_are_named() -> None:
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([4000.0, 0.0, 100.0])
    with pytest.raises(ValueError, match="movers_pos, movers_vel: need the same shape"):
        _oracle(NONE, [[0.0, 0.0, 0.0]], NONE, start, goal)
    with pytest.raises(ValueError, match="movers_pos, movers_vel: non-finite"):
        _oracle(NONE, [[0.0, math.nan, 0.0]], [[0.0, 0.0, 0.0]], start, goal)
    with pytest.raises(ValueError, match="min_speed_mps: must be <= speed_mps"):
        timed_oracle(NONE, NONE, NONE, start, goal, rs_m=RS, min_alt_m=30.0, max_alt_m=200.0, climb_gradient=CLIMB,
                     descent_gradient=DESCENT, speed_mps=20.0, min_speed_mps=25.0, turn_radius_m=TURN_R, t_max_s=500.0)
    with pytest.raises(ValueError, match="t0_s, t_max_s"):
        _oracle(NONE, NONE, NONE, start, goal, t_max_s=-1.0)
    with pytest.raises(ValueError, match="turn_radius_m"):
        _oracle(NONE, NONE, NONE, start, goal, turn_radius_m=-1.0)
    with pytest.raises(ValueError, match="start: closer than rs_m"):
        _oracle([[10.0, 0.0, 100.0]], NONE, NONE, start, goal)


def test_a_mixed_table1_arena_gets_a_timed_oracle_whose_path_is_clear() -> None:
    arena = load_arena()
    sc = arena_scenario(arena, 20, 4, 0, 1)
    st = [t for t in sc.traffic if t.stationary]
    mv = [t for t in sc.traffic if not t.stationary]
    obs = np.array([[t.position.north_m, t.position.east_m, t.position.alt_m] for t in st])
    m0 = np.array([[t.position.north_m, t.position.east_m, t.position.alt_m] for t in mv])
    vm = np.array([[t.velocity.north_mps, t.velocity.east_mps, t.velocity.up_mps] for t in mv])
    o = arena_oracle(arena, obs, movers_pos=m0, movers_vel=vm)
    assert o["feasible"] and o["movers"] == 4 and not o["exhausted"] and o["weight"] == 1.2
    assert 5000.0 <= o["path_length_m"] <= 6000.0 and 250.0 <= o["time_s"] <= arena.time_limit_factor * 250.0


def test_the_turn_limit_leaves_a_stationary_arena_feasible_at_about_the_same_length(tmp_path) -> None:
    from bench.oracle_turns import compare_arena, main, markdown, summarise

    rec = compare_arena(load_arena(), 20, 4)
    assert rec["static_feasible"] and rec["turned_feasible"] and not rec["turned_exhausted"]
    assert 0.99 <= rec["turned_path_m"] / rec["static_path_m"] <= 1.03
    rows = summarise([rec, {**rec, "index": 5, "turned_feasible": False, "turned_path_m": None}])
    assert rows[0]["arenas"] == 2 and rows[0]["static_feasible"] == 2 and rows[0]["turned_feasible"] == 1
    assert "| 20 | 2 | 2 | 1 | 0 |" in markdown(rows, "cmd", 1.0)
    with pytest.raises(SystemExit):
        main(["--rows", "ten", "--out", str(tmp_path)])
