"""Campaigns on Dask: the same metrics whatever the workers, chunks lost with a killed worker
recomputed, and an interrupted campaign resumed from its checkpoints."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

from companion.sim.campaign import CampaignError, CampaignSpec, reduce_chunks, existing_chunks, run_campaign
from sim_vehicle.scenario import load_scenario

pytest.importorskip("distributed")

N = 8


def columns(out: Path, spec: CampaignSpec) -> dict:
    return reduce_chunks(spec, existing_chunks(out, spec))


def same_columns(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for s in a:
        for f in a[s]:
            np.testing.assert_array_equal(a[s][f], b[s][f], err_msg=f"{s}/{f}")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[CampaignSpec, dict, dict]:
    """The campaign run in a plain loop in this process (the reference and the overhead baseline)."""
    spec = CampaignSpec(encounters=N, seed=3, chunk_size=2)
    out = tmp_path_factory.mktemp("loop")
    res = run_campaign(spec, out, executor="loop", progress=False)
    return spec, res.metrics, columns(out, spec)


def test_one_and_two_workers_agree_bit_for_bit(tmp_path: Path, reference: tuple) -> None:
    spec, metrics, cols = reference
    one = run_campaign(spec, tmp_path / "w1", workers=1, progress=False)
    two = run_campaign(CampaignSpec(encounters=N, seed=3, chunk_size=2), tmp_path / "w2", workers=2, progress=False)
    assert one.metrics == metrics == two.metrics
    same_columns(columns(tmp_path / "w1", spec), cols)
    same_columns(columns(tmp_path / "w2", spec), cols)
    doc = json.loads((tmp_path / "w2" / "metrics.json").read_text())
    assert doc["metrics"]["optimal"]["encounters"] == N


def test_chunk_size_does_not_change_the_metrics(tmp_path: Path, reference: tuple) -> None:
    spec, metrics, cols = reference
    other = CampaignSpec(encounters=N, seed=3, chunk_size=3)
    res = run_campaign(other, tmp_path, executor="loop", progress=False)
    assert res.metrics == metrics
    same_columns(columns(tmp_path, other), cols)


def test_killed_worker_loses_no_encounter(tmp_path: Path, reference: tuple) -> None:
    spec, metrics, cols = reference
    killed: list[int] = []

    def arm_killer(client) -> None:  # noqa: ANN001
        pids = client.run(os.getpid)  # worker address -> pid
        victim = sorted(pids.values())[0]

        def kill() -> None:
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

        threading.Timer(0.8, kill).start()

    res = run_campaign(spec, tmp_path, workers=2, progress=False, on_client=arm_killer)
    assert killed, "the worker was not killed during the campaign"
    assert res.computed_chunks == len(spec.chunks())
    assert res.metrics == metrics
    same_columns(columns(tmp_path, spec), cols)


def test_interrupted_campaign_resumes_where_it_stopped(tmp_path: Path, reference: tuple) -> None:
    spec, metrics, cols = reference
    first = run_campaign(CampaignSpec(encounters=4, seed=3, chunk_size=2), tmp_path / "part", executor="loop",
                         progress=False)
    assert first.computed_chunks == 2
    # The same checkpoints under the full campaign's identity would be a different campaign;
    # resume a campaign by re-running it with its own arguments:
    out = tmp_path / "full"
    run_campaign(spec, out, executor="loop", progress=False)
    for p in sorted((out / "chunks").iterdir())[2:]:
        p.unlink()  # as if interrupted after two chunks
    res = run_campaign(spec, out, executor="loop", progress=False)
    assert (res.resumed_chunks, res.computed_chunks) == (2, len(spec.chunks()) - 2)
    assert res.metrics == metrics


def test_checkpoints_of_another_campaign_are_refused(tmp_path: Path, reference: tuple) -> None:
    spec, _, _ = reference
    run_campaign(spec, tmp_path, executor="loop", progress=False)
    with pytest.raises(CampaignError, match="different campaign"):
        run_campaign(CampaignSpec(encounters=N, seed=4, chunk_size=2), tmp_path, executor="loop", progress=False)


def test_worst_encounters_are_replayable_scenarios(tmp_path: Path, reference: tuple) -> None:
    spec, _, cols = reference
    res = run_campaign(spec, tmp_path, executor="loop", progress=False, worst_k=3)
    files = sorted((tmp_path / "worst").glob("*.yaml"))
    assert len(files) == 3
    d = cols["optimal"]["min_distance_m"]
    assert [w["min_distance_m"] for w in res.worst] == sorted(d.tolist())[:3]
    for f in files:
        sc = load_scenario(f)
        assert sc.traffic and sc.mission


def test_runs_against_a_scheduler_address(tmp_path: Path, reference: tuple) -> None:
    """The same command against an existing cluster (here a local one on loopback) via its address."""
    from distributed import LocalCluster

    spec, metrics, _ = reference
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1", silence_logs=40) as cluster:
        from companion.cli import main

        rc = main(["campaign", "--encounters", str(N), "--seed", "3", "--chunk-size", "2",
                   "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert json.loads(json.dumps(metrics, default=str)) == doc["metrics"]


CREWED = {"safety": {"crewed_volume": {"enabled": True}}}


def test_the_campaign_flies_its_config_and_refuses_checkpoints_flown_with_another(tmp_path: Path, reference: tuple) -> None:
    from companion.config import config_from_dict, config_to_dict

    spec, metrics, cols = reference
    assert "config" not in spec.identity()  # the defaults: checkpoints made before the key still resume
    crewed = CampaignSpec(encounters=N, seed=3, chunk_size=2, config=config_to_dict(config_from_dict(CREWED)))
    assert crewed.companion_config().safety.crewed_volume.enabled
    res = run_campaign(crewed, tmp_path / "crewed", executor="loop", progress=False)
    got = columns(tmp_path / "crewed", crewed)
    # the light aircraft of the set judged by the 609.6 m well clear: more losses unequipped
    assert got["none"]["los"].sum() > cols["none"]["los"].sum()
    assert res.metrics != metrics
    with pytest.raises(CampaignError, match=r"config\.safety\.crewed_volume\.enabled: False here, True in the checkpoint"):
        run_campaign(spec, tmp_path / "crewed", executor="loop", progress=False)


def test_a_bad_campaign_config_is_named() -> None:
    with pytest.raises(CampaignError, match=r"campaign config.*safety\.radius_m"):
        CampaignSpec(encounters=2, config={"safety": {"radius_m": -1.0}})


def test_the_cli_campaign_uses_the_global_config_file(tmp_path: Path) -> None:
    from companion.cli import main

    cfg = tmp_path / "crewed.yaml"
    cfg.write_text("safety:\n  crewed_volume:\n    enabled: true\n")
    out = tmp_path / "out"
    rc = main(["--config", str(cfg), "campaign", "--encounters", "2", "--executor", "loop", "--out", str(out)])
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["spec"]["config"]["safety"]["crewed_volume"]["enabled"] is True
