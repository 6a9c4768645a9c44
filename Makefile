# The two commands of the README:  `make demo` (the main job) and `make test`.
# Both create the virtual environment on first use (Python 3.11, ROS 2 Jazzy wheels).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

# DDS traffic stays on this machine; a domain id of this project's own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42

.PHONY: venv kernels demo sim test ros-test bench colcon clean

$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[ros,bag,plot,test,sim]'
	$(BIN)/rrrp-dynamics compile
	touch $(STAMP)

venv: $(STAMP)

# The compiled core kernels, for the sources as they are now (after an edit: a compile with
# its progress; else a load of under a second).
kernels: $(STAMP)
	$(BIN)/rrrp-dynamics compile

demo: kernels
	$(BIN)/rrrp-dynamics demo --out demo_output
	$(BIN)/rrrp-dynamics simulate --condition 3 --speed 4 --out demo_output/twin

# The closed loop over ROS (doc/twin.md): condition 3 at speed 4 through hexapod_sim_node,
# inverse_dynamics_node, the example controller and the setpoint player, in lock-step; the
# error table of `simulate`, what the sim counted, and the difference from the offline loop.
# SIM_MODE=real_time: the sim on the wall clock at 1 kHz instead.
SIM_MODE ?= lock_step
sim: kernels
	$(BIN)/rrrp-dynamics simulate --loop ros --mode $(SIM_MODE) --condition 3 --speed 4 \
		--out sim_output

test: kernels
	$(BIN)/python -m pytest -q test

# The ROS way: colcon build and colcon test in a temporary workspace on a stand-in ROS 2
# machine (its own venv and the ros2 CLI of ../shared/ros-tools), test_ros_tools.py included.
ros-test:
	.ci/ros-test

bench: kernels
	$(BIN)/python bench/pipeline.py
	$(BIN)/python bench/batch.py --setpoints 50000
	$(BIN)/python bench/node_latency.py

colcon: $(STAMP)
	$(BIN)/pip install --quiet colcon-common-extensions
	rm -rf build install log
	. $(BIN)/activate && colcon build --packages-select rrrp_dynamics

clean:
	rm -rf build install log demo_output sim_output .pytest_cache
