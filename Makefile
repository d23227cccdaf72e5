# dualdob: two commands do all the set-up on a fresh machine with python3.
#   make demo   create .venv, install, run the pipeline on the bundled reference platform
#   make test   create .venv, install, run the test suite
#   make readme regenerate the README's transcripts and quoted figures from real runs
#   make test-latest  the test suite in .venv-latest on the newest versions pyproject.toml admits
#   make constraints  rewrite constraints.txt from .venv-latest (after a green test-latest)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-latest constraints bench readme clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23.1"
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

LATEST := .venv-latest
$(LATEST)/.installed: pyproject.toml
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade "pip>=23.1"
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[test]'
	touch $@

demo: $(STAMP)
	$(BIN)/dualdob demo -o out

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

test-latest: $(LATEST)/.installed
	$(LATEST)/bin/python -m pytest -p no:cacheprovider

constraints: $(LATEST)/.installed
	{ sed -n '/^#/p' constraints.txt; $(LATEST)/bin/python -m pip freeze --exclude-editable; } > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt

readme: $(STAMP)
	$(BIN)/python scripts/readme.py

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) $(LATEST) out .pytest_cache
