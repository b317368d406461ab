# fibrewrap: `make demo` runs the ankle drawer demo, `make test` runs the whole test suite.
# Both create .venv (python3 -m venv) when it is missing and install the package into it.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# The IPOPT comparison back end (extra `ipopt`, cyipopt) builds only where the system
# IPOPT is installed (Debian: coinor-libipopt-dev pkg-config liblapack-dev libblas-dev, as .ci/run does).
# The opensim extra (OpenSim's kinematics and ligaments, for the from-opensim tests) is a wheel
# on the package registry; where it cannot be installed, the tests that need it are skipped.
TEST_EXTRAS := test$(shell pkg-config --exists ipopt 2>/dev/null && echo ,ipopt)
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test lint format bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

demo: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[demo]"
	$(BIN)/fibrewrap demo

test: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[$(TEST_EXTRAS),opensim]" || \
	  { echo "make: the opensim extra cannot be installed here: its tests are skipped"; \
	    $(BIN)/python -m pip install -q -e ".[$(TEST_EXTRAS)]"; }
	$(MAKE) lint
	$(BIN)/python -m pytest

lint: $(BIN)/python
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples

format: $(BIN)/python
	$(BIN)/ruff check --fix src tests benchmarks examples
	$(BIN)/ruff format src tests benchmarks examples

bench: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[bench$(shell pkg-config --exists ipopt 2>/dev/null && echo ,ipopt)]"
	$(BIN)/python benchmarks/solver.py
	$(BIN)/python benchmarks/scale.py
	$(BIN)/python benchmarks/demo.py
	$(BIN)/python benchmarks/spheretrees.py
	$(BIN)/python benchmarks/knee.py
	$(BIN)/python benchmarks/sweep.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache .ruff_cache
