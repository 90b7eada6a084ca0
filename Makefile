# The README's two commands: `make demo` and `make test`. Both set up .venv first (with the AirSim
# client: its tests run against the in-repo fake server).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_DIR ?= outputs/demo
DEMO_EXPERIMENT ?= demo
# the recipe experiments/demo.yaml pins: its base is built up front
DEMO_RECIPE ?= plain
BENCH := $(DEMO_DIR)/benchmark
LOG_DIR := $(DEMO_DIR)/logs
REPORT_DIR ?= reports/demo
# the test suite's workers (pytest-xdist): 2 on 2 cores, one torch thread each (tests/conftest.py); 0 runs it in-process
TEST_WORKERS ?= 2

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,airsim]'
	touch $(STAMP)

demo: setup
	$(VENV)/bin/dbfly-data generate benchmark=small data.root=$(BENCH) hydra.run.dir=$(DEMO_DIR)/generate
	$(VENV)/bin/dbfly-data stats data.root=$(BENCH) hydra.run.dir=$(DEMO_DIR)/stats
	$(VENV)/bin/dbfly-data preview data.root=$(BENCH) preview.split=test hydra.run.dir=$(DEMO_DIR)/preview
	$(VENV)/bin/dbfly-train pretrain recipe=$(DEMO_RECIPE) hydra.run.dir=$(DEMO_DIR)/pretrain
	rm -rf $(DEMO_DIR)/sweep
	$(VENV)/bin/dbfly-train experiment=$(DEMO_EXPERIMENT) data.root=$(BENCH) paths.log_dir=$(LOG_DIR) \
	  hydra.sweep.dir=$(DEMO_DIR)/sweep
	$(VENV)/bin/dbfly-report report.sweep_dir=$(DEMO_DIR)/sweep report.out_dir=$(REPORT_DIR) paths.log_dir=$(LOG_DIR) \
	  report.label_stats=$(DEMO_DIR)/stats/label_stats.json report.parent_run=$$(cat $(DEMO_DIR)/sweep/mlflow_parent_run_id) \
	  hydra.run.dir=$(DEMO_DIR)/report
	@echo
	@echo "MLflow dashboard:  $(VENV)/bin/mlflow ui --backend-store-uri sqlite:///$(abspath $(LOG_DIR))/mlflow.db"
	@echo "A Rerun recording: $(VENV)/bin/rerun $$(ls $(DEMO_DIR)/sweep/*/recordings/test/*.rrd | head -1)"

test: setup
	$(VENV)/bin/ruff check src tests examples
	$(PY) -m pytest -n $(TEST_WORKERS)

bench: setup
	$(VENV)/bin/dbfly-bench

clean:
	rm -rf outputs .pytest_cache
