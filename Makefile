# Two commands do everything on a fresh Debian 12 machine:  `make table`  and  `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup system python test table bench measure train-rl clean

setup: system python

# Vulkan driver for SAPIEN's CPU renderer (Mesa lavapipe >= 24.3 from bookworm-backports).
system:
	@bash scripts/setup_vulkan.sh

# The venv is rebuilt only when pyproject.toml changes.
python: $(STAMP)
$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev,sb3]"
	@touch $(STAMP)

test: setup
	$(PY) -m pytest -q

table: setup
	$(PY) evaluate.py --table

# The six RL baselines (resumable; days on 2 CPU cores, see docs/rl.md).
train-rl: setup
	$(PY) -m agents.rl.baselines --steps 100000

# Speed and memory (minutes): results/bench/{aot_render,env_speed,rl_speed}.json, and procedural
# generation time (printed).
SPEED_BENCHES = bench/aot_render.py bench/env_speed.py bench/rl_speed.py bench/procedural_generation.py
# Accuracy and solvability measurements (under an hour in all): results/oracle_solvability.json,
# results/aotnet_eval.json (its synthetic section), results/bench/{untouched_drift,part_coverage,rl_learning_sanity}.json.
MEASUREMENTS = bench/oracle_solvability.py bench/aotnet_eval.py bench/untouched_drift.py bench/part_coverage.py bench/rl_learning_sanity.py

bench: setup
	@for b in $(SPEED_BENCHES); do echo "== $$b"; $(PY) $$b || exit 1; done

measure: setup
	@for b in $(MEASUREMENTS); do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache
