# `make test` sets up its own environment (Python >= 3.12 in .venv) on a fresh machine, then runs the suite.
# `make demo` sets up the same environment (sim extras only, if `make test` has not run) and runs the main
# job: Kitchen demos from the scripted expert, lerobot-train, lerobot-eval, success rate and latency.

VENV ?= .venv
PY := $(VENV)/bin/python
EXTRAS ?= test

# A Python >= 3.12: $PYTHON if set, else 3.12 (the tested version) from PATH or pyenv, else anything newer.
define find_python
pyenvs="$$(pyenv root 2>/dev/null || echo $$HOME/.pyenv)/versions"; \
for c in "$${PYTHON:-}" python3.12 $$(ls -d $$pyenvs/3.12*/bin/python3 2>/dev/null | sort -rV) \
    python3.13 $$(ls -d $$pyenvs/3.1[3-9]*/bin/python3 2>/dev/null | sort -rV) python3; do \
  [ -n "$$c" ] || continue; \
  if command -v "$$c" >/dev/null 2>&1 && "$$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then \
    echo "$$c"; exit 0; fi; \
done; echo "No Python >= 3.12 found: install one (LeRobot 0.6 needs it) or set PYTHON=/path/to/python3.12" >&2; exit 1
endef

.PHONY: test env demo gpu-bundle clean

# One stamp per extras set: `.installed-test` (what the suite needs), `.installed-sim` (the demo's).
$(VENV)/.installed-%: pyproject.toml
	@set -e; py=$$($(find_python)); echo "Using $$py ($$($$py --version))"; \
	[ -x $(PY) ] || $$py -m venv $(VENV); \
	$(PY) -m pip install --quiet --upgrade pip; \
	$(PY) -m pip install --progress-bar off -e ".[$*]"; \
	touch $@

env: $(VENV)/.installed-$(EXTRAS)

test: env
	$(PY) -m ruff check .
	HF_HUB_OFFLINE=1 $(PY) -m pytest -q

demo: $(VENV)/.installed-sim
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" bash examples/demo.sh

# What benchmarks/gpu_suite.sh installs on a GPU machine without network (.gpu/, about 55 MB).
gpu-bundle: $(VENV)/.installed-$(EXTRAS)
	$(PY) benchmarks/gpu_bundle.py

clean:
	rm -rf $(VENV) .pytest_cache
