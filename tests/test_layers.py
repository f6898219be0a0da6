"""The import rules a newcomer can rely on, checked on every import statement (nested ones too)."""

import ast
import re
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
    """Each module of a package (or the one module `package` names, "markers/models.py")."""
    where = APP / package
    files = [where] if where.is_file() else sorted(where.rglob("*.py"))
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
        # core is below every domain: the queue, the route roles and the ingest limits are
        # handed in or built where they are used (app.main, app.drives.ingest).
        (
            "core",
            (
                "app.worker",
                "app.auth",
                "app.drives",
                "app.vehicles",
                "app.calibrations",
                "app.judgements",
                "app.fleet",
                "app.reprocessing",
            ),
        ),
        ("vehicles", ("app.drives", "app.calibrations", "app.judgements", "app.fleet")),
        ("audit", ("app.drives", "app.vehicles", "app.calibrations", "app.worker", "app.fleet")),
        (
            "drives",
            (
                "app.calibrations",
                "app.judgements",
                "app.worker",
                "app.fleet",
                "app.reprocessing",
                # A new drive's logger markers go in with it (the table, its repository);
                # the markers' use cases read drives.
                "app.markers.service",
                "app.markers.router",
            ),
        ),  # calibrations learn from drives
        # The stored judgement is below the verdict's presentation (calibrations.assessment).
        ("judgements", ("app.calibrations.assessment", "app.worker", "app.fleet")),
        ("calibrations", ("app.worker", "app.fleet", "app.reprocessing")),
        # A run queues drives and reads the drive table; the worker keeps runs going.
        ("reprocessing", ("app.worker", "app.fleet", "app.calibrations", "app.judgements")),
        ("worker", ("app.fleet",)),
        # Markers are notes on drives; what judges the product against them sits above both.
        ("markers", ("app.calibrations", "app.judgements", "app.worker", "app.fleet")),
        ("markers/models.py", ("app.drives",)),
        ("markers/repository.py", ("app.drives",)),
        # Campaigns judge drives against their truth: above drives, markers and the judgement.
        *[
            (package, ("app.campaigns",))
            for package in ("drives", "markers", "calibrations", "judgements", "worker", "fleet")
        ],
    ],
)
def test_layers_point_one_way(package, forbidden):
    assert not offenders(package, forbidden), offenders(package, forbidden)


def test_the_worker_runs_no_sql_of_its_own():
    # Its queries live in the repositories (app/drives/repository.py for the claim,
    # app/worker/repository.py for its heartbeat row), next to every other query.
    sql = re.compile(r"\b(select|update|delete|insert|text)\(|session\.(execute|add|scalars?)\b")
    for module in sorted((APP / "worker").glob("*.py")):
        if module.name != "repository.py":
            found = sql.search(module.read_text())
            assert not found, f"{module.relative_to(APP.parent)} runs SQL: {found and found[0]}"


JS = APP.parent / "static" / "js"


def js_imports(path: Path) -> set[str]:
    return set(re.findall(r'^import [^;]*? from "\./([\w-]+\.js)";', path.read_text(), re.M))


def test_the_browser_modules_import_in_no_circle():
    graph = {p.name: js_imports(p) for p in JS.glob("*.js")}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    circles = sorted(name for name in graph if reaches(name, name, {name}))
    assert not circles, f"modules that import themselves through others: {circles}"
    assert graph["dom.js"] == set(), "dom.js is the bottom: it imports nothing"


# What judging in the browser would look like: making a verdict (a status or a reason of one's
# own), a threshold in Hz, or comparing a wheel with the others' median.
JUDGING = {
    "builds a verdict": re.compile(r"status:\s*(VERDICT\.|\"(ok|warning|unknown|uncalibrated)\")"),
    "writes a reason": re.compile(r"\breason:\s*[`\"]"),
    "holds a threshold": re.compile(r"_(LOW|HIGH|THRESHOLD)(_HZ)?\s*=\s*[\d.]+"),
    # Computing one (a call, or a variable of one); the boxes' `median:` the server sends is
    # only drawn.
    "compares with the median": re.compile(r"\bmedian\w*\s*(\(|=[^=>])", re.I),
}


def test_the_pages_only_display_the_servers_verdict():
    found = {
        f"{p.name}: {what}"
        for p in JS.glob("*.js")
        for what, pattern in JUDGING.items()
        if pattern.search(p.read_text())
    }
    assert not found, found


def test_the_judging_rules_would_be_caught():
    # The patterns above find the rule this test suite once let live in pressure.js.
    old_rule = (
        'const RELATIVE_LOW_HZ = 1.5; wheels[w] = { status: "unknown", reason: `x` }; '
        "const median = others.sort()[1];"
    )
    assert all(pattern.search(old_rule) for pattern in JUDGING.values())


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


@pytest.mark.slow  # every module of app/ imported in a fresh process.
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
