# The README's two commands: `make lab` and `make test`. Both build .venv on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
SAMPLE := datasets/sample/manifest.json

.PHONY: lab test setup data paper checkpoint lessons benchmarks clean-venv

# Re-install whenever the pinned requirements or the package metadata change.
$(STAMP): environment.txt pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r environment.txt
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (interfuser_lite)" >/dev/null
	touch $(STAMP)

# The committed sample is regenerated only when it is missing (same seed, same bytes).
$(SAMPLE): | $(STAMP)
	$(PY) -m interfuser_lite sample --out datasets/sample

setup: $(STAMP) $(SAMPLE)

# Jupyter refuses to run as root unless told (containers, CI machines); a normal user needs nothing.
LAB_FLAGS := $(if $(filter 0,$(shell id -u)),--allow-root)

# Your work lives in work/ (ignored by git): each start copies new lessons there and never
# overwrites a notebook you changed (interfuser_lite/course/workspace.py). The course runs
# offline: the flags stop the update check and the news feed, and the overrides file that
# course/lab.py writes into .venv/share/jupyter/lab/settings stops the page asking about news.
lab: setup
	$(PY) -m interfuser_lite course workspace
	$(PY) -m interfuser_lite.course.lab
	$(VENV)/bin/jupyter lab --notebook-dir=work $(LAB_FLAGS) \
	    --LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate --LabApp.news_url=

test: setup
	$(VENV)/bin/ruff check .
	INTERFUSER_FAST=1 $(PY) -m pytest -q -ra

# The training sets (offset and lapse recovery data: v1-v8, v10's phase) and the validation set:
# 42,000 frames (20,000 + 20,000 + 2,000), 4.8 GB: at 37.5 ms of CPU a frame on an idle machine
# (datasets/README.md) about 13 minutes on 2 free cores; 51-59 ms a frame beside other jobs
# (load 11, 600 frames of each command), about 20 minutes. A stopped run
# continues where it was: run `make data` again (datasets/README.md).
data: setup
	$(PY) -m interfuser_lite generate --towns town01,town02,town03,town04 --weathers train \
	    --frames 20000 --out datasets/minitown --seed 0 --workers 2 --resume --recovery-noise-hz 0.5
	$(PY) -m interfuser_lite generate --towns town01,town02,town03,town04 --weathers train \
	    --frames 20000 --out datasets/minitown-lapse --seed 0 --workers 2 --resume --recovery-noise-hz 0.5 \
	    --recovery-noise-mode lapse
	$(PY) -m interfuser_lite generate --towns town05 --weathers test \
	    --frames 2000 --out datasets/minitown-val --seed 1 --workers 2 --resume

# The paper's ablation tables and safety-factor sweep into results/ (many hours on 2 cores;
# `python -m interfuser_lite reproduce --plan` prints the cost; a killed run continues).
paper: setup
	$(PY) -m interfuser_lite reproduce --workers 2

# Regenerate lessons/ from solutions/ (the single source).
lessons: setup
	$(PY) -m interfuser_lite course build

# Every benchmark runs (one that needs a data set not made yet says so and is skipped); any failure fails the target.
benchmarks: setup
	@failed=""; for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || failed="$$failed $$b"; done; \
	if [ -n "$$failed" ]; then echo "benchmarks failed:$$failed"; exit 1; fi

clean-venv:
	rm -rf $(VENV)
