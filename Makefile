# Two commands on a fresh machine with Python 3.11: `make demo` and `make test` (`make test-all` adds the long tier).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NET := sumo_net/cpm_ring.net.xml

.PHONY: demo test test-all setup net lint docs docs-serve clean-venv

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; install Python 3.11 or run make PYTHON=/path/to/python3.11"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Reinstall when the project's dependencies change. torch is pinned (CPU wheel) in pyproject.toml.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	@touch $(STAMP)

setup: $(STAMP)

$(NET): | $(STAMP)
	$(BIN)/comocavs build-net

net: $(STAMP)
	$(BIN)/comocavs build-net

demo: setup $(NET)
	@mkdir -p results
	$(BIN)/comocavs compare --controllers cdgmp sumo-lc2013 --seeds 0 1 2 3 4 5 --steps 2000 --workers 2 --markdown results/demo.md --plot results/demo.png
	$(BIN)/comocavs render --controller cdgmp --seed 1 --steps 300 --every 3 --out results/demo_cdgmp.gif

# The fast tier: every layer's logic, short real-SUMO runs, one short PPO update, the CLI's errors; its tests run
# one per core (pytest-xdist: one process, so one libsumo simulation, per core).
test: setup $(NET)
	$(BIN)/python -m pytest -m "not long" -n auto

# Both tiers: the fast one as above, then the long tests (trainings, sweeps, Ray clusters, the wheel, ...) one at a
# time, since they start worker processes of their own; CI runs this.
test-all: setup $(NET)
	$(BIN)/python -m pytest -m "not long" -n auto
	$(BIN)/python -m pytest -m long

docs: setup
	$(BIN)/mkdocs build --strict --site-dir site

docs-serve: setup
	$(BIN)/mkdocs serve --dev-addr 127.0.0.1:8000

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean-venv:
	rm -rf $(VENV)
