# Two commands set everything up on a fresh Debian machine with Python 3.11:
#   make run    creates .venv, installs, runs the simulated pod on the nominal scenario
#   make test   creates .venv if missing, runs the whole suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test lint bench bench-nav bench-bms bench-perf clean kernel-test

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11+ needed"'
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || { \
	  echo "python3 -m venv failed: on Debian run 'apt-get install python3-venv'"; exit 1; }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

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
	$(PY) -m bench.bms_bench

bench-perf: $(STAMP)
	$(PY) -m bench.perf_bench

clean:
	rm -rf $(VENV) runs bench-results .pytest_cache .ruff_cache *.egg-info
