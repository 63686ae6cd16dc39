# Two entry points, both from a clean clone: `make demo` and `make test`.
# Each creates .venv if missing and installs the package (CPU torch first).

VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTHON ?= python3
export MUJOCO_GL ?= osmesa

.PHONY: demo test lint format type system-deps clean train results

demo: $(STAMP) system-deps
	$(VENV)/bin/uvms-gym demo --out out/demo

test: $(STAMP) system-deps
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check uvms_gym tests
	$(VENV)/bin/ruff format --check uvms_gym tests

format: $(STAMP)
	$(VENV)/bin/ruff format uvms_gym tests
	$(VENV)/bin/ruff check --fix uvms_gym tests

# mypy on the layers [tool.mypy] in pyproject.toml names (statics, optim, models, envs), with its settings.
type: $(STAMP)
	$(VENV)/bin/mypy

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch==2.13.0 first: it is the CPU build; an unpinned torch would pull a CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	@# ray: the optional cluster backend (dataset/benchmark --backend ray); CI tests it on a local 2-CPU cluster.
	$(PY) -m pip install -e ".[dev,ray]"
	@# The C++ verification (about 75 s to compile, once; optional: without a C++ compiler the Python checks stand in).
	$(VENV)/bin/uvms-gym build || echo "warning: uvms-gym build failed; verification stays in Python"
	touch $(STAMP)

# Offscreen rendering on CPU needs OSMesa (MUJOCO_GL=osmesa).
system-deps:
	@if [ "$(MUJOCO_GL)" = osmesa ] && ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then \
		if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
			apt-get update -qq && apt-get install -y -qq libosmesa6; \
		else \
			echo "warning: libOSMesa not found; install libosmesa6 (Debian/Ubuntu) for offscreen rendering"; \
		fi; \
	fi

clean:
	rm -rf $(VENV) out .pytest_cache

# Reproduce the shipped warm-start policy on CPU, then copy it into the package data (its card,
# uvms_gym/data/policies/warm_start.json, records the data hash, commit and CPU time):
#   round 0: expert data from 8-start multistarts, behaviour cloning + TD3 fine-tuning;
#   round 1: relabel the same tasks with 24 random starts plus the round-0 policy's start, keep the
#            best label per task, train again;
#   rounds 2-3: where the current policy's start reaches an optimum within 0.3 % of a task's best
#            label, make that the label (smooth targets on a flat optimal set), train again.
#   Expect about 32 minutes on 2 cores.
POLICY_TASKS ?= 2000
DATA := data_build/expert_$(POLICY_TASKS)
# Another platform: `make train SPEC=my_uvms.toml DISTRIBUTION=my_tasks.toml [SCENE=my_scene.toml]
# [BACKEND=ray] [POLICY_TASKS=N] [RL_STEPS=N]` runs expert data -> training -> a held-out benchmark
# (cold vs policy) for that spec; the policy lands in out/policy-<spec file stem>/.
SPEC ?=
DISTRIBUTION ?= default
SCENE ?=
BACKEND ?= process
WORKERS ?= 2
RL_STEPS ?= 0
ifneq ($(SPEC),)
NAME := $(basename $(notdir $(SPEC)))
PLATFORM := --spec $(SPEC) $(if $(SCENE),--scene $(SCENE))
train: $(STAMP)
	$(VENV)/bin/uvms-gym dataset --n $(POLICY_TASKS) --seed 1 --multistart-k 8 --workers $(WORKERS) --backend $(BACKEND) \
		$(PLATFORM) --distribution $(DISTRIBUTION) --out data_build/$(NAME)_expert_$(POLICY_TASKS).jsonl
	$(VENV)/bin/uvms-gym train --algo td3 --steps $(RL_STEPS) $(PLATFORM) --distribution $(DISTRIBUTION) \
		--bc-data data_build/$(NAME)_expert_$(POLICY_TASKS).jsonl --out out/policy-$(NAME) --seed 0
	$(VENV)/bin/uvms-gym tasks --n 200 --seed 2026 --spec $(SPEC) --distribution $(DISTRIBUTION) --out out/policy-$(NAME)/tasks_200.json
	$(VENV)/bin/uvms-gym benchmark --tasks out/policy-$(NAME)/tasks_200.json --starts cold,policy $(PLATFORM) \
		--policy out/policy-$(NAME)/warm_start --workers $(WORKERS) --backend $(BACKEND) --json out/policy-$(NAME)/benchmark.json --quiet
