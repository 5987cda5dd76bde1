# One entry point for set-up, run and test. Every target is idempotent: the virtual environment
# is rebuilt only when requirements change and the workspace only when its package files do.
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := $(CURDIR)/.venv
WS := $(CURDIR)/ros_ws
VENV_STAMP := $(VENV)/.robochlam-installed
WS_STAMP := $(WS)/install/.robochlam-built
REQS := requirements/runtime.txt requirements/dev.txt requirements/cluster.txt \
	requirements/constraints.txt
WS_INPUTS := $(wildcard robochlam_msgs/CMakeLists.txt robochlam_msgs/package.xml \
	robochlam_msgs/msg/*.msg robochlam_msgs/srv/*.srv robochlam_nodes/package.xml \
	robochlam_nodes/setup.py robochlam_nodes/setup.cfg robochlam_nodes/config/* robochlam_nodes/bin/* \
	ros_ws/src/tf2_msgs/CMakeLists.txt ros_ws/src/tf2_msgs/package.xml \
	ros_ws/src/tf2_msgs/msg/*.msg ros_ws/src/tf2_msgs/srv/*.srv \
	robochlam_nodes/robochlam_nodes/nodes/__init__.py)
# Run every command inside the project environment: the venv, then the workspace overlay.
IN_ENV := source $(VENV)/bin/activate && source $(WS)/install/setup.bash &&

.PHONY: help setup run test test-fast lint bench lock clean firmware firmware-setup firmware-build

help:
	@echo "make run    set up, then bring the graph up on the virtual rig (or: scripts/robochlam run)"
	@echo "make test   set up, then lint, type-check and run the whole test suite"
	@echo "make test-fast   set up, then the unit tests without the slow ones (the edit loop)"
	@echo "make bench  set up, then run the benchmarks under bench/"

STAGE := $(CURDIR)/scripts/setup-stage

$(VENV_STAMP): $(REQS)
	@test -x $(VENV)/bin/python || $(STAGE) "Python virtual environment (.venv)" $(PYTHON) -m venv $(VENV)
	@$(STAGE) "Python packages (requirements/constraints.txt)" \
		$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check \
		-r requirements/runtime.txt -r requirements/dev.txt -r requirements/cluster.txt \
		-c requirements/constraints.txt
	@touch $@

# install/robochlam_nodes/bin holds only bin/robochlam, linked anew by every build: a workspace
# built before the executables moved to lib/robochlam_nodes has console scripts there, which
# colcon would refuse to replace by the link.
$(WS_STAMP): $(VENV_STAMP) $(WS_INPUTS)
	@rm -rf $(WS)/install/robochlam_nodes/bin
	@source $(VENV)/bin/activate && cd $(WS) && \
		AMENT_PREFIX_PATH=$(VENV) CMAKE_PREFIX_PATH=$(VENV) \
		$(STAGE) "colcon workspace (robochlam_msgs, tf2_msgs, robochlam_nodes)" bash -c \
		'colcon --log-level error build --symlink-install > colcon-build.out 2>&1 \
		|| { cat colcon-build.out; exit 1; }'
	@touch $@

# The firmware is built when its toolchain is there (`make firmware` installs it as root).
firmware-build:
	@if ! firmware/setup.sh --check; then \
		echo "[robochlam setup] firmware: skipped, the AVR toolchain or simavr is missing" \
			"(make firmware installs them as root; firmware/README.md)" >&2; \
	elif ! $(MAKE) -s -q -C firmware all 2>/dev/null; then \
		$(STAGE) "firmware (AVR images and simavr harnesses)" $(MAKE) -s -C firmware all; \
	fi

setup: $(WS_STAMP) firmware-build

# ARGS passes options through: make run ARGS="--duration 10". For a clean exit code on Ctrl-C
# use scripts/robochlam run (make itself reports an interrupt as an error).
run: setup
	@$(IN_ENV) exec robochlam run $(ARGS)

lint: setup
	$(IN_ENV) ruff check .
	$(IN_ENV) mypy

# Firmware (firmware/README.md): the AVR toolchain and simavr from Debian packages, installed
# when missing and possible (root); without them the firmware tests skip and say why.
firmware-setup:
	firmware/setup.sh --if-possible
firmware: firmware-setup
	if firmware/setup.sh --check; then $(MAKE) -C firmware all size; fi

# The fast tier: the unit tests without the slow ones (no ROS process, no DDS), for the edit loop,
# over PYTEST_WORKERS pytest-xdist workers as the unit pass of `make test`.
test-fast: setup
	$(IN_ENV) python -m pytest tests/unit -m "not slow and not ros" -q \
		-n $(PYTEST_WORKERS) --dist loadscope $(PYTEST_ARGS)

# The whole suite in three passes, all always run: the unit tier (`-m "not ros"`: no ROS
# process, CPU-bound and independent) and the in-process node tests (`node`) over
# PYTEST_WORKERS pytest-xdist processes; then the tiers that start ROS processes (graph, bag)
# over PYTEST_ROS_WORKERS (those tests mostly wait on real time: actuation, sweeps, restarts);
# then the tests that need the machine to themselves (`alone`: the firmware in simavr, which
# keeps real time only with a core to spare, and the tests that load the cores on purpose) one
# at a time. Each worker holds a ROS domain of its own (tests/domain_lock.py) and takes whole
# modules (a module's shared graph is built once). pytest exits 5 when a pass collected
# nothing: that fails only when every pass did (PYTEST_ARGS naming a few tests of one tier).
PYTEST_WORKERS ?= 2
PYTEST_ROS_WORKERS ?= 2
test: lint firmware
	$(IN_ENV) unit=0; ros=0; alone=0; \
	python -m pytest -n $(PYTEST_WORKERS) --dist loadscope -m "not ros or node" $(PYTEST_ARGS) \
		|| unit=$$?; \
	python -m pytest -n $(PYTEST_ROS_WORKERS) --dist loadscope -m "ros and not node and not alone" \
		$(PYTEST_ARGS) || ros=$$?; \
	python -m pytest -p no:xdist -m "alone" $(PYTEST_ARGS) || alone=$$?; \
	for rc in $$unit $$ros $$alone; do [ $$rc -eq 0 ] || [ $$rc -eq 5 ] || exit $$rc; done; \
	if [ $$unit -eq 5 ] && [ $$ros -eq 5 ] && [ $$alone -eq 5 ]; then \
		echo "ERROR: pytest collected no tests" >&2; exit 5; fi

BENCH_STAMP := $(VENV)/.robochlam-bench-installed
$(BENCH_STAMP): $(VENV_STAMP) requirements/bench.txt
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check \
		-r requirements/bench.txt -c requirements/constraints.txt
	@touch $@

# ARGS selects one benchmark and its options: make bench ARGS="model --quick"
bench: setup $(BENCH_STAMP)
	$(IN_ENV) robochlam bench $(or $(ARGS),all)

lock: $(VENV_STAMP)
	( echo "# Exact versions of every package in the environment (pip constraints). Regenerate with: make lock"; \
	  $(VENV)/bin/python -m pip freeze --exclude-editable ) > requirements/constraints.txt

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log $(WS)/colcon-build.out
