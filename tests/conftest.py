"""Suite-wide settings.

Hypothesis: under CI (``CI`` set, as ``.ci/run`` runs) every property test is derandomized, so a
clean clone gives the same examples on every run and a failure reproduces; locally the examples
stay random, which is how new failing cases are found. ``HYPOTHESIS_PROFILE`` picks one by name.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


# The quick development lane (`make test-quick`, `pytest -m "not slow"`) leaves out the tests
# that start processes, SITL or long closed loops; `make test` (what CI runs) runs everything.
# Marked here by file, so a test file needs no marker of its own to join the slow lane.
_SLOW_FILES = (
    "tests/autopilot/",
    "tests/differential/",
    "tests/integration/",
    "tests/reliability/test_sim_faults.py",
    "tests/reliability/test_link_faults.py",
    "tests/reliability/test_mission_faults.py",
    "tests/reliability/test_security.py",
    "tests/reliability/test_bad_input.py",
    "tests/eval/test_eval_smoke.py",
    "tests/campaign/",
    "tests/deploy/test_deploy_ground_station.py",
    "tests/deploy/test_deploy_status.py",
    "tests/deploy/test_deploy_presets.py",
    "tests/link/test_loopback_sim.py",
    "tests/sim_vehicle/test_sv_loopback.py",
    "tests/sim_vehicle/test_sv_mavsdk.py",
    "tests/planner/test_closed_loop.py",
    "tests/planner/test_churn.py",
    "tests/fastsim/",
    "tests/reliability/test_load_soak.py",
)


def pytest_collection_modifyitems(config, items):  # noqa: ANN001 - pytest hook signature
    import pytest

    root = str(config.rootpath)
    for item in items:
        rel = str(item.path)[len(root) + 1:].replace("\\", "/")
        if rel.startswith(_SLOW_FILES):
            item.add_marker(pytest.mark.slow)
