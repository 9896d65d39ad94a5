# Every target that may start ROS keeps DDS discovery on loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# One DDS domain per make invocation unless the caller chose one.
export ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 200 + 10 )))
export MPLBACKEND := Agg

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all venv test docs demo bench reproduce clean

all: test

$(STAMP): setup.py setup.cfg package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip 2>/dev/null || true
	$(PY) -m pip install --quiet -e '.[ros,plot,test,docs,peers]'
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q test

# The documentation site into docs/_build/html (warnings as errors, as test/test_docs.py builds it).
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -n -q -b html docs docs/_build/html

demo: $(STAMP)
	$(VENV)/bin/orbit_autonomy demo $(DEMO_ARGS)

bench: $(STAMP)
	$(VENV)/bin/orbit_autonomy bench $(BENCH_ARGS)

reproduce: $(STAMP)
	$(VENV)/bin/orbit_autonomy reproduce $(REPRODUCE_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache runs docs/_build
