"""Event counting and the encounter/Table 1 reductions on hand-made outcomes."""

from __future__ import annotations

import pytest

from companion.sim.eval.metrics import breakdown_density, encounter_metrics, table1_row, target_verdicts
from companion.sim.eval.runner import event_counts


def test_flicker_counts_alerts_raised_again_after_a_clear_and_reversals_count_sense_changes():
    ev = [
        {"type": "threat"}, {"type": "manoeuvre", "manoeuvre": "left"}, {"type": "upload"},
        {"type": "clear"}, {"type": "threat"}, {"type": "manoeuvre", "manoeuvre": "right"},
        {"type": "manoeuvre", "manoeuvre": "up"}, {"type": "manoeuvre", "manoeuvre": "right"},
        {"type": "manoeuvre", "manoeuvre": "down"}, {"type": "clear"}, {"type": "restore"},
    ]
    assert event_counts(ev) == {"manoeuvres": 5, "alerts": 2, "flicker": 1, "reversals": 2, "uploads": 1, "restores": 1}
    assert event_counts([{"type": "manoeuvre", "manoeuvre": "faster"}, {"type": "manoeuvre", "manoeuvre": "slower"}]) == \
        {"manoeuvres": 2, "alerts": 0, "flicker": 0, "reversals": 0, "uploads": 0, "restores": 0}


def _run(**kw):
    base = {"nmac": False, "los": False, "manoeuvres": 0, "flicker": 0, "reversals": 0, "uploads": 0, "restores": 0,
            "path_length_m": 1000.0,
            "nominal_path_length_m": 1000.0, "max_dev_m": 0.0, "completed": True, "success": True}
    base.update(kw)
    return base


def test_encounter_metrics_pair_each_equipped_run_with_its_unequipped_run():
    recs = []
    # 10 unequipped NMACs, one of which the equipped vehicle still has; 20 clear encounters,
    # 2 with a manoeuvre (nuisances); 70 quiet ones.
    for i in range(10):
        recs.append({"runs": {"none": _run(nmac=True, los=True),
                              "optimal": _run(nmac=(i == 0), los=(i == 0), manoeuvres=1, path_length_m=1100.0)}})
    for i in range(20):
        recs.append({"runs": {"none": _run(), "optimal": _run(manoeuvres=int(i < 2), flicker=int(i < 1))}})
    for _ in range(70):
        recs.append({"runs": {"none": _run(), "optimal": _run()}})
    m = encounter_metrics(recs, "optimal")
    assert m["risk_ratio"]["value"] == pytest.approx(0.1) and m["risk_ratio"]["method"] == "bootstrap"
    assert m["los_ratio"]["value"] == pytest.approx(0.1)
    assert m["nuisance_rate"]["value"] == pytest.approx(2 / 90) and m["nuisance_rate"]["n"] == 90
    assert m["flicker_per_encounter"] == pytest.approx(0.01)
    assert m["path_extra_median"] == 0.0 and m["path_extra_median_manoeuvred"] == pytest.approx(0.1)
    # 12 manoeuvred encounters: 11 with one avoidance and one restore, one with three uploads
    assert m["transfers_per_manoeuvred"] == 0.0  # the hand-made runs above carry no transfers
    recs[0]["runs"]["optimal"].update(uploads=3, restores=1)
    for r in recs[1:12]:
        r["runs"]["optimal"].update(uploads=1, restores=1)
    m = encounter_metrics(recs, "optimal")
    assert m["transfers_per_manoeuvred"] == pytest.approx((4 + 11 * 2) / 12) and m["transfers_max"] == 4
    assert m["over_two_transfers"]["k"] == 1 and m["over_two_transfers"]["n"] == 12
    v = target_verdicts(m)
    assert not v["risk_ratio"]["met"] and v["nuisance_rate"]["met"] and v["path_extra_median"]["met"]


def test_the_other_sets_are_judged_by_the_10_percent_nuisance_target():
    m = {"risk_ratio": {"value": 0.0, "hi": 0.03}, "los_ratio": {"value": 0.0, "hi": 0.01},
         "nuisance_rate": {"value": 0.08, "hi": 0.12}, "path_extra_median": 0.0}
    straight = target_verdicts(m)
    assert straight["nuisance_rate"]["target"] == 0.05 and not straight["nuisance_rate"]["met"]
    for variant in ("manoeuvring", "degraded"):
        v = target_verdicts(m, variant)
        assert v["nuisance_rate"]["target"] == 0.10
        assert v["nuisance_rate"]["met"] and not v["nuisance_rate"]["demonstrated"]
        assert v["risk_ratio"]["target"] == straight["risk_ratio"]["target"]  # the rest is the same


def test_table1_row_and_the_density_where_success_drops():
    def recs(n, ok):
        return [{"runs": {"optimal": _run(success=i < ok, path_length_m=1200.0)}} for i in range(n)]

    rows = {(10, 0): {"optimal": table1_row(recs(20, 20), "optimal")},
            (20, 0): {"optimal": table1_row(recs(20, 19), "optimal")},
            (40, 0): {"optimal": table1_row(recs(20, 15), "optimal")},
            (10, 2): {"optimal": table1_row(recs(20, 10), "optimal")}}
    assert rows[(20, 0)]["optimal"]["success"]["value"] == pytest.approx(0.95)
    assert rows[(10, 0)]["optimal"]["path_extra_mean"] == pytest.approx(0.2)
    d = breakdown_density(rows, "optimal")
    assert d["stationary"] == {"holds_to_total": 20, "first_below": [40, 0], "rows": 3}
    assert d["mixed"]["holds_to_total"] == 0 and d["mixed"]["first_below"] == [10, 2]
