# Two commands set everything up on a fresh Debian machine with Python 3.11:
#   make run    creates .venv, installs, runs the simulated pod on the nominal scenario
#   make test   creates .venv if missing, runs the whole suite
# Every install takes the exact versions of requirements.lock (CI tested those): pip reads
# it as a constraints file, also inside the isolated build of the package itself.
# Refresh it with `make lock` after changing a dependency in pyproject.toml.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock
PIP := PIP_CONSTRAINT=$(CURDIR)/$(LOCK) PIP_DISABLE_PIP_VERSION_CHECK=1 $(PY) -m pip

.PHONY: run test lint lock bench bench-nav bench-bms bench-perf clean kernel-test

$(STAMP): pyproject.toml $(LOCK)
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11+ needed"'
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || { \
	  echo "python3 -m venv failed: on Debian run 'apt-get install python3-venv'"; exit 1; }
	$(PIP) install -q --upgrade pip setuptools wheel
	$(PIP) install -q -e '.[dev]'
	@touch $(STAMP)

# newest releases that satisfy pyproject.toml, resolved in a scratch venv, pinned with ==
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install -q --upgrade pip setuptools wheel
	.lock-venv/bin/python -m pip install -q '.[dev,bench]'
	{ echo "# Exact versions CI tested; make installs with these. Refresh: make lock"; \
	  .lock-venv/bin/python -m pip freeze --all | grep -v '^pod-runtime[= @]' | LC_ALL=C sort -f; \
	} > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf .lock-venv build
	@echo "$(LOCK) refreshed; run make test, then commit it"

run: $(STAMP)
	$(VENV)/bin/hil-run --backend sim --scenario nominal

test: $(STAMP)
	$(PY) -m ruff check .
	$(VENV)/bin/lint-imports
	$(PY) -m pytest

# boots a Linux kernel in a VM (virtme-ng; TCG without KVM) and runs tests/kernel there:
# SocketCAN on vcan, i2c-dev on i2c-stub, hybrid mode on vcan0 (docs/kernel_test.md)
kernel-test: $(STAMP)
	bash kernel_test/run.sh

bench: bench-nav bench-bms bench-perf

bench-nav: $(STAMP)
	$(PY) -m bench.nav_bench

bench-bms: $(STAMP)
	$(PIP) install -q -e '.[dev,bench]'
	$(PY) -m bench.bms_bench

bench-perf: $(STAMP)
	$(PY) -m bench.perf_bench

clean:
	rm -rf $(VENV) .lock-venv runs bench-results .pytest_cache .ruff_cache *.egg-info
