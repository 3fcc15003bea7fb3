VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-done

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	VENV=$(VENV) scripts/setup.sh
	touch $(STAMP)

# Main job on the twin (no robot, no GPU).
demo: setup
	$(VENV)/bin/deploy robot info --robot xarm7 --hand leap
	$(VENV)/bin/deploy twin --robot xarm7 --hand leap --object cylinder --out runs/twin

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) bench/kinematics.py
	$(PY) bench/twin.py
	$(PY) bench/bus.py

clean:
	rm -rf $(VENV) build *.egg-info
