# Every target creates or reuses .venv/ in the repo root, so a fresh clone needs only `make run` or `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test lint reproduce bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m app demo
	$(PY) -m app serve

test: $(STAMP)
	$(PY) -m ruff check app tests
	$(PY) -m pytest

reproduce: $(STAMP)
	$(PY) -m app.pipeline.reproduce

bench: $(STAMP)
	$(PY) -m app.pipeline.bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
