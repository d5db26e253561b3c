# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast test-slow test-all lint clean compilers

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# Reinstall only when the project metadata changes.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lumenseg-demo

# One process per core (pytest-xdist); each test single-threaded.
PYTEST := OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -n 2

# The firmware tests (tests/servo/rigs/test_rig_protocol_vectors.py) compile firmware/ with the host's
# C and C++ compilers; where they are missing, Debian's gcc g++ are installed (root or sudo -n),
# else those tests are skipped with the reason.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo -n)
compilers:
	@command -v cc >/dev/null && command -v c++ >/dev/null || \
	  { command -v apt-get >/dev/null && $(SUDO) apt-get update -qq && \
	    $(SUDO) apt-get install -y -qq --no-install-recommends gcc g++ libc6-dev; } || \
	  echo "make: no C/C++ compiler could be installed: the firmware tests will be skipped"

# Everything but the slow end-to-end runs (those are `make test-slow`; CI runs both).
test: $(STAMP) compilers
	$(PYTEST) tests -m "not slow"

# The quick loop while developing: the unit tests (no end-to-end or command-line runs: a
# subprocess, marked cli by tests/conftest.py, or a command's main in-process, marked cli by hand).
test-fast: $(STAMP) compilers
	$(PYTEST) tests -m "not slow and not cli"

# The slow end-to-end runs (training, export, closed-loop experiments).
test-slow: $(STAMP)
	$(PYTEST) tests -m slow

test-all: test test-slow

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf runs/.pytest_cache
