# qlk-sumo: every target creates and uses the project's own .venv from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: venv demo test lint typecheck unit bench paper docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/qlk-sumo demo

lint: $(STAMP)
	$(BIN)/ruff check qlk bridge sumo_scenarios tests benchmarks examples

typecheck: $(STAMP)
	$(BIN)/mypy qlk bridge

unit: $(STAMP)
	$(BIN)/pytest -q -n 2 --dist loadgroup

# The numba kernels compile (tests/warm_up.py) while ruff and mypy run; then the tests, on
# two workers.
test: $(STAMP)
	@$(BIN)/python -m tests.warm_up & warm=$$!; \
	$(MAKE) --no-print-directory lint typecheck; status=$$?; \
	wait $$warm; exit $$status
	$(MAKE) --no-print-directory unit

bench: $(STAMP)
	$(BIN)/python -m benchmarks

paper: $(STAMP)
	$(BIN)/qlk-sumo run experiments/paper.toml

docs: $(STAMP)
	$(BIN)/python -m bridge.pipeline.markdown README.md results/README.md docs/*.md

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
