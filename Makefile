# Both targets create or reuse the virtual environment in .venv/ with the pinned versions.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: run test test-fast lint venv docs

# The ground-station clients the tests drive (MAVProxy, MAVSDK-Python) come without their declared dependencies:
# MAVProxy lists its 3D map's vtk and opencv (about 250 MB) as required on Linux; its console needs none of them.
GCS_CLIENTS := MAVProxy mavsdk grpcio pynmeagps defusedxml pyserial
# Native MAVSDK 4 (no dependencies) takes the import name `mavsdk` of MAVSDK-Python 3 above: it goes apart, into
# $(VENV)/mavsdk4, for the ground-station tests that run it as its own process (PYTHONPATH=$(VENV)/mavsdk4).
MAVSDK4 := mavsdk==4.1.0

$(STAMP): pyproject.toml constraints.txt Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,train,pettingzoo,ray,fast]"
	$(BIN)/pip install -q -c constraints.txt --no-deps $(GCS_CLIENTS)
	$(BIN)/pip install -q --no-deps --upgrade --target $(VENV)/mavsdk4 $(MAVSDK4)
	touch $(STAMP)

venv: $(STAMP)

# The main job: a 50-drone HG-MADQN mission, distributed over Zenoh on loopback (no router, no Docker).
run: $(STAMP)
	$(BIN)/emberswarm run --algo hg --drones 50 --ticks 600 --grid 300 --seed 0 --drones-per-process 10 --out runs/main

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/vulture

# The whole suite (slow tests included), after the linter and the layer contracts (pyproject.toml).
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/vulture
	$(BIN)/python -m pytest -q --durations=15

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

# docs/PERFORMANCE.md and README.md's performance table, generated from docs/performance.toml and the bench JSONs.
docs: $(STAMP)
	$(BIN)/python docs/performance.py
