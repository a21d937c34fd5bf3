# Every target bootstraps its own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out
# Exact pins of every package (dependencies of dependencies included) that `make venv` installs:
# pyproject.toml keeps the ranges for users; `make lock` refreshes the pins, `make check-lock`
# (and tests/test_lock.py) checks that the venv is exactly the lock.
LOCK   := constraints.txt
EXTRAS := test,ray,mavproxy,bench
# MAVProxy, the router of the tests behind a router: installed without its declared dependencies
# (they pull its GUI: wxPython, opencv, vtk); what it needs to route is the mavproxy extra. Pinned
# here and in the lock.
MAVPROXY := MAVProxy==1.8.75

.PHONY: venv test test-fast test-sitl demo bench bench-compare repro lint clean lock check-lock

venv: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c $(LOCK) -e '.[$(EXTRAS)]'
	$(BIN)/python -m pip install --quiet --no-deps -c $(LOCK) '$(MAVPROXY)'
	touch $(STAMP)

# Resolve pyproject.toml's ranges afresh in a scratch venv and pin what it installed.
lock:
	rm -rf .lock-venv && $(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e '.[$(EXTRAS)]'
	.lock-venv/bin/python -m pip install --quiet --no-deps '$(MAVPROXY)'
	{ echo "# make lock: pip freeze of a fresh venv with .[$(EXTRAS)] and $(MAVPROXY) --no-deps ($$(.lock-venv/bin/python -V), $$(uname -m))"; \
	  .lock-venv/bin/python -m pip freeze --exclude-editable; } > $(LOCK).tmp && mv $(LOCK).tmp $(LOCK)
	rm -rf .lock-venv

check-lock: $(STAMP)
	grep -v '^#' $(LOCK) > $(VENV)/.lock-pins
	$(BIN)/python -m pip freeze --exclude-editable | diff -u --label $(LOCK) --label "pip freeze" $(VENV)/.lock-pins - \
	  && echo "$(VENV) matches $(LOCK)"

# The whole suite: unit tests, protocol tests and end-to-end flights over UDP, on TEST_WORKERS
# pytest-xdist workers (most of the suite waits on real-time flights and SITL boots: on two workers the
# 2-core machine's CPU was busy 53 % of the suite's 15 min, so a third worker uses what the flights leave
# idle; the docker tests stay together on one worker). pytest exit code 5 (no tests collected) is a
# failure, not a pass. The sim's numba kernels and the in-process controller's are compiled (or loaded)
# once first, side by side, rather than by each worker.
TEST_WORKERS ?= 3
test: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m fc_sim.warmup & sim=$$!; $(BIN)/python -m fc_companion.warmup; rc=$$?; \
	  wait $$sim && [ $$rc -eq 0 ]
	MAVLINK20=1 $(BIN)/python -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) --dist loadgroup; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

# Only the tests that fly real PX4 / ArduPilot SITL builds (README: SITL builds); a build that is
# not found fails them here (FC_REQUIRE_SITL=1) instead of skipping.
test-sitl: $(STAMP)
	FC_REQUIRE_SITL=1 MAVLINK20=1 $(BIN)/python -m pytest -q -p no:cacheprovider -m sitl; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no SITL tests: failing" >&2; exit 1; fi; exit $$rc

test-fast: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m pytest -q -m "not e2e and not slow"

# The main job: the bundled sim and the daemon fly the paper scenario with gusts over UDP.
demo: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m fc_companion.demo --out $(OUT)/demo

repro: $(STAMP)
	MAVLINK20=1 $(BIN)/fc-companion repro --json $(OUT)/repro.json --plots $(OUT)/plots

bench: $(STAMP)
	MAVLINK20=1 $(BIN)/fc-companion bench --json $(OUT)/bench.json

# fc-companion bench's figures of two commits side by side, on this machine, in one command (asv:
# asv.conf.json, benchmarks/, docs/benchmarks.md). Each commit is installed into asv's own virtualenv
# (.asv/env, with this checkout's pins) and its own `fc-companion bench --json` is run RUNS times,
# interleaved between the commits (each figure the median of its RUNS runs; logs and JSON in
# .asv/bench/<session>/<commit>/); the table marks a figure FACTOR times worse with "+", and the
# command exits 1 when any is.
BASE   ?=
HEAD   ?= HEAD
FACTOR ?= 1.1
RUNS   ?= 1
bench-compare: $(STAMP)
	@test -n "$(BASE)" || { echo "usage: make bench-compare BASE=<rev> [HEAD=<rev>] [FACTOR=1.1] [RUNS=1]" >&2; exit 2; }
	$(BIN)/asv machine --yes > /dev/null
	FC_ASV_SESSION=$$(date +%Y%m%d-%H%M%S) $(BIN)/asv continuous --factor $(FACTOR) --no-only-changed \
	  -a rounds=$(RUNS) --interleave-rounds $(BASE) $(HEAD)

lint: $(STAMP)
	$(BIN)/hadolint Dockerfile

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .lock-venv .asv
