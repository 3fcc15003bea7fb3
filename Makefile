VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-done

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	VENV=$(VENV) scripts/setup.sh
	touch $(STAMP)

# Main job on the twin (no robot, no GPU): twin depth -> perception -> the
# T(R,O) grasp model -> motion grasps, lifts and holds a cylinder, recorded to
# MCAP; then the log's summary. The run ends at the motion node's verdict (at
# most 60 s of simulated time) and the exit status says whether it lifted.
demo: setup
	$(VENV)/bin/deploy robot info --robot xarm7 --hand leap
	$(VENV)/bin/deploy run --graph configs/graphs/twin_tro_grasp.yaml --duration 60 --log runs/demo/run.mcap; \
	  status=$$?; $(VENV)/bin/deploy log info runs/demo/run.mcap; exit $$status

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) bench/kinematics.py
	$(PY) bench/twin.py
	$(PY) bench/bus.py
	$(PY) bench/motion.py
	$(PY) bench/perception.py
	$(PY) bench/drivers.py
	$(PY) bench/grasp_latency.py

clean:
	rm -rf $(VENV) build *.egg-info
