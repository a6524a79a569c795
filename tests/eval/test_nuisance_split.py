"""``bench.nuisance``: a campaign's nuisance manoeuvres classed by what the truth said when the
planner acted (a straight-line pass inside the volume, in the uncertainty band, or clear)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.nuisance import CLASSES, classify_margin, straight_line_margin_m
from companion.config import CompanionConfig, config_from_dict

CFG = CompanionConfig()
OWN_P = np.array([0.0, 0.0, 150.0])
OWN_V = np.array([20.0, 0.0, 0.0])


@pytest.mark.parametrize(("miss_m", "want_margin", "cls"), [(0.0, -150.0, CLASSES[0]), (160.0, 10.0, CLASSES[1]),
                                                            (300.0, 150.0, CLASSES[2])])
def test_a_head_on_pass_is_classed_by_its_miss_distance(miss_m: float, want_margin: float, cls: str) -> None:
    # head-on at 40 m/s closing, 1,200 m ahead, offset sideways by the miss
    m = straight_line_margin_m(OWN_P, OWN_V, np.array([1200.0, miss_m, 150.0]), np.array([-20.0, 0.0, 0.0]), CFG)
    assert m == pytest.approx(want_margin, abs=0.01)
    assert classify_margin(m, CFG) == cls


def test_the_band_is_the_alert_volumes_inflation() -> None:
    band = CFG.planner.sigma_factor * CFG.tracking.position_sigma_m
    assert band == 20.0
    assert classify_margin(band - 0.01, CFG) == CLASSES[1] and classify_margin(band, CFG) == CLASSES[2]


def test_a_cylinder_pass_above_its_height_is_outside() -> None:
    cyl = config_from_dict({"safety": {"volume": "cylinder", "height_m": 30.0}})
    # straight over us, 40 m above: inside the 150 m sphere, outside the 30 m high cylinder by 10 m
    pos, vel = np.array([1200.0, 0.0, 190.0]), np.array([-20.0, 0.0, 0.0])
    assert straight_line_margin_m(OWN_P, OWN_V, pos, vel, CFG) < 0.0
    assert straight_line_margin_m(OWN_P, OWN_V, pos, vel, cyl) == pytest.approx(10.0, abs=0.01)


def test_the_look_ahead_bounds_the_pass() -> None:
    # a collision course met 90 s from now is outside the 60 s look-ahead
    m = straight_line_margin_m(OWN_P, OWN_V, np.array([3600.0, 0.0, 150.0]), np.array([-20.0, 0.0, 0.0]), CFG)
    assert m == pytest.approx(3600.0 - 40.0 * 60.0 - 150.0, abs=0.5)


@pytest.mark.slow
def test_a_manoeuvring_campaigns_nuisance_is_split(tmp_path: Path) -> None:
    from companion.sim.campaign import CampaignSpec, run_campaign

    out = tmp_path / "c"
    spec = CampaignSpec(encounters=40, variant="manoeuvring", chunk_size=20)
    run_campaign(spec, out, executor="loop", progress=False)
    proc = subprocess.run([sys.executable, "-m", "bench.nuisance", str(out), "--workers", "1"],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    got = json.loads((out / "nuisance.json").read_text(encoding="utf-8"))
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["metrics"]["optimal"]
    n_nuisance = round(metrics["nuisance_rate"]["value"] * got["clear_unequipped"])
    assert len(got["encounters"]) == n_nuisance > 0
    assert sum(got["counts"].values()) == n_nuisance
    assert "conflict on the information" in proc.stdout


def test_a_directory_without_a_campaign_is_named(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "bench.nuisance", str(tmp_path)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2
    assert "metrics.json" in proc.stderr and "not a finished campaign" in proc.stderr
