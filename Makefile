# depthcast: two commands do all set-up on a fresh machine (Linux x86_64, CPython 3.11, git):
#   make repro   build .venv from environment.lock if missing or stale, then `dvc repro`
#   make test    build the same .venv, then run the test suite
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
# stamps: .venv holds exactly environment.lock; then also depthcast (editable) and its kernel
LOCKED := $(VENV)/.lock-installed
READY  := $(VENV)/.package-installed

.PHONY: venv repro test bench lock clean-venv

venv: $(READY)

# A changed lock rebuilds the venv from scratch, so nothing outside the lock survives in it.
$(LOCKED): environment.lock
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r environment.lock
	touch $@

$(READY): $(LOCKED) pyproject.toml
	$(BIN)/python -m pip install --quiet --no-build-isolation --no-deps -e .
	$(BIN)/python -m depthcast kernel
	touch $@

params.yaml:
	$(BIN)/python -m depthcast params --preset cpu

# the stages call `python`: the venv's, first on PATH
repro: venv params.yaml
	PATH="$(abspath $(BIN)):$$PATH" $(BIN)/dvc repro

test: venv
	$(BIN)/python -m pytest

bench: venv
	$(BIN)/python -m depthcast bench depth_metrics

# Regenerate environment.lock from requirements.in (needs the package registries).
lock:
	$(PYTHON) -m venv /tmp/depthcast-lock-venv
	/tmp/depthcast-lock-venv/bin/python -m pip install --quiet pip-tools
	/tmp/depthcast-lock-venv/bin/pip-compile --generate-hashes --allow-unsafe --strip-extras \
	  --no-emit-index-url --no-emit-find-links -o environment.lock requirements.in

clean-venv:
	rm -rf $(VENV)
