# Two commands matter: `make reproduce` (the paper's tables and figures) and `make test`.
# Each creates .venv and installs the project into it when it is missing or when
# pyproject.toml changed since the last install.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
KERNELS := $(CURDIR)/$(VENV)/kernels

.PHONY: reproduce test lint typecheck unit bench docs docs-schema clean

$(STAMP): pyproject.toml setup.py pdrbf_pin/_native.cpp
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@# The generated kernels' tracer and the tests' arms, built once here (minutes) rather
	@# than in the suite; where they cannot be built the numeric path serves (not an error).
	-PDRBF_KERNEL_CACHE=$(KERNELS) $(BIN)/pdrbf kernels \
		urdf/arm2dof.urdf urdf/arm2dof_table7.urdf ur5 panda
	@touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/pdrbf reproduce --out results/paper

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

typecheck: $(STAMP)
	$(BIN)/mypy

unit: $(STAMP)
	PDRBF_KERNEL_CACHE=$(KERNELS) $(BIN)/python -m pytest -q --durations=15

test: lint typecheck unit

# Speed: the compiled loop against its floor (JSON lines of ratios) and the law's share of it,
# then the engine against a naive numpy loop.
bench: $(STAMP)
	$(BIN)/python benchmarks/loop.py
	$(BIN)/python benchmarks/loop_parts.py
	$(BIN)/python benchmarks/batch_memory.py
	$(BIN)/python benchmarks/single_run.py
	$(BIN)/python benchmarks/batch.py
	$(BIN)/python benchmarks/kernels.py
	$(BIN)/python benchmarks/generated_plant.py

# API documentation and guides into build/docs (mkdocs.yml), strict: a warning is an error
# (not --quiet: it hides the warnings from the strict count).
docs: $(STAMP)
	$(BIN)/mkdocs build --strict

# Regenerate docs/experiment-files.md from the experiment files' schema (a test checks it).
docs-schema: $(STAMP)
	$(BIN)/pdrbf schema --markdown --out docs/experiment-files.md

clean:
	rm -rf $(VENV) results .mypy_cache .ruff_cache .pytest_cache .import_linter_cache
