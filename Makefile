# Every target bootstraps its own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: venv test test-fast demo bench repro lint clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The whole suite: unit tests, protocol tests and end-to-end flights over UDP.
# pytest exit code 5 (no tests collected) is a failure, not a pass.
test: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m pytest -q -p no:cacheprovider; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

test-fast: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m pytest -q -m "not e2e and not slow"

# The main job: the bundled sim and the daemon fly the paper scenario with gusts over UDP.
demo: $(STAMP)
	MAVLINK20=1 $(BIN)/python -m fc_companion.demo --out $(OUT)/demo

repro: $(STAMP)
	MAVLINK20=1 $(BIN)/fc-companion repro --json $(OUT)/repro.json --plots $(OUT)/plots

bench: $(STAMP)
	MAVLINK20=1 $(BIN)/fc-companion bench --json $(OUT)/bench.json

lint: $(STAMP)
	$(BIN)/hadolint Dockerfile

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
