# Two entry points, both from a clean clone: `make demo` and `make test`.
# Each creates .venv if missing and installs the package (CPU torch first).

VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTHON ?= python3
export MUJOCO_GL ?= osmesa

.PHONY: demo test lint format system-deps clean train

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

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch==2.13.0 first: it is the CPU build; an unpinned torch would pull a CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e ".[dev]"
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

# Reproduce the shipped warm-start policy (expert data, behaviour cloning + TD3 fine-tuning on CPU),
# then copy it into the package data. See the card (uvms_gym/data/policies/warm_start.json) for its CPU time.
POLICY_TASKS ?= 2000
train: $(STAMP)
	$(VENV)/bin/uvms-gym dataset --n $(POLICY_TASKS) --seed 1 --multistart-k 8 --workers 2 --out data_build/expert_$(POLICY_TASKS).jsonl
	$(VENV)/bin/uvms-gym train --algo td3 --bc-data data_build/expert_$(POLICY_TASKS).jsonl --out out/policy --seed 0
	cp out/policy/warm_start.npz out/policy/warm_start.json out/policy/expert_memory.npz uvms_gym/data/policies/
