# Two commands do all the set-up on a fresh machine with only python3 and make:
#   make demo   - the main job (creates .venv and installs Raptor when missing)
#   make test   - the test suite (a few minutes; `make test-slow` runs the long end-to-end tests)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow test-all lint bench plan clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/raptor demo

plan: $(STAMP)
	$(BIN)/raptor plan --bed 4x2 --evaluate --out out/plan.json --plots out/

test: $(STAMP)
	$(BIN)/ruff check raptor drivers tests tools
	$(BIN)/mypy
	$(BIN)/python -m pytest -m "not browser and not slow" -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m "slow and not browser" -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check raptor drivers tests tools
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m tools.bench

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
