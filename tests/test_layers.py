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
