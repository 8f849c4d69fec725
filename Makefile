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

.PHONY: setup test test-fast tables docs demo compare compare-dev train study nets benchmark notebooks noise transfer clean soak examples

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -c requirements.lock -e ".[test,ray,deploy]"
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q -ra

# The suite without its slowest files (kills, Ray, soak, training runs, comparisons, notebooks): for iteration.
test-fast: setup
	$(BIN)/python -m pytest -q -ra --ignore=tests/test_kills.py --ignore=tests/test_backends.py \
		--ignore=tests/test_soak.py --ignore=tests/test_notebooks.py --ignore=tests/test_parallel.py \
		--ignore=tests/test_learning.py --ignore=tests/test_deploy.py --ignore=tests/test_methods.py \
		--ignore=tests/test_ours_plus.py --ignore=tests/test_scenario_methods.py

# The README's and docs' result tables and analysis/results/MANIFEST.csv from the committed results; the CLI page.
tables: setup
	$(BIN)/python -m analysis.tables
docs: setup
	$(BIN)/python -m analysis.cli_doc

# Rebuild the committed ring nets in sumo_nets/ from their node/edge XML (netconvert from the wheel).
nets: setup
	$(BIN)/python -c "from latent_mpc.config import RoadConfig, make_config as m; from latent_mpc.sim.network import build_ring, build_course; \
		print(build_ring(RoadConfig())); print(build_course('winding', m({'env.scenario': 'winding'}).env.road))"

# A quick look: two keep-lane episodes, rendered to a GIF and a key-frame sheet.
demo: setup
	rm -rf runs/demo
	$(BIN)/python -m latent_mpc rollout --controller keep-lane --episodes 2 --seed $(SEED) --out runs/demo $(ARGS)
	$(BIN)/python -m latent_mpc render runs/demo --episode 0 --out runs/demo/episode0.gif --every 3
	$(BIN)/python -m latent_mpc render runs/demo --episode 0 --keyframes 5,15,25,35 --out runs/demo/keyframes.png

# Train ours (or METHOD=vanilla-rl) with the recipe (README: Learning), 35k env steps on Table I's traffic
# (TRAFFIC=full for the 9 mixed participants); evaluations on validation seeds 100000+.
TRAFFIC ?= simplified
train: setup
	$(BIN)/python -m latent_mpc train --method $(METHOD) --traffic $(TRAFFIC) --train.seed $(SEED) \
		--train.workers $(WORKERS) $(ARGS)

# The training study (the sweep command, the one seed-study path): every seed in SEEDS for each of STUDY_METHODS,
# one run each under $(STUDY)/<method>-s<seed> (a finished run is kept, an interrupted one resumed), then each
# run's final and selected policy on Table I's trials ($(STUDY)/<run>/table1-<policy|best_policy>/, kept once
# written); $(STUDY)/sweep.csv and aggregate.csv summarise them. Started again, it finishes what is missing.
SEEDS ?= 0 1 2
STUDY ?= runs/study
STUDY_METHODS ?= ours vanilla-rl
comma := ,
empty :=
space := $(empty) $(empty)
study: setup
	$(BIN)/python -m latent_mpc sweep --methods $(subst $(space),$(comma),$(strip $(STUDY_METHODS))) \
		--seeds $(subst $(space),$(comma),$(strip $(SEEDS))) --traffic $(TRAFFIC) --train.workers $(WORKERS) \
		--workers $(WORKERS) --trials $(TRIALS) --seed 1000 --out $(STUDY) $(ARGS)

# Table I, the headline: all five methods (ours-plus too) on the release's test block (100 trial seeds never used
# in development, latent_mpc.config.TEST_BLOCK) of simplified traffic, shipped policies; refused from a dirty tree.
compare: setup
	$(BIN)/python -m latent_mpc compare --trials $(TRIALS) --split test --traffic simplified --workers $(WORKERS) $(ARGS)

# The development table: the same on trials 1000+ (the seeds every setting was developed on).
compare-dev: setup
	$(BIN)/python -m latent_mpc compare --trials $(TRIALS) --seed 1000 --traffic simplified --workers $(WORKERS) $(ARGS)

noise: setup
	$(BIN)/python -m latent_mpc noise --trials $(TRIALS) --seed 1000 --levels 0,2,5,10 --workers $(WORKERS) $(ARGS)

transfer: setup
	$(BIN)/python -m latent_mpc transfer --trials $(TRIALS) --seed 1000 --workers $(WORKERS) $(ARGS)

benchmark: setup
	$(BIN)/python benchmarks/env_steps.py
	$(BIN)/python benchmarks/mpc_solvers.py
	$(BIN)/python benchmarks/cold_starts.py
	$(BIN)/python benchmarks/sac_updates.py
	$(BIN)/python benchmarks/collection.py

clean:
	rm -rf $(VENV) build *.egg-info

# The small example results the notebooks run on in CI (real commands at tiny budgets).
EX := analysis/example_runs
TINY_TRAIN := --train.total-steps 300 --sac.init-random-steps 120 --sac.updates-per-round 10 --train.eval-every 250 \
	--train.eval-episodes 1 --train.checkpoint-every 1000 --episode.max-steps 80 --train.threads 1
TINY_EVAL := --trials 2 --seed 1000 --episode.max-steps 120
examples: setup
	rm -rf $(EX) && mkdir -p $(EX)
	$(BIN)/python -m latent_mpc train --method ours --out $(EX)/train $(TINY_TRAIN)
	$(BIN)/python -m latent_mpc train --method vanilla-rl --out $(EX)/train-vanilla $(TINY_TRAIN)
	$(BIN)/python -m latent_mpc compare $(TINY_EVAL) --policy-ours $(EX)/train/policy.pt \
		--policy-vanilla $(EX)/train-vanilla/policy.pt --out $(EX)/compare
	$(BIN)/python -m latent_mpc compare $(TINY_EVAL) --methods ours-plus --out $(EX)/plus
	$(BIN)/python -m latent_mpc noise $(TINY_EVAL) --levels 0,5 --policy-ours $(EX)/train/policy.pt --out $(EX)/noise
	$(BIN)/python -m latent_mpc transfer $(TINY_EVAL) --policy-ours $(EX)/train/policy.pt \
		--policy-vanilla $(EX)/train-vanilla/policy.pt --out $(EX)/transfer
	rm -rf $(EX)/*/checkpoints $(EX)/*/best_policy.*

# Execute the notebooks in place on the committed real results (analysis/results/), figures kept for readers.
notebooks: setup
	cd analysis && for nb in 0*.ipynb; do ../$(BIN)/jupyter-execute --inplace $$nb || exit 1; done

# Soak: 1,000 episodes in one process, all methods and both traffic modes (figures and RSS plot).
soak: setup
	$(BIN)/python benchmarks/soak.py --episodes 1000 --out analysis/results/soak $(ARGS)
