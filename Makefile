# Bootstraps a virtual environment from pyproject.toml; needs only Python >= 3.11 and make.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test bench bench-quick clean venv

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

## make test: install everything and run the test suite
test: $(STAMP)
	$(PY) -m pytest -q

## make bench: the full evaluation campaign (Table 1, 100k encounters, performance) into out/bench/ (hours)
bench: $(STAMP)
	$(PY) -m bench.run --out out/bench --check

## make bench-quick: the quick mode (1,000 encounters, Table 1 with 10 arenas a row; ~30 min on 2 cores)
bench-quick: $(STAMP)
	$(PY) -m bench.run --quick --out out/bench --check

clean:
	rm -rf $(VENV) out .pytest_cache
