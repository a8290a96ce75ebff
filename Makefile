# scopepilot: every target sets itself up on a fresh machine (virtual environment in .venv).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# Extras the test suite needs; the stamp is rebuilt whenever pyproject.toml changes.
EXTRAS ?= test
STAMP  := $(VENV)/.installed-$(EXTRAS)

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[$(EXTRAS)]'
	touch $@

install: $(STAMP)

## demo: run the default closed-loop simulation (scenario IV-D, simulated UR3) and print the report path
demo: $(STAMP)
	$(BIN)/scopepilot simulate --scenario IV-D --robot ur3 --out runs/demo

## test: install what the tests need and run them
test: $(STAMP)
	$(BIN)/python -m pytest

## bench: speed figures (controller step, IK against roboticstoolbox, simulation real-time factor)
bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
