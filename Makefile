# Two entry points, both from a clean clone: `make demo` and `make test`.
# Each creates .venv if missing and installs the package (CPU torch first).

VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTHON ?= python3
export MUJOCO_GL ?= osmesa

.PHONY: demo test lint format system-deps clean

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
