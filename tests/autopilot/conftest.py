"""Flights for the real-autopilot lane run in a small pool (``AUTOPILOT_JOBS``, default 2),
each SITL on its own instance number, started in collection order as soon as the first flight
test runs: a test then waits only for its own flight. The results go to
``autopilot-results.jsonl`` in the session's temporary directory (and ``AUTOPILOT_RESULTS`` if
set) for the results table in docs/deployment.md."""

from __future__ import annotations

import json
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor

import pytest

from tests.autopilot import sitl

# Two flights at a time: each is an autopilot at 4x speed-up plus a companion, and on a 2-core
# machine a third starves them (the companion then sees link loss that is the test's own doing).
JOBS = int(os.environ.get("AUTOPILOT_JOBS", "2"))


def available(vehicle: str) -> str | None:
    """None if ``vehicle``'s SITL is here, else the one-line skip reason."""
    if vehicle.startswith("ardu"):
        return None if sitl.ardupilot_dir() else \
            "ArduPilot SITL not found: set ARDUPILOT_SITL_DIR to a folder with arducopter, arduplane and their .parm files"
    return None if sitl.px4_dir() else "PX4 SITL not found: set PX4_SITL_DIR to a PX4 px4_sitl_default build (bin/px4, etc/)"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "autopilot_flight(companion): one SITL flight per (vehicle, geometry)")


_keys: list[tuple[str, str, bool]] = []


def _key(item: pytest.Item) -> tuple[str, str, bool] | None:
    mark = item.get_closest_marker("autopilot_flight")
    if mark is None or not hasattr(item, "callspec"):
        return None
    p = item.callspec.params
    return (p["vehicle"], p["geometry"], bool(mark.kwargs.get("companion", True)))


def pytest_collection_finish(session: pytest.Session) -> None:
    # After -k / -m deselection: only the flights that will be judged are flown.
    _keys.clear()
    for item in session.items:
        k = _key(item)
        if k is not None and k not in _keys and available(k[0]) is None:
            _keys.append(k)


class FlightPool:
    def __init__(self, base, results_path) -> None:
        self.base = base
        self.results_path = results_path
        self.pool = ThreadPoolExecutor(max_workers=JOBS, thread_name_prefix="flight")
        self.futures: dict[tuple[str, str, bool], Future] = {}
        self.lock = threading.Lock()
        self.started = False

    def _run(self, key):
        from tests.autopilot.flight import fly_retrying

        vehicle, geometry, companion = key
        wd = self.base / f"{vehicle}-{geometry}-{'companion' if companion else 'baseline'}"
        res = fly_retrying(vehicle, geometry, companion=companion, workdir=wd)
        line = json.dumps(res.as_row())
        with self.lock:
            for path in filter(None, (self.results_path, os.environ.get("AUTOPILOT_RESULTS"))):
                with open(path, "a") as f:
                    f.write(line + "\n")
        return res

    def get(self, key):
        with self.lock:
            if not self.started:
                self.started = True
                for k in _keys:
                    self.futures[k] = self.pool.submit(self._run, k)
            if key not in self.futures:
                self.futures[key] = self.pool.submit(self._run, key)
            fut = self.futures[key]
        return fut.result()

    def close(self) -> None:
        for f in self.futures.values():
            f.cancel()
        self.pool.shutdown(wait=True)


@pytest.fixture(scope="session")
def flights(tmp_path_factory):
    base = tmp_path_factory.mktemp("autopilot")
    pool = FlightPool(base, base / "autopilot-results.jsonl")
    yield pool
    pool.close()


@pytest.fixture
def flight(request, flights):
    """The finished flight of this test's (vehicle, geometry[, companion])."""
    key = _key(request.node)
    assert key is not None, "use with @pytest.mark.autopilot_flight and vehicle/geometry parameters"
    reason = available(key[0])
    if reason:
        pytest.skip(reason)
    return flights.get(key)
