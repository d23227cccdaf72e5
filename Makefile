# dualdob: two commands do all the set-up on a fresh machine with python3.
#   make demo   create .venv, install, run the pipeline on the bundled reference platform
#   make test   create .venv, install, run the test suite
#   make readme regenerate the README's transcripts and quoted figures from real runs
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench readme clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23.1"
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/dualdob demo -o out

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

readme: $(STAMP)
	$(BIN)/python scripts/readme.py

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) out .pytest_cache
