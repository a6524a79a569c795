"""The gap search (companion/planner/gap_search.py) and the optimal planner's use of it.

Pure pieces first (blocked cells against hand-computed geometry, the lattice path through a
gap, line-of-sight shortening), then the planner: a staggered pair of walls whose gaps lie
beyond the fixed candidate family's largest offset (4.5 RS) is threaded only with the gap
search, in one decision and in the closed loop with true separation >= RS. Last the climbing
search (levels): a wall that leaves room only below it followed by one that leaves room only
above it, passed only by a path that changes height on the way.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.config import CompanionConfig
from companion.planner.gap_search import (
    Lattice,
    TrackField,
    blocked_cells,
    build_levels,
    forward_costs,
    forward_costs_levels,
    level_steps,
    path_ends,
    path_ends_levels,
    shorten,
    shorten_levels,
    trace_levels,
    trace_rows,
)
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



# ------------------------------------------------------------------ the climbing search (levels)


def test_levels_are_evenly_spaced_through_the_ownships_height_and_steps_follow_the_gradients() -> None:
    lat, l0 = build_levels(s0_m=0.0, y0_m=0.0, h0_m=3.0, lo_h_m=-60.0, hi_h_m=40.0, dz_m=8.0, s_end_m=1000.0,
                           ds_m=50.0, dy_m=25.0, half_width_m=300.0)
    h = lat.h_m[:, 0]
    assert h[l0] == 3.0 and np.allclose(np.diff(h), 8.0) and h[0] >= -60.0 and h[-1] <= 40.0 and h[0] - 8 < -60.0
    assert np.all(lat.h_m == h[:, None]), "every level a constant height"
    assert level_steps(dz_m=8.0, ds_m=50.0, climb_gradient=0.2, descent_gradient=0.16) == (1, 1)
    assert level_steps(dz_m=5.0, ds_m=50.0, climb_gradient=0.2, descent_gradient=0.05) == (2, 0)
    # the ownship outside the band: its own height is still a level, the band's on one side
    lat2, l2 = build_levels(s0_m=0.0, y0_m=0.0, h0_m=-70.0, lo_h_m=-60.0, hi_h_m=40.0, dz_m=8.0, s_end_m=1000.0,
                            ds_m=50.0, dy_m=25.0, half_width_m=300.0)
    assert l2 == 0 and lat2.h_m[0, 0] == -70.0 and lat2.h_m[-1, 0] <= 40.0


def test_the_climbing_search_goes_under_one_wall_and_over_the_next_which_no_single_height_passes() -> None:
    lat, l0 = build_levels(s0_m=0.0, y0_m=0.0, h0_m=0.0, lo_h_m=-80.0, hi_h_m=80.0, dz_m=8.0, s_end_m=1500.0,
                           ds_m=50.0, dy_m=25.0, half_width_m=300.0)
    L, C = lat.h_m.shape
    R = lat.y_m.size
    h = lat.h_m[:, 0]
    free = np.ones((1, L, C, R), bool)
    free[0, h > -30.0, 10, :] = False  # wall 1: room only below -30 m
    free[0, h < 30.0, 20, :] = False  # wall 2, 500 m on: room only above +30 m
    cost, back_r, back_l = forward_costs_levels(free, lat, y0_m=0.0, level0=l0, max_step=3, up=1, down=1, alt_weight=1.0)
    ends = path_ends_levels(cost, lat, route_length_m=5000.0, rejoin_per_m=0.5, late_penalty_m=150.0, tan_max=1.0,
                            alt_weight=1.0)
    assert len(ends) == 1
    _, l_end, c_end, r_end = ends[0]
    assert c_end == C - 1 and h[l_end] == 0.0 and lat.y_m[r_end] == 0.0, "back at the route's height and row"
    levels, rows = trace_levels(back_r[0], back_l[0], c_end, l_end, r_end)
    assert h[levels[10]] <= -30.0 and h[levels[20]] >= 30.0
    assert np.all(np.abs(np.diff(np.concatenate(([l0], levels)))) <= 1), "one level (8 m) per 50 m column at most"
    assert free[0][levels, np.arange(C), rows].all(), "every cell on the path is free"
    assert np.all(lat.y_m[rows] == 0.0), "no sidestep where height alone does it"
    kept = shorten_levels(free[0], lat, levels, rows, y0_m=0.0, level0=l0)
    assert kept[-1] == C - 1 and 3 <= len(kept) < 10
    ks = np.concatenate(([l0], levels[kept]))
    cs = np.concatenate(([-1], kept))
    assert np.all(np.abs(np.diff(ks)) <= np.diff(cs)), "every shortened segment within the gradients"
    # any one height alone (each level as its own flat grid) is walled off
    flat_cost, _ = forward_costs(free[0], lat, y0_m=0.0, max_step=3)
    assert not np.isfinite(flat_cost[:, -1]).any()


# Two walls across the route (obstacles every 100 m, 4 km wide, RS 150 m, plans 30 m clear of
# it): the first high (at 240 m: room below 60 m), the second low (at -40 m: room above 140 m);
# the route at 100 m, 140 m from both, floor 30 m, ceiling 300 m. No fixed candidate, no layer of the layered search and no
# sidestep passes both: only a path that descends under the first and climbs over the second.
def _under_then_over(first_n: float = 1400.0, second_n: float = 2100.0) -> list[tuple[float, float, float]]:
    return ([(first_n, float(e), 240.0) for e in np.arange(-2000.0, 2001.0, 100.0)]
            + [(second_n, float(e), -40.0) for e in np.arange(-2000.0, 2001.0, 100.0)])


def _climb_cfg(climb: bool = True) -> CompanionConfig:
    cfg = _cfg()
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, max_alt_m=300.0),
                               planner=dataclasses.replace(cfg.planner, gap_search_climb=climb))


@pytest.mark.parametrize("climb", [True, False])
def test_only_the_climbing_search_finds_a_clear_plan_under_one_wall_and_over_the_next(climb: bool) -> None:
    planner = OptimalPlanner(_climb_cfg(climb))
    d = planner.decide(now=0.0, own=own(north=1000.0), tracks=tracks(_under_then_over()), route=north_route(4000.0))
    assert d.action == "avoid"
    assert d.plan.feasible is climb
    assert planner.counters["climb_searches"] == (1 if climb else 0)
    if climb:
        assert d.plan.predicted_min_separation_m >= 150.0 + 30.0
        alts = [w.alt_m for w in d.plan.waypoints]
        assert min(alts) <= 60.0 and max(alts) >= 140.0, alts


@pytest.mark.slow
def test_closed_loop_under_one_wall_and_over_the_next_keeps_separation_and_completes() -> None:
    traffic = [obstacle(i, n, e, a) for i, (n, e, a) in enumerate(_under_then_over(1500.0, 2600.0))]
    sc = dict(base("under_then_over", traffic, length_m=4000.0, duration_s=600.0))
    res = run_scenario(scenario_from_dict(sc), _climb_cfg(), "optimal", record_truth=True)
    s = res.summary
    assert s["completed"]
    assert s["min_distance_m"] >= 150.0, s["min_distance_m"]
    north = np.array([r["own"]["north_m"] for r in res.truth_rows])
    alt = np.array([r["own"]["alt_m"] for r in res.truth_rows])
    assert alt[np.abs(north - 1500.0) < 20.0].max() < 70.0 and alt[np.abs(north - 2600.0) < 20.0].min() > 130.0
