"""CI smoke test of the evaluation (the quick mode's floors on a smaller set).

150 seeded encounters (straight intruders, ideal surveillance) flown with ``none`` and
``optimal``, and 20 seeded arenas of the Table 1 rows 20/0 and 10/2 with ``optimal``, on both
cores. It fails when the figures fall past the floors of ``bench.run.FLOORS``: a planner that
stops avoiding cannot land unnoticed. The last test shows the floors catch exactly that.
Budget: about a minute on 2 cores.
"""

from __future__ import annotations

import pytest

from bench import encounters as enc_bench
from bench import table1 as t1_bench
from bench.run import FLOORS, check
from companion.sim.eval.metrics import encounter_metrics

N_ENCOUNTERS = 150
N_ARENAS = 20


@pytest.fixture(scope="module")
def encounter_set():
    return enc_bench.run(N_ENCOUNTERS, variants=("straight",), strategies=("none", "optimal"), workers=2,
                         quiet=True, keep_records=True)


@pytest.fixture(scope="module")
def table1_rows():
    return t1_bench.run([(20, 0), (10, 2)], N_ARENAS, strategies=("optimal",), workers=2, quiet=True)


def test_optimal_cuts_the_nmac_and_loss_of_separation_risk(encounter_set):
    m = encounter_set["variants"]["straight"]["metrics"]["optimal"]
    assert m["nmac_unequipped"]["k"] >= 5, "the encounter set must contain NMACs to measure a risk ratio"
    assert m["risk_ratio"]["value"] < FLOORS["optimal_risk_ratio_max"], m["risk_ratio"]
    assert m["los_ratio"]["value"] < FLOORS["optimal_los_ratio_max"], m["los_ratio"]
    assert m["incomplete_rate"]["value"] <= 0.02, m["incomplete_rate"]


def test_optimal_succeeds_on_the_papers_small_rows(table1_rows):
    for row in table1_rows["rows"]:
        key = f"{row['stationary']}/{row['moving']}"
        assert row["optimal"]["success"]["value"] >= FLOORS["optimal_success_min"][key], (key, row["optimal"])


def test_the_floors_pass_now_and_catch_a_planner_that_does_not_avoid(encounter_set, table1_rows):
    assert check(table1_rows, encounter_set) == []
    recs = encounter_set["variants"]["straight"]["records"]
    broken = {"variants": {"straight": {"metrics": {"optimal": encounter_metrics(
        [{"runs": {"none": r["runs"]["none"], "optimal": r["runs"]["none"]}} for r in recs], "optimal")}}}}
    failures = check(None, broken)
    assert any("risk ratio" in f for f in failures) and any("LoS ratio" in f for f in failures)
