"""The companion as a process against the bundled SITL, through a hostile relay (30 % loss both
ways, delay/reorder, injected garbage) and under SIGKILL at random points. The vehicle must end
with the operator's mission or a complete avoidance, and a restarted companion must always put
the operator's mission back; asserted by downloading over a clean link."""

from __future__ import annotations

import asyncio
import os
import random
import signal
import sys
import textwrap
import time
from pathlib import Path

import yaml

from companion.mavlink.mission_protocol import Flavour, compare_missions
from companion.runtime.state_file import read_state
from tests.fakes.sim_process import SCENARIOS, start_sim
from tests.fakes.relay import Relay
from tests.fakes.service import download_clean

#: Kill/restart cycles in the kill loop (the issue asks for >= 20: RELIABILITY_KILL_RUNS=20).
KILL_RUNS = int(os.environ.get("RELIABILITY_KILL_RUNS", "3"))


def scenario(tmp: Path, encounters: int) -> Path:
    """A straight route north with one head-on intruder every 3 km (each heard from the start)."""
    length = 3000 * encounters + 1500
    traffic = "\n".join(
        f"  - {{id: {0xA00001 + k}, sensor: adsb, position: {{north_m: {3000 * (k + 1) + 3000 * (k + 1) * 2 + 1500}, "
        f"east_m: {10 * k}, alt_m: 100}}, velocity: {{north_mps: -40, east_mps: 0, up_mps: 0}}}}"
        for k in range(encounters))
    text = textwrap.dedent(f"""\
        name: kill_loop
        origin: {{lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}}
        duration_s: {length / 20 + 120}
        vehicle: {{type: fixed_wing, cruise_speed_mps: 20, min_speed_mps: 14, max_speed_mps: 30, max_bank_deg: 35,
                  max_climb_mps: 5, max_descent_mps: 4, start: {{north_m: 0, east_m: 0, alt_m: 100, heading_deg: 0}}}}
        mission:
          - {{north_m: 0, east_m: 0, alt_m: 100}}
          - {{north_m: {length}, east_m: 0, alt_m: 100}}
        traffic:
        """) + traffic + "\n"
    p = tmp / "kill_loop.yaml"
    p.write_text(text)
    return p


def long_lived(tmp: Path, name: str, duration_s: float) -> Path:
    """A copy of the bundled scenario ``name`` that lasts ``duration_s`` of sim time: the sim
    exits at the scenario's duration whatever ``--linger-s`` says, and a test that waits minutes
    of wall time for transfers under loss needs the vehicle still there to download from."""
    data = yaml.safe_load((SCENARIOS / name).read_text())
    data["duration_s"] = duration_s
    p = tmp / f"long_{name}"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def wait_kind(run, kind: str, timeout_s: float) -> bool:  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(e.get("type") == kind for e in run.events()):
            return True
        time.sleep(0.05)
    return False


def download(port: int):
    return asyncio.run(download_clean(port))


