# ROS-TMS task management workspace.
#   make demo   set up if needed, then run the paper's two fetch experiments in simulation
#   make test   set up if needed, then run the whole suite
#   make setup  apt packages, .venv with pinned PyPI packages, catkin_make (idempotent)
#   make bench  benchmarks, printed as a table
#   make faults the fault, fuzz and load suites at full counts, then their figures as a table
SHELL := /bin/bash
WS := $(CURDIR)
VENV := $(WS)/.venv
STAMPS := $(VENV)/.stamps
CMAKE_ARGS := $(shell grep -v '^\s*\#' catkin_config/cmake_args)
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' -not -name CMakeLists.txt -o -type f -name CMakeLists.txt -not -path src/CMakeLists.txt)
ENV := source catkin_config/env.sh &&

.PHONY: setup test bench faults demo lint clean

setup: $(STAMPS)/apt $(STAMPS)/pip devel/.tms_built

$(STAMPS)/apt: catkin_config/apt-packages.txt catkin_config/install_apt.sh
	catkin_config/install_apt.sh
	@mkdir -p $(STAMPS) && touch $@

# a stamp, not .venv/bin/python: that is a symlink, and make (and touch) would follow it
$(STAMPS)/venv: $(STAMPS)/apt
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	@touch $@

$(STAMPS)/pip: catkin_config/requirements.txt $(STAMPS)/venv
	$(VENV)/bin/python -m pip install -q --disable-pip-version-check -r catkin_config/requirements.txt
	@mkdir -p $(STAMPS) && touch $@

devel/.tms_built: $(SRC_FILES) catkin_config/cmake_args $(STAMPS)/apt
	env -u PYTHONPATH -u CMAKE_PREFIX_PATH bash -c 'source /opt/ros/*/setup.bash 2>/dev/null; PATH=/usr/bin:$$PATH catkin_make --source src $(CMAKE_ARGS) >build.log 2>&1 || { tail -40 build.log; exit 1; }'
	@rm -f build.log
	@touch $@

# each worker process runs whole modules (their fixtures are module-scoped) against a roscore of
# its own; TEST_WORKERS=1 runs the suite in one process, in file order
TEST_WORKERS ?= 2

test: setup
	$(ENV) python -m pytest tests -p no:cacheprovider -q $(if $(filter 1,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

bench: setup
	$(ENV) python tests/bench/bench_ts.py
	$(ENV) python tests/bench/bench_sim.py
	$(ENV) python tests/bench/bench_bag.py
	$(ENV) python tests/bench/bench_scale.py
	$(ENV) python tests/bench/bench_cancel.py

FIGURES := $(WS)/build/faults.jsonl

faults: setup
	@rm -f $(FIGURES)
	$(ENV) TMS_FULL=1 TMS_FIGURES=$(FIGURES) python -m pytest tests -p no:cacheprovider -q -m "faults or fuzz or load" --timeout 900; \
	  rc=$$?; python tests/bench/faults_table.py $(FIGURES); exit $$rc

demo: setup
	$(ENV) rosrun tms_bringup demo

lint: setup
	$(ENV) ruff check src tests src/*/scripts/*

clean:
	rm -rf build devel $(VENV) src/CMakeLists.txt
