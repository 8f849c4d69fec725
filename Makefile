# latent-mpc: every target installs what it needs through `setup` (a .venv with pinned packages).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SEED   ?= 0
METHOD ?= ours
TRIALS ?= 100
WORKERS ?= 2
ARGS   ?=

.PHONY: setup test demo compare train nets benchmark notebooks noise transfer clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -c requirements.lock -e ".[test]"
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q -ra

# Rebuild the committed ring nets in sumo_nets/ from their node/edge XML (netconvert from the wheel).
nets: setup
	$(BIN)/python -c "from latent_mpc.config import RoadConfig; from latent_mpc.sim.network import build_ring; print(build_ring(RoadConfig()))"

demo: setup
	$(BIN)/python -m latent_mpc rollout --controller keep-lane --episodes 2 --seed $(SEED) --out runs/demo-rollout $(ARGS)

benchmark: setup
	$(BIN)/python benchmarks/env_steps.py
	$(BIN)/python benchmarks/mpc_solvers.py

clean:
	rm -rf $(VENV) build *.egg-info
