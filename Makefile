# compliance_planner: set-up, demo and tests on a fresh machine.
#   make demo   the main job on the bundled default
#   make test   every test, linters included
# Both create or reuse .venv/ with the pinned dependencies (requirements.txt, held to the locked
# set of constraints.txt) and this package installed (a plain, non-editable install, so that data_files such as config/ and the ament index
# marker land in .venv/share/: an editable install misses them). Sources changed? make
# reinstalls.

PYTHON ?= python3
VENV := $(CURDIR)/.venv
BIN := $(VENV)/bin
PKG_SOURCES := $(shell find compliance_planner config msg_schemas resource -type f -not -name '*.pyc' 2>/dev/null) setup.py setup.cfg package.xml

# DDS never leaves this machine: loopback + shared memory only, localhost discovery, own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export FASTDDS_DEFAULT_PROFILES_FILE := $(CURDIR)/config/fastdds_loopback.xml
export FASTRTPS_DEFAULT_PROFILES_FILE := $(CURDIR)/config/fastdds_loopback.xml
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export ROS_PYTHON_CHECK_FIELDS := 1
export AMENT_PREFIX_PATH := $(VENV)
# its own domain whatever the shell exports (a hand stack's ROS_DOMAIN_ID=0 is not joined);
# choose one on the command line: make demo ROS_DOMAIN_ID=42
override ROS_DOMAIN_ID := $(if $(filter command line,$(origin ROS_DOMAIN_ID)),$(ROS_DOMAIN_ID),$(shell echo $$(( $$$$ % 80 + 20 ))))
export ROS_DOMAIN_ID

.PHONY: all venv demo test test-fast bench fuzz-long soak lock clean

# plain make: the set-up alone (.venv, the package reinstalled when a source changed)
all: venv

$(BIN)/python:
	@$(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); echo 'make: $(PYTHON) -m venv failed: on' \
	  'Debian and Ubuntu it needs the python3-venv package (sudo apt install python3-venv)' >&2; \
	  exit 1; }

$(VENV)/.deps-stamp: requirements.txt constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade 'pip>=24' -c constraints.txt
	$(BIN)/python -m pip install --quiet -r requirements.txt -c constraints.txt
	touch $@

$(VENV)/.pkg-stamp: $(VENV)/.deps-stamp $(PKG_SOURCES)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation --force-reinstall .
	rm -rf build *.egg-info
	touch $@

venv: $(VENV)/.pkg-stamp

demo: venv
	$(BIN)/python -m compliance_planner.demo --domain-id $(ROS_DOMAIN_ID)

test: venv
	$(BIN)/python -m pytest -q

test-fast: venv
	$(BIN)/python -m pytest -q -m 'not linter and not slow'

bench: venv
	$(BIN)/python bench/bench_plan.py
	$(BIN)/python bench/bench_gains.py
	$(BIN)/python bench/bench_replay.py
	$(BIN)/python bench/bench_node.py

# long runs, documented in README "Reliability" (not in CI)
fuzz-long: venv
	$(BIN)/python bench/fuzz_long.py --examples 100000 --node-examples 10000 --chunk 10000

soak: venv
	$(BIN)/python bench/soak.py

# after a change of requirements.txt: install it without the old lock, then write the new lock
# (constraints.txt keeps its comment lines)
# resolved afresh in a venv of its own (a package dropped from requirements.txt leaves the
# lock, and what the pins pull in moves to what the registry holds now), then .venv rebuilt
LOCK_VENV := $(CURDIR)/.venv-lock
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet --upgrade 'pip>=24'
	$(LOCK_VENV)/bin/python -m pip install --quiet -r requirements.txt
	{ grep '^#' constraints.txt; \
	  $(LOCK_VENV)/bin/python -m pip freeze --all | LC_ALL=C sort -f; \
	} > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf $(LOCK_VENV) $(VENV)
	$(MAKE) venv

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
