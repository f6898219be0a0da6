# `pre-commit install` once; then every commit runs what `make lint` runs (tests/test_lint_config.py
# keeps the two the same). Local hooks on the project's own .venv (`make test` or `make run`
# creates it), so the versions are the ones pyproject.toml installs, not pinned twice.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/python -m ruff check app bench tests migrations
        language: system
        pass_filenames: false
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/python -m ruff format --check app bench tests migrations
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy
        entry: .venv/bin/python -m mypy
        language: system
        pass_filenames: false
        types: [python]