else
train: $(STAMP)
	$(VENV)/bin/uvms-gym dataset --n $(POLICY_TASKS) --seed 1 --multistart-k 8 --workers 2 --out $(DATA).jsonl
	$(VENV)/bin/uvms-gym train --algo td3 --bc-data $(DATA).jsonl --out out/policy-round0 --seed 0
	cp out/policy-round0/warm_start.npz out/policy-round0/warm_start.json out/policy-round0/expert_memory.npz uvms_gym/data/policies/
	$(VENV)/bin/uvms-gym dataset --n $(POLICY_TASKS) --seed 1 --multistart-k 24 --with-policy --workers 2 --out $(DATA)_k24p.jsonl
	$(VENV)/bin/uvms-gym dataset-merge $(DATA).jsonl $(DATA)_k24p.jsonl --out $(DATA)_merged.jsonl
	$(VENV)/bin/uvms-gym train --algo td3 --bc-data $(DATA)_merged.jsonl --out out/policy-round1 --seed 0
	$(VENV)/bin/uvms-gym dataset-relabel $(DATA)_merged.jsonl --out $(DATA)_relabel1.jsonl --policy out/policy-round1/warm_start
	$(VENV)/bin/uvms-gym train --algo td3 --bc-data $(DATA)_relabel1.jsonl --out out/policy-round2 --seed 0
	$(VENV)/bin/uvms-gym dataset-relabel $(DATA)_merged.jsonl --out $(DATA)_relabel2.jsonl --policy out/policy-round2/warm_start
	$(VENV)/bin/uvms-gym train --algo td3 --bc-data $(DATA)_relabel2.jsonl --out out/policy --seed 0
	cp out/policy/warm_start.npz out/policy/warm_start.json out/policy/expert_memory.npz uvms_gym/data/policies/
endif

# Regenerate the README's warm-start, path and environment-speed results (expect about 10 minutes
# on 2 cores; run it on an otherwise idle machine: the tables report wall-clock medians).
UG := $(VENV)/bin/uvms-gym
results: $(STAMP)
	$(UG) benchmark --tasks docs/results/tasks_200.json --starts cold,policy,nearest,multistart --solvers ipopt \
		--multistart-k 48 --workers 1 --repeat 3 --json docs/results/warm_200.json --quiet
	$(UG) benchmark-paths --n 50 --seed 0 --steps 50 --json docs/results/paths_50.json --quiet
	$(UG) env-speed --tasks 20 --json docs/results/env_speed.json
	$(UG) report --json docs/results/warm_200.json --readme README.md --plots docs/figures/warm --block warm
	$(UG) report --json docs/results/paths_50.json --readme README.md --plots docs/figures/paths --block paths
	$(UG) benchmark --tasks docs/results/tasks_200.json --starts cold,policy,nearest --solvers ipopt,auto --workers 1 \
		--repeat 3 --json docs/results/auto_200.json --quiet
	$(UG) report --json docs/results/auto_200.json --readme README.md --plots docs/figures/auto --block auto
	$(UG) benchmark --tasks docs/results/tasks_200.json --starts cold,policy,nearest --solvers ipopt,auto --workers 1 \
		--compiled --repeat 3 --json docs/results/warm_200_compiled.json --quiet
	$(UG) benchmark-paths --n 50 --seed 0 --steps 50 --compiled --json docs/results/paths_50_compiled.json --quiet
	$(UG) report --json docs/results/warm_200_compiled.json --readme README.md --block warm-compiled
	$(UG) report --json docs/results/paths_50_compiled.json --readme README.md --block paths-compiled

# ValveTurn-v1 RL baselines and the shipped agent (uvms_gym.train.baselines; expect about
# 2 hours on 2 cores):
#   1. PPO from scratch (valveturn_ppo.yml), seeds 0-2, 1M env steps each, 3 runs at a time,
#      evaluated every 25k steps on 20 episodes (about 80 min);
#   2. PPO with 20 expert demos (behaviour cloning, then valveturn_ppo.yml), 120k env steps, and with
#      100 demos and valveturn_ppo_finetune.yml (lower learning rate, clip 0.05, target KL, critic
#      warm-up), 60k; seeds 0-2, evaluated every 10k steps on 10 episodes (about 35 min).
# Curves -> docs/results/rl_valveturn.json (both merged), the README's `rl` block and
# docs/figures/rl/learning_curves.png. The best run of step 2 by its eval curve is evaluated on 100
# held-out seeds (from 100000) and exported pickle-free to uvms_gym/data/policies/valveturn_v1.{json,npz}
# (step 1's best is evaluated the same way and recorded as best_of_first); rl-eval re-measures the
# shipped agent.
RL_STEPS_SCRATCH ?= 1000000
RL_STEPS_BASELINE ?= 120000
RL_STEPS_FINETUNE ?= 60000
.PHONY: rl-baselines
rl-baselines: $(STAMP)
	$(UG) rl-baselines --out out/rl/scratch --steps $(RL_STEPS_SCRATCH) --seeds 0 1 2 --jobs 3 \
		--condition 0 --eval-freq 25000 --eval-episodes 20 --heldout-episodes 100 --curves-json out/rl/scratch.json
	$(UG) rl-baselines --out out/rl/demos --steps $(RL_STEPS_BASELINE) --seeds 0 1 2 --jobs 2 \
		--condition 20 \
		--condition 100:uvms_gym/train/hyperparams/valveturn_ppo_finetune.yml:$(RL_STEPS_FINETUNE) \
		--eval-freq 10000 --eval-episodes 10 --heldout-episodes 100 \
		--curves-json out/rl/demos.json --ship uvms_gym/data/policies/valveturn_v1
	$(UG) rl-merge out/rl/scratch.json out/rl/demos.json --out docs/results/rl_valveturn.json
	$(UG) report --json docs/results/rl_valveturn.json --readme README.md --plots docs/figures/rl --block rl
	$(UG) rl-eval --agent shipped --episodes 100 --seed 100000 --json out/rl/shipped_eval.json
