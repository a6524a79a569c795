"""The paper's rule table a)-f): each rule picks the paper's manoeuvre for its geometry."""

from __future__ import annotations

import numpy as np

from companion.core.manoeuvre import Limits, Rule, choose_manoeuvre, encounter
from companion.core.model import Manoeuvre

OWN_P = np.array([0.0, 0.0, -100.0])
OWN_V = np.array([20.0, 0.0, 0.0])  # north at 20 m/s, 100 m altitude


def lim(**kw) -> Limits:
    base = dict(radius_m=150.0, vertical_extent_m=150.0, own_alt_m=100.0, min_alt_m=30.0, max_alt_m=400.0,
                min_speed_mps=14.0, max_speed_mps=30.0)
    base.update(kw)
    return Limits(**base)


def decide(pos_neu, vel_neu, stationary=False, **kw):
    p = np.array([pos_neu[0], pos_neu[1], -pos_neu[2]], float)
    v = np.array([vel_neu[0], vel_neu[1], -vel_neu[2]], float)
    return choose_manoeuvre(encounter(OWN_P, OWN_V, p, v, stationary=stationary), lim(**kw))


def test_rule_f_vertical_minimum_changes_altitude_away():
    d = decide((1000, 0, 180), (0, 0, 0), stationary=True, min_alt_m=0.0)  # 80 m above, dead ahead
    assert (d.rule, d.manoeuvre) == (Rule.F, Manoeuvre.DOWN)
    # descending the 70 m needed would break the floor: climb over it instead
    d = decide((1000, 0, 180), (0, 0, 0), stationary=True, min_alt_m=50.0)
    assert (d.rule, d.manoeuvre) == (Rule.F, Manoeuvre.UP)
    d = decide((1000, 0, 30), (0, 0, 0), stationary=True, min_alt_m=0.0)
    assert (d.rule, d.manoeuvre) == (Rule.F, Manoeuvre.UP)


def test_rule_f_blocked_by_floor_and_ceiling_turns_instead():
    d = decide((1000, 10, 180), (0, 0, 0), stationary=True, min_alt_m=90.0, max_alt_m=110.0)
    assert d.rule is Rule.F and d.manoeuvre in (Manoeuvre.LEFT, Manoeuvre.RIGHT)


def test_rule_c_intruder_crossing_our_altitude_climbs_or_descends_opposite():
    # below us, climbing through our level on a head-on course
    d = decide((2000, 0, 40), (-20, 0, 1.5), min_alt_m=-200.0)
    assert (d.rule, d.manoeuvre) == (Rule.C, Manoeuvre.DOWN)
    # with the floor at 30 m there is no room to descend 135 m: the other sense
    d = decide((2000, 0, 40), (-20, 0, 1.5))
    assert (d.rule, d.manoeuvre) == (Rule.C, Manoeuvre.UP)
    d = decide((2000, 0, 160), (-20, 0, -1.5))
    assert (d.rule, d.manoeuvre) == (Rule.C, Manoeuvre.UP)


def test_rule_b_intruder_climbing_not_crossing_reduces_speed():
    # above us and climbing away slowly while converging horizontally: no crossing of our level
    d = decide((1500, 0, 120), (-20, 0, 1.5))
    assert (d.rule, d.manoeuvre) == (Rule.B, Manoeuvre.SLOWER)


def test_rule_b_at_minimum_speed_goes_vertical():
    p = np.array([1500.0, 0.0, -120.0])
    v = np.array([-20.0, 0.0, -1.5])
    d = choose_manoeuvre(encounter(OWN_P, np.array([14.0, 0, 0]), p, v), lim())
    assert d.rule is Rule.B and d.manoeuvre in (Manoeuvre.UP, Manoeuvre.DOWN)


def test_rule_e_head_on_turns_right():
    d = decide((3000, 0, 100), (-40, 0, 0))
    assert (d.rule, d.manoeuvre) == (Rule.E, Manoeuvre.RIGHT)


def test_rule_e_faster_intruder_turns_away_from_its_side():
    d = decide((-1000, 30, 100), (35, 0, 0))  # overtaking us, passes 30 m on our right
    assert (d.rule, d.manoeuvre) == (Rule.E, Manoeuvre.LEFT)


def test_rule_a_crossing_changes_speed_when_that_suffices():
    # crossing from the right, meets us at (1000, 0) at t = 50 s: slowing to 14 m/s misses by
    # 300 m (>= RS), so the paper's speed change
    d = decide((1000, 1000, 100), (0, -20, 0))
    assert (d.rule, d.manoeuvre) == (Rule.A, Manoeuvre.SLOWER)


def test_rule_a_crossing_without_speed_room_changes_direction():
    d = decide((200, 200, 100), (0, -20, 0))  # too close for a speed change to help
    assert d.rule is Rule.A and d.manoeuvre in (Manoeuvre.LEFT, Manoeuvre.RIGHT)
    assert d.manoeuvre is Manoeuvre.RIGHT  # passes behind it: towards where it comes from


def test_rule_d_stationary_obstacle_changes_direction_away_from_it():
    d = decide((1000, 0, 100), (0, 0, 0), stationary=True)
    assert (d.rule, d.manoeuvre) == (Rule.D, Manoeuvre.RIGHT)  # dead ahead: right
    d = decide((1000, 40, 100), (0, 0, 0), stationary=True)
    assert (d.rule, d.manoeuvre) == (Rule.D, Manoeuvre.LEFT)  # just right of track: go left
