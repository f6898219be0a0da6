"""`make lint` and the pre-commit hooks run the same checks."""

import re
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def lint_recipe() -> list[str]:
    makefile = (REPO / "Makefile").read_text()
    block = re.search(r"^lint:.*\n((?:\t.*\n)+)", makefile, re.M)
    assert block, "Makefile has a lint target"
    return [
        line.strip().replace("$(PY)", ".venv/bin/python") for line in block.group(1).splitlines()
    ]


def test_pre_commit_runs_what_make_lint_runs():
    config = yaml.safe_load((REPO / ".pre-commit-config.yaml").read_text())
    hooks = [hook for repo in config["repos"] for hook in repo["hooks"]]
    assert [hook["entry"] for hook in hooks] == lint_recipe()
    assert all(hook["pass_filenames"] is False for hook in hooks), "whole tree, as make lint"


def test_make_test_lints_first_and_lint_type_checks():
    makefile = (REPO / "Makefile").read_text()
    test_target = re.search(r"^test: (.*)$", makefile, re.M)
    assert test_target and test_target.group(1).split()[0] == "lint", "make test runs lint first"
    assert ".venv/bin/python -m mypy" in lint_recipe(), "lint runs the type checker"


@pytest.mark.slow  # pytest collects app/ again in a process of its own.
def test_the_docstring_examples_are_collected_as_tests():
    import subprocess
    import sys

    listed = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "app"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    ).stdout
    for example in (
        "app/pipeline/wheel.py::app.pipeline.wheel.process_wheel",
        "app/pipeline/resonance.py::app.pipeline.resonance.estimate_resonance",
    ):
        assert example in listed, listed
    assert "app/worker/warm.py" not in listed, "importing it would ignore Ctrl-C"
