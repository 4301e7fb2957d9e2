# Two commands on a fresh machine with Python 3.11: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NET := sumo_net/cpm_ring.net.xml

.PHONY: demo test setup net lint clean-venv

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
	$(BIN)/comocavs compare --controllers rule sumo-lc2013 sumo-sl2015 --seeds 0 1 --steps 2000 --markdown results/demo.md --plot results/demo.png
	$(BIN)/comocavs render --controller rule --seed 1 --steps 300 --out results/demo_ring.png
	$(BIN)/comocavs evaluate --controller expert --lane 0 --seeds 0 1 --steps 2000 --workers 2

test: setup $(NET)
	$(BIN)/python -m pytest

lint: setup
	$(BIN)/ruff check .

clean-venv:
	rm -rf $(VENV)
