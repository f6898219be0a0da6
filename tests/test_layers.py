"""The import rules a newcomer can rely on, checked on every import statement (nested ones too)."""

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"


def imports_of(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in names if name == "app" or name.startswith("app.")}


def package_imports(package: str) -> dict[str, set[str]]:
    files = sorted((APP / package).rglob("*.py"))
    assert files, package
    return {str(f.relative_to(APP.parent)): imports_of(f) for f in files}


def offenders(package: str, forbidden: tuple[str, ...]) -> dict[str, list[str]]:
    found = {}
    for file, names in package_imports(package).items():
        bad = sorted(n for n in names if any(n == f or n.startswith(f + ".") for f in forbidden))
        if bad:
            found[file] = bad
    return found


def test_the_pipeline_is_pure_numpy_and_scipy():
    outside = {
        file: sorted(n for n in names if not n.startswith("app.pipeline"))
        for file, names in package_imports("pipeline").items()
    }
    assert not {f: n for f, n in outside.items() if n}, outside


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("core", ("app.worker",)),  # the queue is handed in where the app is built (app.main)
        ("vehicles", ("app.drives", "app.calibrations")),  # drives build on vehicles, not back
        ("audit", ("app.drives", "app.vehicles", "app.calibrations", "app.worker")),
    ],
)
def test_layers_point_one_way(package, forbidden):
    assert not offenders(package, forbidden), offenders(package, forbidden)


def test_routers_never_open_a_session():
    for router in sorted(APP.rglob("router.py")):
        text = router.read_text()
        for opener in ("write_session(", "read_session("):
            assert opener not in text, f"{router.relative_to(APP.parent)} opens {opener}"


PLAIN_INSTALL = r"""
import importlib, importlib.abc, importlib.metadata as md, pkgutil, re, sys, tomllib
from packaging.requirements import Requirement

project = tomllib.load(open("pyproject.toml", "rb"))["project"]

def closure(names):
    seen, todo = set(), [Requirement(r).name for r in names]
    while todo:
        name = re.sub(r"[-_.]+", "-", todo.pop()).lower()
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for text in requires:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return seen

runtime = closure(project["dependencies"] + project["optional-dependencies"]["postgres"]
                  + project["optional-dependencies"]["redis"])
dev_only = closure(project["optional-dependencies"]["dev"]) - runtime
modules = {m for m, dists in md.packages_distributions().items()
           if all(re.sub(r"[-_.]+", "-", d).lower() in dev_only for d in dists)}

class DevOnly(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in modules:
            raise ImportError(f"{name} comes only with the dev extra")
        return None

sys.meta_path.insert(0, DevOnly())
failed = []
import app
for info in pkgutil.walk_packages(app.__path__, "app."):
    if info.name in ("app.__main__", "app.worker.warm"):  # running them is importing them
        continue
    try:
        importlib.import_module(info.name)
    except ImportError as exc:
        failed.append(f"{info.name}: {exc}")
print(sorted(modules & {"pytest", "httpx", "playwright", "hypothesis", "yaml", "statsmodels"}))
print("\n".join(failed) or "ok")
"""


def test_the_app_imports_nothing_that_only_the_dev_extra_installs():
    # A plain `pip install .` as seen from inside this environment: every module that only the
    # dev extra brings (its requirements' closure minus the runtime's) refuses to import, then
    # every module of app/ is imported.
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", PLAIN_INSTALL],
        cwd=APP.parent,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    blocked, verdict = done.stdout.strip().split("\n", 1)
    assert blocked == str(["hypothesis", "playwright", "pytest", "statsmodels", "yaml"]), (
        "the simulation blocks the dev tools: " + blocked
    )
    assert verdict == "ok", verdict
