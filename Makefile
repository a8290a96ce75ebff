# scopepilot: every target sets itself up on a fresh machine (virtual environment in .venv).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# Stamps are rebuilt whenever pyproject.toml changes. The demo needs the package and the render
# extra (MuJoCo); the tests also need the test extra (roboticstoolbox, ray, ultralytics + torch:
# a large install).
CORE   := $(VENV)/.installed-render
STAMP  := $(VENV)/.installed-test
# The operator console is tested in a real headless browser: Debian's chromium and its driver
# (never a driver download). Installed with apt-get when missing (CI runs as root).
BROWSER := /usr/bin/chromedriver

.PHONY: install demo demo-real test bench eval-detector clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(CORE): pyproject.toml | $(VENV)/bin/python
	$(BIN)/python -m pip install -q -e '.[render]'
	touch $@

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@

$(BROWSER):
	@command -v apt-get >/dev/null || { echo "install chromium and chromium-driver (Debian) for the console's browser test"; exit 1; }
	(apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 || (apt-get update -q >/dev/null && apt-get install -y -q chromium chromium-driver >/dev/null))

install: $(STAMP)

## demo: scenario IV-D on the simulated UR3, on geometric truth and through the rendered view with the
## shipped detector; writes runs/demo (video, figures, metrics, report.html) and prints the report path
demo: $(CORE)
	$(BIN)/scopepilot demo --scenario IV-D --robot ur3 --out runs/demo

## demo-real: the perception on real frames: video v07 of m2cai16-tool-locations (not trained on) as a
## stop-motion clip through `track` with the default (real-trained) detector, scored against its boxes;
## writes runs/real-demo (annotated video, stills, mosaic.png, figures, index.html; CC BY-NC-SA 4.0 like the frames)
M2CAI16 ?= ../shared/data/m2cai16-tool-locations
demo-real: $(CORE)
	$(BIN)/scopepilot real-demo --frames $(M2CAI16) --video v07 --labels $(M2CAI16)/Annotations --out runs/real-demo

## test: install what the tests need and run them
test: $(STAMP) $(BROWSER)
	$(BIN)/python -m pytest

## bench: speed figures (controller step, IK against roboticstoolbox, simulation real-time factor)
bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

## eval-detector: render the three held-out sets of the model card (once, into runs/) and score the
## shipped detector on them: mAP50 as Ultralytics validates (class-wise), one class per box and agnostic, Algorithm B tip error (runs/eval_detector.json)
eval-detector: $(CORE)
	$(BIN)/python benchmarks/eval_detector.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
