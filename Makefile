# One-command set-up: `make test` and `make run` create .venv and install the project first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: install test run bench scenarios readme-tests clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,ray,bench]'
	@touch $(STAMP)

install: $(STAMP)

# The lint and the types first: ruff as pyproject's [tool.ruff] says, mypy strict on the packages
# its [tool.mypy] lists (kinematics, backend, control).
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(PY) -m pytest

run: $(STAMP)
	$(VENV)/bin/archimede serve --backend sim --host $(HOST) --port $(PORT)

# Every bench, each with the machine and a calibration, into docs/bench.json; then the README's
# Performance tables from that file (a few minutes on 2 cores).
bench: $(STAMP)
	$(VENV)/bin/archimede bench all --json docs/bench.json
	$(PY) -m bench.readme --json docs/bench.json --readme README.md

# The README's test count, from the collection (tests/test_readme.py checks it).
readme-tests: $(STAMP)
	$(PY) -m devtools.readme_tests

scenarios: $(STAMP)
	$(VENV)/bin/archimede scenario all --out reports

clean:
	rm -rf $(VENV) reports .pytest_cache .hypothesis .mypy_cache
