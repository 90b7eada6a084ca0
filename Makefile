# The README's two commands: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_DIR ?= outputs/demo

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(VENV)/bin/dbfly-data generate benchmark=small data.root=$(DEMO_DIR)/benchmark hydra.run.dir=$(DEMO_DIR)/generate
	$(VENV)/bin/dbfly-data stats data.root=$(DEMO_DIR)/benchmark hydra.run.dir=$(DEMO_DIR)/stats
	$(VENV)/bin/dbfly-data preview data.root=$(DEMO_DIR)/benchmark preview.split=test hydra.run.dir=$(DEMO_DIR)/preview
	for p in random fixed expert; do \
	  $(VENV)/bin/dbfly-eval policy=$$p data.root=$(DEMO_DIR)/benchmark eval.progress=false \
	    hydra.run.dir=$(DEMO_DIR)/eval/$$p || exit 1; done

test: setup
	$(PY) -m pytest

bench: setup
	$(VENV)/bin/dbfly-bench

clean:
	rm -rf outputs .pytest_cache
