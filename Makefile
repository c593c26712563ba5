# OCR safety filter. `make help` lists the targets; each one installs the venv first if needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# pip's constraints file: the exact versions of the full install; LOCK=/dev/null resolves afresh
LOCK ?= requirements.lock
ARTIFACTS ?= artifacts

.DEFAULT_GOAL := help
.PHONY: help install lock data train calibrate export sim seeds abs test test-full bench lint docs results results-check clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  \033[36m%-14s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first, so nothing below pulls a CUDA build; the same pin as the train
	# extra in pyproject.toml (tests/test_packaging.py checks that they agree)
	$(PY) -m pip install --quiet -c $(LOCK) torch==2.13.0
	$(PY) -m pip install --quiet -c $(LOCK) -e ".[all]"
	$(PY) -m pip install --quiet -c $(LOCK) --no-deps playground==0.2.0
	touch $(STAMP)

install: $(STAMP) ## create .venv: torch (CPU), then the project with every extra, at requirements.lock's versions

lock: $(STAMP) ## rewrite requirements.lock from the versions installed in .venv
	{ sed -n '/^#/p' requirements.lock; \
	  $(PY) -m pip freeze --exclude-editable | sed 's/+[^+]*$$//'; } > requirements.lock.new
	mv requirements.lock.new requirements.lock
	touch $(STAMP)  # .venv is what the new lock pins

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

# make sim's model: the one `make train` exported, else the committed reference model behind the README
REFERENCE := docs/results/reference/ocr_vn.onnx
TRAINED := $(wildcard $(ARTIFACTS)/export/ocr_vn.onnx)
SIM_MODEL := $(if $(TRAINED),$(TRAINED),$(REFERENCE))
SIM_OUT := $(if $(TRAINED),$(ARTIFACTS)/sim,$(ARTIFACTS)/sim_reference)

sim: $(STAMP) ## the MuJoCo benchmark (paper Table III) of your exported filter, else of the reference model; resumable
	@$(if $(TRAINED),:,echo "no trained model at $(ARTIFACTS)/export/ocr_vn.onnx: benchmarking the reference model $(REFERENCE) (docs/results/reference/README.md) into $(SIM_OUT); make train exports your own")
	$(PY) -m sim.benchmark paths.artifacts=$(ARTIFACTS) benchmark.onnx=$(SIM_MODEL) benchmark.output_dir=$(SIM_OUT)

# make seeds: one model per training seed, each benchmarked on the same scenes (docs/decisions/training-seeds.md)
SEEDS ?= 0,1,2
comma := ,
space := $(subst ,, )
SEED_RUNS := $(foreach s,$(subst $(comma),$(space),$(SEEDS)),$(ARTIFACTS)/runs/seed-$(s))
SEED_FILTERS ?= [ocr,ocr_no_de,ocr_no_cal]

seeds: data ## train, calibrate and export one model per seed (SEEDS=0,1,2), benchmark each (disc, Go1), report them together
	$(PY) train.py -m seed=$(SEEDS) paths.artifacts=$(ARTIFACTS)
	$(PY) -m sim.benchmark -m paths.artifacts=$(ARTIFACTS) paths.trained=$(subst $(space),$(comma),$(SEED_RUNS)) 'benchmark.filters=$(SEED_FILTERS)'
	$(PY) -m sim.benchmark -m sim=legged benchmark.trials=16 paths.artifacts=$(ARTIFACTS) paths.trained=$(subst $(space),$(comma),$(SEED_RUNS)) 'benchmark.filters=[ocr]'
	$(PY) -m sim.benchmark.models --out $(ARTIFACTS)/seeds/disc $(addsuffix /sim,$(SEED_RUNS))
	$(PY) -m sim.benchmark.models --out $(ARTIFACTS)/seeds/go1 --group policy,planner,filter $(addsuffix /sim_legged,$(SEED_RUNS))

abs: $(STAMP) ## the ABS baseline: train ABS-Agile and its reach-avoid network, then Table III's first block on them
	$(PY) -m sim.abs_baseline paths.artifacts=$(ARTIFACTS)
	$(PY) -m sim.benchmark experiment=abs paths.artifacts=$(ARTIFACTS) benchmark.onnx=$(SIM_MODEL)

test: $(STAMP) ## the fast test suite (under 10 minutes on 2 cores)
	$(PY) -m pytest -m "not slow" -q --durations=20

test-full: $(STAMP) ## every test, the slow ones included
	$(PY) -m pytest -q

bench: data ## run every benchmark under bench/ (after `make train`) and print its figures
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

lint: $(STAMP) ## ruff check and format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

docs: $(STAMP) ## regenerate docs/configuration.md from conf/ and build the site into docs/_build/html (-W)
	@$(PY) -c "import sphinx, myst_parser, furo, sphinx_autodoc_typehints" 2>/dev/null \
		|| $(PY) -m pip install --quiet -c $(LOCK) -e ".[docs]"
	$(PY) docs/scripts/gen_config.py
	# -E: read every page afresh, so a warning of a page that did not change still fails the build
	$(PY) -m sphinx -E -W --keep-going -n -b html docs docs/_build/html
	@echo "site: docs/_build/html/index.html"

results: $(STAMP) ## render the marked result tables in the README and docs/ from docs/results/
	$(PY) docs/scripts/results.py

results-check: $(STAMP) ## fail if a rendered result table differs from docs/results/
	$(PY) docs/scripts/results.py --check

clean: ## remove outputs/ (Hydra run directories); artifacts/ is kept
	rm -rf outputs .pytest_cache
