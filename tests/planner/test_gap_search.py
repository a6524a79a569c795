"""The gap search (companion/planner/gap_search.py) and the optimal planner's use of it.

Pure pieces first (blocked cells against hand-computed geometry, the lattice path through a
gap, line-of-sight shortening), then the planner: a staggered pair of walls whose gaps lie
beyond the fixed candidate family's largest offset (4.5 RS) is threaded only with the gap
search, in one decision and in the closed loop with true separation >= RS.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.config import CompanionConfig
from companion.planner.gap_search import Lattice, TrackField, blocked_cells, forward_costs, path_ends, shorten, trace_rows
from companion.planner.optimal import OptimalPlanner
from companion.sim.fastsim import run_scenario
from sim_vehicle.scenario import scenario_from_dict
from geometries import base, obstacle
from helpers import north_route, own, tracks


def _lattice(n_cols: int = 20, half_width_m: float = 500.0, layers=(0.0,)) -> Lattice:
    return Lattice.build(s0_m=0.0, y0_m=0.0, h0_m=0.0, layers_h_m=layers, s_end_m=50.0 * n_cols, ds_m=50.0, dy_m=25.0,
                         half_width_m=half_width_m, climb_gradient=0.2, descent_gradient=0.16)


def _field(s, y, h=None, vs=None, vy=None, r=150.0) -> TrackField:
    s = np.asarray(s, float)
    n = s.size
    z = np.zeros(n)
    return TrackField(s_m=s, y_m=np.asarray(y, float), h_m=z if h is None else np.asarray(h, float),
                      vs_mps=z if vs is None else np.asarray(vs, float), vy_mps=z if vy is None else np.asarray(vy, float),
                      vh_mps=z, rh_m=np.full(n, r), rv_m=np.full(n, r), sphere=True)


def _blocked(lat, fld, inflate=0.0, extra=0.0, buffer_m=0.0):
    n = fld.s_m.size
    return blocked_cells(lat, fld, s0_m=0.0, speed_mps=20.0, inflate_m=np.full((1, n), inflate),
                         extra_m=np.full((1, lat.s_m.size), extra), buffer_m=buffer_m)[0]


def test_a_stationary_obstacle_blocks_exactly_the_cells_inside_its_inflated_sphere() -> None:
    lat = _lattice()
    fld = _field([500.0], [0.0], h=[30.0])
    got = _blocked(lat, fld, inflate=20.0, buffer_m=10.0)[0]  # layer 0, (C, R)
    S, Y = np.meshgrid(lat.s_m, lat.y_m, indexing="ij")
    # the spheroid test at the layer's height (0), radius 150 + 20 + 10 horizontally and
    # 150 + 20 + 5 (the vertical buffer) vertically
    rh, rv = 180.0, 175.0
    want = (np.hypot(S - 500.0, Y) / rh) ** 2 + (30.0 / rv) ** 2 < 1.0
    # cells within a millimetre of the surface may go either way (the half-chord is rounded to rows)
    edge = np.abs(np.hypot(S - 500.0, Y) - rh * np.sqrt(1 - (30.0 / rv) ** 2)) < 1e-3
    assert np.array_equal(got[~edge], want[~edge])
    assert got.sum() > 20


def test_a_moving_track_blocks_where_it_will_be_when_the_ownship_gets_there() -> None:
    # crossing the route from the right at 20 m/s, on the route at s = 1000 at t = 50 s, when
    # the ownship (20 m/s) would be there too
    lat = _lattice(n_cols=40, half_width_m=1500.0)
    fld = _field([1000.0], [1000.0], vy=[-20.0], r=150.0)
    got = _blocked(lat, fld)[0]
    col = int(np.argmin(np.abs(lat.s_m - 1000.0)))
    row0 = int(np.argmin(np.abs(lat.y_m)))
    assert got[col, row0], "the meeting point is blocked"
    # where the track is now (y = 1000) is free at that column: it will have left
    assert not got[col, int(np.argmin(np.abs(lat.y_m - 1000.0)))]
    # and near the start the route is free: the track is still far away then
    assert not got[: int(np.argmin(np.abs(lat.s_m - 400.0))), row0].any()


def test_the_lattice_path_goes_through_the_gap_and_a_closed_wall_has_none() -> None:
    lat = _lattice(n_cols=30, half_width_m=600.0)
    C, R = lat.s_m.size, lat.y_m.size
    free = np.ones((2, C, R), bool)
    wall_col = 15
    free[:, wall_col, :] = False
    gap_rows = np.flatnonzero(np.abs(lat.y_m - 300.0) <= 25.0)
    free[0, wall_col, gap_rows] = True  # grid 0 has a gap at y = 300; grid 1 is closed
    cost, back = forward_costs(free, lat, y0_m=0.0, max_step=2)
    assert np.isfinite(cost[0, -1]).any() and not np.isfinite(cost[1, -1]).any()
    end = int(np.argmin(cost[0, -1] + np.abs(lat.y_m)))
    rows = trace_rows(back[0], C - 1, end, max_step=2)
    assert rows[wall_col] in gap_rows
    assert np.all(np.abs(np.diff(rows)) <= 2), "at most two rows per column"
    assert free[0, np.arange(C), rows].all(), "every cell on the path is free"
    assert lat.y_m[rows[-1]] == 0.0, "back on the route at the end"
    kept = shorten(free[0], lat, rows, y0_m=0.0)
    assert kept[-1] == C - 1 and len(kept) < 8


def test_line_of_sight_keeps_only_the_last_column_in_open_space() -> None:
    lat = _lattice(n_cols=25)
    free = np.ones((lat.s_m.size, lat.y_m.size), bool)
    rows = np.full(lat.s_m.size, int(np.argmin(np.abs(lat.y_m))), np.int64)
    assert shorten(free, lat, rows, y0_m=0.0) == [lat.s_m.size - 1]


def test_a_path_ends_on_the_route_at_its_end_and_flies_past_it_only_when_that_is_walled_off() -> None:
    lat = _lattice(n_cols=30, half_width_m=600.0)  # columns 50 .. 1500 m
    C, R = lat.s_m.size, lat.y_m.size
    r0 = int(np.argmin(np.abs(lat.y_m)))
    c_end = int(np.argmin(np.abs(lat.s_m - 1000.0)))
    free = np.ones((2, C, R), bool)
    free[1, c_end, r0 - 4:r0 + 5] = False  # grid 1: the route's end (1000 m) is blocked
    kw = dict(route_length_m=1000.0, rejoin_per_m=0.5, late_penalty_m=150.0, tan_max=1.0)
    cost, _ = forward_costs(free, lat, y0_m=300.0, max_step=2)
    # a grid that reaches the end ends there, and then nothing flies past it
    assert path_ends(cost, lat, **kw) == [(0, c_end, r0)]
    free[0] = free[1]
    cost, _ = forward_costs(free, lat, y0_m=300.0, max_step=2)
    ends = path_ends(cost, lat, **kw)
    assert [e[:2] for e in ends] == [(0, C - 1), (1, C - 1)], "walled off: past the end, to come back"
    # with the route's end beyond the lattice: the cheapest last cell, which is back on the route
    ends = path_ends(cost, lat, **{**kw, "route_length_m": 5000.0})
    assert ends == [(0, C - 1, r0), (1, C - 1, r0)]


# A staggered pair of walls across the route (obstacles every 100 m at 100 m, the route's
# altitude) at north 1500 and 3000: the first has its gap at east +950 m, the second at -950 m.
# The fixed family's largest offset is 4.5 RS = 675 m and the ceiling (180 m) forbids climbing
# over: only a path that weaves right, then left, then back threads it.
def _staggered() -> list[tuple[float, float, float]]:
    obs = []
    for north, gap in ((1500.0, 950.0), (3000.0, -950.0)):
        for e in np.arange(-2000.0, 2001.0, 100.0):
            if abs(e - gap) > 250.0:
                obs.append((north, float(e), 100.0))
    return obs


def _cfg(gap_m: float = 1500.0) -> CompanionConfig:
    cfg = CompanionConfig()
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, min_alt_m=30.0, max_alt_m=180.0),
                               planner=dataclasses.replace(cfg.planner, gap_search_half_width_m=gap_m))


@pytest.mark.parametrize("gap_m, clear", [(1500.0, True), (0.0, False)])
def test_only_the_gap_search_finds_a_clear_plan_through_staggered_walls(gap_m: float, clear: bool) -> None:
    planner = OptimalPlanner(_cfg(gap_m))
    d = planner.decide(now=0.0, own=own(north=700.0), tracks=tracks(_staggered()), route=north_route(4500.0))
    assert d.action == "avoid"
    assert d.plan.feasible is clear
    if clear:
        assert planner.counters["gap_searches"] == 1
        assert d.plan.predicted_min_separation_m >= 150.0 + 30.0
        assert max(w.east_m for w in d.plan.waypoints) > 700.0, "through the first wall's gap"


def test_closed_loop_through_staggered_walls_keeps_separation_and_completes() -> None:
    traffic = [obstacle(i, n, e, a) for i, (n, e, a) in enumerate(_staggered())]
    sc = dict(base("staggered_walls", traffic, length_m=4500.0, duration_s=600.0))
    res = run_scenario(scenario_from_dict(sc), _cfg(), "optimal", record_truth=True)
    s = res.summary
    assert s["completed"]
    assert s["min_distance_m"] >= 150.0, s["min_distance_m"]
    east = np.array([r["own"]["east_m"] for r in res.truth_rows])
    assert east.max() > 800.0 and east.min() < -800.0, "it flew through both gaps"

