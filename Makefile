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

bench: $(STAMP)
	$(PY) -m bench.detect

clean:
	rm -rf $(VENV) out .pytest_cache
