# Bootstraps a virtual environment from pyproject.toml; needs only Python >= 3.11 and make.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test test-quick test-autopilot bench bench-quick clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,plot]'
	@rm -f $(VENV)/.installed-*
	@touch $@

## make demo: the main job, the companion against the bundled SITL vehicle
demo: $(STAMP)
	$(VENV)/bin/companion demo --out out

## make test: install everything and run the test suite in two parts that always both run:
## the tests not marked realtime on TEST_WORKERS pytest-xdist workers, then the realtime ones
## (processes, the bundled sim at 20x, cycle timing; tests/conftest.py) one at a time in one
## process, the real-autopilot lane among them when ArduPilot / PX4 SITL are found
## (ARDUPILOT_SITL_DIR, PX4_SITL_DIR; docs/deployment.md; without them it skips). The first
## failing exit code is make's.
LANE         := tests/autopilot tests/differential tests/deploy/test_deploy_presets.py
TEST_WORKERS ?= 4
test: $(STAMP)
	@$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not realtime" $(PYTEST_ARGS); rc=$$?; \
	$(PY) -m pytest -q -m realtime $(PYTEST_ARGS); rt=$$?; \
	for r in $$rc $$rt; do if [ $$r -eq 5 ]; then echo "make test: pytest collected no tests (exit 5): a broken suite" >&2; fi; done; \
	if [ $$rc -ne 0 ]; then exit $$rc; fi; exit $$rt

## make test-quick: the development lane, without the tests that start processes or SITL
test-quick: $(STAMP)
	$(PY) -m pytest -q -m "not slow" $(PYTEST_ARGS)

## make test-autopilot: only the real-autopilot lane (ArduPilot Plane/Copter, PX4 quad/plane SITL)
test-autopilot: $(STAMP)
	$(PY) -m pytest -q $(LANE) --durations=0 $(PYTEST_ARGS)

## make bench: the full evaluation campaign (Table 1, 100k encounters, performance) into out/bench/ (hours)
bench: $(STAMP)
	$(PY) -m bench.run --out out/bench --check

## make bench-quick: the quick mode (1,000 encounters, Table 1 with 10 arenas a row; ~30 min on 2 cores)
bench-quick: $(STAMP)
	$(PY) -m bench.run --quick --out out/bench --check

clean:
	rm -rf $(VENV) out .pytest_cache
