"""Suite-wide settings.

Hypothesis: under CI (``CI`` set, as ``.ci/run`` runs) every property test is derandomized, so a
clean clone gives the same examples on every run and a failure reproduces; locally the examples
stay random, which is how new failing cases are found. ``HYPOTHESIS_PROFILE`` picks one by name.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


# `make test` runs the suite in two parts: what is not marked realtime on several pytest-xdist
# workers, then the realtime tests one at a time. Realtime: the tests whose outcome depends on
# the wall clock, because they start processes (the bundled sim at 20x, the companion, SITL)
# or time the decision cycle; on a loaded machine (4 workers on 2 cores) the companion falls
# behind a 20x sim, and the demo once ended with an avoidance mission still on the vehicle.
_REALTIME_FILES = (
    "tests/autopilot/",
    "tests/differential/",
    "tests/integration/",
    "tests/reliability/test_sim_faults.py",
    "tests/reliability/test_link_faults.py",
    "tests/reliability/test_mission_faults.py",
    "tests/reliability/test_load_soak.py",
    "tests/deploy/test_deploy_ground_station.py",
    "tests/deploy/test_deploy_status.py",
    "tests/deploy/test_deploy_presets.py",
    "tests/link/test_loopback_sim.py",
    "tests/sim_vehicle/test_sv_loopback.py",
    "tests/sim_vehicle/test_sv_mavsdk.py",
)

# The quick development lane (`make test-quick`, `pytest -m "not slow"`) leaves out the tests
# that start processes, SITL or long closed loops; `make test` (what CI runs) runs everything.
# Marked here by file, so a test file needs no marker of its own to join the slow lane.
_SLOW_FILES = _REALTIME_FILES + (
    "tests/reliability/test_security.py",
    "tests/reliability/test_bad_input.py",
    "tests/eval/test_eval_smoke.py",
    "tests/campaign/",
    "tests/planner/test_closed_loop.py",
    "tests/planner/test_churn.py",
    "tests/fastsim/",
)


def pytest_collection_modifyitems(config, items):  # noqa: ANN001 - pytest hook signature
    root = str(config.rootpath)
    for item in items:
        rel = str(item.path)[len(root) + 1:].replace("\\", "/")
        if rel.startswith(_SLOW_FILES):
            item.add_marker(pytest.mark.slow)
        if rel.startswith(_REALTIME_FILES):
            item.add_marker(pytest.mark.realtime)


# Leftovers: a child process or thread a test module started and did not stop keeps talking on
# loopback after its test (a fresh-clone CI run once lost a MISSION_ACK to a stray (255, 190)
# ground-station heartbeat). Not a failure (session fixtures legitimately span modules), but the
# terminal summary names every child process and thread that outlived the module it appeared in,
# so that such a stray can be traced to its test from a CI log alone.
_born_in: dict[str, str] = {}  # "pid N" / "thread N" -> the module it was first seen in
_outlived: dict[str, tuple[str, str, str]] = {}  # "pid N" / "thread N" -> (what, born in, still alive in)


def _children() -> dict[int, str]:
    """Live (not zombie) direct children of this process: pid -> command line (Linux /proc)."""
    me, out = os.getpid(), {}
    try:
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return out
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
            if int(fields[1]) != me or fields[0] == b"Z":
                continue
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                out[pid] = f.read().replace(b"\0", b" ").decode(errors="replace").strip()[:160]
        except (OSError, IndexError, ValueError):
            continue
    return out


# Under pytest-xdist (`make test` runs the suite on several workers) each worker watches the
# children and threads of its own process and hands what it found to the controller when it
# finishes; the controller's own children are those workers, which are not leftovers.
_xdist_controller = False


def pytest_configure(config):  # noqa: ANN001 - pytest hook signature
    global _xdist_controller
    _xdist_controller = not hasattr(config, "workerinput") and bool(getattr(config.option, "numprocesses", 0))


def pytest_sessionfinish(session, exitstatus):  # noqa: ANN001 - pytest hook signature
    if hasattr(session.config, "workeroutput"):
        session.config.workeroutput["outlived"] = {k: list(v) for k, v in _outlived.items()}


def _merge_worker_leftovers(node) -> None:  # noqa: ANN001 - an xdist WorkerController
    worker = node.gateway.id
    # a worker that crashed hands nothing back (no workeroutput)
    for key, (what, born, last) in getattr(node, "workeroutput", {}).get("outlived", {}).items():
        _outlived[f"{worker} {key}"] = (what, born, last)


@pytest.hookimpl(optionalhook=True)  # an xdist hook: optional, so the suite still runs without it
def pytest_testnodedown(node, error):  # noqa: ANN001 - xdist hook signature
    _merge_worker_leftovers(node)


def pytest_runtest_logfinish(nodeid, location):  # noqa: ANN001 - pytest hook signature
    import threading

    if _xdist_controller:
        return
    module = nodeid.split("::", 1)[0]
    live = {f"pid {pid}": cmd for pid, cmd in _children().items()}
    live.update((f"thread {t.ident}", t.name) for t in threading.enumerate()
                if t is not threading.main_thread() and t.ident)
    for key, what in live.items():
        born = _born_in.setdefault(key, module)
        if born != module:
            _outlived[key] = (what, born, module)


def pytest_terminal_summary(terminalreporter, exitstatus, config):  # noqa: ANN001 - pytest hook signature
    if not _outlived:
        return
    terminalreporter.section("child processes and threads that outlived their test module")
    for key, (what, born, last) in sorted(_outlived.items(), key=lambda kv: kv[1][1]):
        terminalreporter.write_line(f"{key}: {what!r}: started in {born}, still alive in {last}")
