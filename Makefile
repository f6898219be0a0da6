# Every target creates or reuses .venv/ in the repo root, so a fresh clone needs only `make run` or `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-fast test-js lint reproduce bench clean browser backends vendor bytecode

# uv installs what pip would (the same resolution of pyproject.toml, from PyPI) in a third of
# the time pip takes. --compile-bytecode, as pip does by itself: where PYTHONDONTWRITEBYTECODE is
# set (this machine sets it), an interpreter never writes the .pyc it compiles, and every process
# of the suite compiled numpy, scipy and pandas again (`import app.worker.warm`: 7.2 CPU s, not
# 2.7).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check uv
	$(VENV)/bin/uv pip install --quiet --compile-bytecode --python $(PY) -e '.[dev,postgres,redis,s3]'
	touch $(STAMP)

# The project's own bytecode, for the same reason (a few hundred processes import app/): cheap
# when it is up to date, and a .pyc older than its source is ignored, never used.
bytecode: $(STAMP)
	@$(PY) -m compileall -q app bench tests migrations >/dev/null

# `make run PORT=8001` serves elsewhere (the same as TPMS_PORT=8001).
PORT ?= 8000
run: $(STAMP) bytecode
	TPMS_PORT=$(PORT) $(PY) -m app demo
	TPMS_PORT=$(PORT) $(PY) -m app serve

# The whole suite on SQLite and on PostgreSQL + Redis, in parallel: each pytest-xdist worker
# starts its own servers on ports of its own (bench/localbackends.free_port). Test modules stay
# whole on one worker (--dist loadfile), so a module's fixtures start once; handed out in the
# order tests/conftest.py gives them, longest first (--no-loadscope-reorder: xdist's own order,
# most tests first, left the modules of few long tests to the end, one worker busy and three
# idle). A missing backend fails here instead of skipping. Four workers on two cores: much of a
# service test waits for its processes. Six measured worse on a fresh clone (21:27 against
# 16:51 with four), and the suite is CPU-bound: CONTRIBUTING.md says how to see what costs.
TEST_WORKERS ?= 4
# numba's cache is filled first (python -m app.pipeline.warmup): in a fresh clone every server's
# worker would otherwise compile the kernels itself, a dozen at once.
test: lint browser backends test-js bytecode
	$(PY) -m app.pipeline.warmup >/dev/null
	TPMS_REQUIRE_BACKENDS=1 $(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder \
		--durations=25

# The inner loop: pure and in-process tests only (no e2e, service, postgres or slow marker),
# under a minute; the PostgreSQL tests skip, saying why, where the backends are not installed.
test-fast: $(STAMP) test-js bytecode
	$(PY) -m pytest -n 2 -m "not (e2e or service or postgres or slow)"

# The browser modules' pure functions, with node's own test runner.
test-js:
	node --test tests/js/

# The same checks run as pre-commit hooks (.pre-commit-config.yaml; tests/test_lint_config.py).
lint: $(STAMP)
	$(PY) -m ruff check app bench tests migrations
	$(PY) -m ruff format --check app bench tests migrations
	$(PY) -m mypy

# The end-to-end tests drive Debian's Chromium (Playwright's own browser download cannot run here).
browser:
	@test -x /usr/bin/chromium || { apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

# The service tests run on SQLite and on PostgreSQL + Redis; they start throwaway servers of
# their own (bench/localbackends.py) from Debian's packages, installed here when missing.
backends:
	@{ ls /usr/lib/postgresql/*/bin/initdb && command -v redis-server; } >/dev/null 2>&1 || { \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
		postgresql redis-server >/dev/null; }

reproduce: $(STAMP)
	$(PY) -m app.pipeline.reproduce

bench: $(STAMP)
	$(PY) -m bench.pipeline

# Rebuilds the vendored plotly.js from npm (developers only; the result is committed).
PLOTLY_BUNDLE := static/vendor/plotly-bundle
vendor:
	cd $(PLOTLY_BUNDLE) && npm install --no-audit --no-fund --silent && \
	npx esbuild entry.js --bundle --minify --format=iife --global-name=Plotly \
		--define:global=window --define:define.amd=false --target=es2016 --loader:.css=empty \
		--banner:js="/* plotly.js 4.1.1 (core, bar, box, heatmap), MIT: plotly-LICENSE.txt */" \
		--outfile=../plotly-tpms-4.1.1.min.js && \
	gzip -9 -n -k -f ../plotly-tpms-4.1.1.min.js

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
