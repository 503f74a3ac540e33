# Quick start on a fresh machine (python3, pip, make):  make demo   |   make test
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-dev
BSTAMP := $(VENV)/.installed-bench
MINVENV := build/venv-min

.PHONY: demo test test-min lint docs format bench bench-quick clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

$(BSTAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	touch $(BSTAMP)

demo: $(STAMP)
	$(BIN)/python -m gpijax.demo --out out

lint: $(STAMP)
	$(BIN)/ruff check gpijax cec tests benchmarks
	$(BIN)/ruff format --check gpijax cec tests benchmarks

format: $(STAMP)
	$(BIN)/ruff format gpijax cec tests benchmarks
	$(BIN)/ruff check --fix gpijax cec tests benchmarks

# the documentation site (mkdocs.yml, docs/) into site/; --strict: a broken link, reference or
# docstring fails the build (NO_MKDOCS_2_WARNING: silence the theme's banner about MkDocs 2)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

test: lint docs
	$(BIN)/python -m pytest

# `pip install .` into a fresh venv at the declared minimum versions (tests/constraints-min.txt), then
# the tests there: the minimums in pyproject.toml are the ones this passes with.
test-min:
	rm -rf $(MINVENV)
	$(PYTHON) -m venv $(MINVENV)
	$(MINVENV)/bin/python -m pip install --quiet --upgrade pip
	$(MINVENV)/bin/python -m pip install --quiet -c tests/constraints-min.txt '.[dev]'
	$(MINVENV)/bin/python -m pip check
	$(MINVENV)/bin/python -m pytest -p no:cacheprovider

bench: $(BSTAMP)
	$(BIN)/python -m benchmarks.run --full

bench-quick: $(BSTAMP)
	$(BIN)/python -m benchmarks.run --quick

clean:
	rm -rf out site .cache/mkdocs-jupyter .pytest_cache .ruff_cache $(MINVENV)