def test_thirty_percent_loss_both_ways_with_garbage_ends_complete(tmp_path: Path) -> None:
    # 300 s of head-on at 5x is a minute of wall time; the waits below add up to ~5 minutes
    run = start_sim(tmp_path, long_lived(tmp_path, "head_on.yaml", 3000.0), speedup=5.0, extra=("--linger-s", "3000"))
    operator = download(run.port)
    relay = Relay(run.port, seed=3)
    sim_port = run.port
    run.port = relay.start()
    try:
        comp = run.start_companion()
        # The faults start once the operator's mission is in hand (a start-up download under
        # 30 % loss can take longer than this short encounter gives; its retry is tested in
        # tests/link): from here every avoidance transfer runs through them.
        run.wait_event("operator_mission", timeout_s=30)
        relay.both(loss=0.3, delay_s=(0.0, 0.05), inject=0.05)
        run.wait_event("manoeuvre", timeout_s=60)
        # Each step of a transfer succeeds with p = 0.7 * 0.7 here and a lost one waits the
        # 1.5 s step timeout: a 6-item upload-and-verify takes 31 s median, 81 s p99, 89 s max
        # over 300 seeded runs (tests/fakes/autopilot.Pump). 60 s failed once on CI.
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not any(e["type"] in ("upload", "error") for e in run.events()):
            time.sleep(0.1)
        kinds = [e["type"] for e in run.events()]
        assert "upload" in kinds or "error" in kinds, comp.output()[-2000:]
        assert comp.stop(signal.SIGINT) == 0, comp.output()[-2000:]
        counters = next(e for e in run.events() if e["type"] == "counters")
        print(f"\n30% loss both ways: relay up {relay.up.dropped} dropped/{relay.up.passed} passed, down "
              f"{relay.down.dropped}/{relay.down.passed}, {relay.up.injected + relay.down.injected} mutated "
              f"injected; companion {counters['counters']}")
        got = download(sim_port)
        if compare_missions(operator, got, flavour=Flavour.ARDUPILOT) is not None:
            # The shutdown restore could not get through the loss: the state file must say so,
            # and the next start (on a clean link) must put the operator's mission back.
            st = read_state(run.state_path)
            assert st is not None and st.avoidance_active, "vehicle left without the operator's mission"
            run.port = sim_port
            run.start_companion()
            run.wait_event("restore", timeout_s=60)
            run.companion.stop(signal.SIGINT)
            got = download(sim_port)
        assert compare_missions(operator, got, flavour=Flavour.ARDUPILOT) is None
    finally:
        relay.close()
        if run.companion is not None:
            run.companion.stop(signal.SIGKILL)
        run.sim.stop()


def test_sigkill_at_random_points_never_corrupts_state_and_restart_restores(tmp_path: Path) -> None:
    rng = random.Random(20)
    run = start_sim(tmp_path, scenario(tmp_path, max(1, KILL_RUNS // 6)), speedup=8.0, extra=("--linger-s", "600"))
    operator = download(run.port)
    kills = {"during upload": 0, "during avoidance": 0, "other": 0}
    try:
        for k in range(KILL_RUNS):
            if run.events_path.exists():
                run.events_path.unlink()
            comp = run.start_companion()
            if k % 3 == 0:
                if wait_kind(run, "manoeuvre", 8.0):  # an upload is starting now
                    time.sleep(rng.uniform(0.0, 0.08))
            elif k % 3 == 1:
                wait_kind(run, "operator_mission", 10.0)
                time.sleep(rng.uniform(0.0, 2.0))
            else:
                time.sleep(rng.uniform(0.5, 4.0))
            kinds = [e["type"] for e in run.events()]
            what = "during avoidance" if "upload" in kinds and "restore" not in kinds else \
                "during upload" if "manoeuvre" in kinds and "upload" not in kinds else "other"
            kills[what] += 1
            comp.stop(signal.SIGKILL)
            st = read_state(run.state_path)  # raises StateFileError if it were ever corrupt
            assert st is None or st.operator_mission, "state file without a mission"
        # The last one lives: it must restore the operator's mission and keep protecting.
        if run.events_path.exists():
            run.events_path.unlink()
        comp = run.start_companion()
        run.wait_event("operator_mission", timeout_s=60)
        st = read_state(run.state_path)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            kinds = [e["type"] for e in run.events()]
            busy = kinds.count("upload") > kinds.count("restore")
            if not busy and (st is None or not st.avoidance_active or "restore" in kinds):
                break
            time.sleep(0.2)
            st = read_state(run.state_path)
        assert comp.stop(signal.SIGINT) == 0
        got = download(run.port)
        assert compare_missions(operator, got, flavour=Flavour.ARDUPILOT) is None, comp.output()[-3000:]
        print(f"\nkill loop: {KILL_RUNS} SIGKILLs ({kills}); state file always valid; operator mission restored")
    finally:
        if run.companion is not None:
            run.companion.stop(signal.SIGKILL)
        run.sim.stop()
