# The README's whole set-up: `make run` and `make test` on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run demo test check schemas bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Stamp files so an unchanged pyproject.toml does not reinstall.
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed

$(VENV)/.installed-demo: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[demo]'
	touch $@ $(VENV)/.installed

# `make run RUN_ARGS=--keep-serving` keeps the service up after the flights.
RUN_ARGS ?=
run: $(VENV)/.installed
	$(BIN)/utm run $(RUN_ARGS)

# The real-data demo (docs/bridges.md): recorded Rega helicopter ADS-B among simulated drones near Zurich.
demo: $(VENV)/.installed-demo
	$(BIN)/utm run --scenario zurich $(RUN_ARGS)

check: $(VENV)/.installed-test
	$(BIN)/ruff check utm sim_agents tests bench
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/utm schemas export --check

schemas: $(VENV)/.installed
	$(BIN)/utm schemas export

test: check
	$(BIN)/python -m pytest

bench: $(VENV)/.installed-test
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
