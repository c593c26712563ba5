# OCR safety filter. `make help` lists the targets; each one installs the venv first if needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ARTIFACTS ?= artifacts

.DEFAULT_GOAL := help
.PHONY: help install data train calibrate export sim test test-full bench lint clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  \033[36m%-10s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first, so nothing below pulls a CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev,log,bench,robot]"
	$(PY) -m pip install --quiet --no-deps playground==0.2.0
	touch $(STAMP)

install: $(STAMP) ## create .venv with torch (CPU) and the project with its dev extras

data: $(STAMP) ## generate the default grid store under $(ARTIFACTS)/grids (resumable)
	$(PY) -m data.generate paths.artifacts=$(ARTIFACTS)

train: data ## the main job: generate the default data set if missing, train, calibrate, export
	$(PY) train.py paths.artifacts=$(ARTIFACTS)
	$(PY) -m calibration paths.artifacts=$(ARTIFACTS)
	$(PY) -m export paths.artifacts=$(ARTIFACTS)
	@echo "data:        $(ARTIFACTS)/grids"
	@echo "model:       $(ARTIFACTS)/model/best.ckpt"
	@echo "calibration: $(ARTIFACTS)/calibration/report.md"
	@echo "deployable:  $(ARTIFACTS)/export/ocr_vn.onnx"

calibrate: $(STAMP) ## calibrate the trained model: delta for each eps, report and figures
	$(PY) -m calibration paths.artifacts=$(ARTIFACTS)

export: $(STAMP) ## export the calibrated model to $(ARTIFACTS)/export/ocr_vn.onnx (self-checked)
	$(PY) -m export paths.artifacts=$(ARTIFACTS)

sim: $(STAMP) ## the MuJoCo benchmark of the exported filter (paper Table III), resumable
	$(PY) -m sim.benchmark paths.artifacts=$(ARTIFACTS)

test: $(STAMP) ## the fast test suite (under 10 minutes on 2 cores)
	$(PY) -m pytest -m "not slow" -q

test-full: $(STAMP) ## every test, the slow ones included
	$(PY) -m pytest -q

bench: data ## run every benchmark under bench/ (after `make train`) and print its figures
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

lint: $(STAMP) ## ruff check and format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean: ## remove outputs/ (Hydra run directories); artifacts/ is kept
	rm -rf outputs .pytest_cache
