# Two commands do all set-up: `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
BOOT_PYTHON ?= python3

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export MPLBACKEND := Agg

.PHONY: setup test demo bench fuzz lint clean

$(STAMP): requirements.lock setup.py setup.cfg
	test -x $(PY) || $(BOOT_PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --use-pep517 -e .
	touch $(STAMP)

setup: $(STAMP)

test: setup
	sh .ci/install-browser
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-61} $(PY) -m pytest -q -p no:cacheprovider test

demo: setup
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-62} $(VENV)/bin/beam-comfort demo --out out/demo

bench: setup
	ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-63} $(PY) bench/run_all.py

fuzz: setup
	HYPOTHESIS_PROFILE=explore $(PY) -m pytest -q -p no:cacheprovider test/test_fuzz.py

lint: setup
	$(VENV)/bin/ruff check beam_comfort_ros test bench

clean:
	rm -rf $(VENV) out build install log
