# Thin wrapper over the Python entry points and pytest; parameters live in Python.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
BOARD  ?= ulx3s-25f
# pytest-xdist: one worker per core; tests that share a bench build or a bitstream stay on one
# worker (tests/conftest.py). JOBS=0 runs in one process.
JOBS   ?= auto
XDIST  := -n $(JOBS) --dist loadgroup

.PHONY: install test test-fast sim bitstream find bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## every test: unit tests, cocotb benches under Verilator, both bitstreams as synthesis tests
test: install
	$(PY) -m pytest $(XDIST) --durations=20

## the edit loop: every test but the cocotb benches, the bitstreams and the slow studies
test-fast: install
	$(PY) -m pytest $(XDIST) -m "not synthesis and not cocotb and not slow"

## only the cocotb testbenches
sim: install
	$(PY) -m pytest $(XDIST) -m cocotb

## one bitstream and its report: make bitstream BOARD=ulx3s-25f | icehx8k-evn [VARIANT=instrument | selftest]
VARIANT ?= bringup
bitstream: install
	$(PY) -m hdl.build $(BOARD) --variant $(VARIANT)

## a whole north find (coarse + east-west fine) against the twin: make find [ARGS="--seed 3 --json"]
find: install
	$(VENV)/bin/nf-host find --sim $(ARGS)

## the benchmark report (paper reproduction, targets, gateware, speed) in bench/results/ (not in
## make test; about an hour on 2 cores, with both boards' instrument and self-test bitstreams):
## make bench [ARGS="--quick" | ARGS="--make-test-log FILE" | ARGS="--only-gateware"]
bench: install
	$(PY) -m bench --build-instrument $(ARGS)

clean:
	rm -rf build
