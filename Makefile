# The two commands of the README, self-sufficient on a machine with only Python 3.11, pip and gcc.
#   make demo   create .venv if missing, install sparsectl, run configs/quickstart.yaml
#   make test   the same with the test extras, then lint, type-check and the whole test suite

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
# mypy cannot follow setuptools' editable import hook (the import package sparsectl is the folder
# framework/, sparsectl.plugins is plugins/): it reads the sources through this folder of symlinks,
# laid out as the installed package and rebuilt on every run (so new modules are checked too).
# [tool.mypy] mypy_path points at it.
TYPECHECK_SRC := build/typecheck-src
# the whole suite on every core (pytest-xdist); a file's tests stay on one worker, so module-scoped
# fixtures are built once. `make pytest PYTEST_ARGS=` runs it serially.
PYTEST_ARGS ?= -n auto --dist loadfile

.PHONY: demo test install install-test lint typecheck pytest benchmarks screenshots clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'

demo: install
	$(BIN)/sparsectl run configs/quickstart.yaml

lint: install-test
	$(BIN)/ruff check framework plugins tests benchmarks setup.py
	$(BIN)/ruff format --check framework plugins tests benchmarks setup.py

typecheck: install-test
	rm -rf $(TYPECHECK_SRC) && mkdir -p $(TYPECHECK_SRC)/sparsectl
	for f in framework/*; do ln -s "$(CURDIR)/$$f" $(TYPECHECK_SRC)/sparsectl/; done
	ln -s "$(CURDIR)/plugins" $(TYPECHECK_SRC)/sparsectl/plugins
	$(BIN)/mypy -p sparsectl

pytest: install-test
	$(BIN)/pytest $(PYTEST_ARGS)

test: lint typecheck pytest

benchmarks: install
	@for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# each shipped config's layout in Rerun's web viewer, in headless Chromium: JSON with the time to
# the first frame and the pixel checks; the PNGs go to docs/images (embedded in docs/review.md)
screenshots: install
	$(BIN)/python benchmarks/screenshots.py --compare quickstart

clean:
	rm -rf build .pytest_cache .mypy_cache .ruff_cache
