"""The layout keeps one place for each thing: methods know no problem, studies do not import each other."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("models", "ocp", "studies")
MAX_LINES = 400


def _imports(path: Path) -> set[str]:
    """Top-level module names imported by ``path`` (``from a.b import c`` gives ``a.b``)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def _modules(folder: str) -> list[Path]:
    return sorted((ROOT / folder).glob("*.py"))


@pytest.mark.parametrize("path", _modules("ocp"), ids=lambda p: p.name)
def test_methods_import_no_physics(path):
    """ocp/*.py are methods written against any dynamics: nothing from models/ or the problem solvers."""
    bad = {n for n in _imports(path) if n.split(".")[0] == "models" or n.startswith("ocp.problems")
           or n.split(".")[0] == "studies"}
    assert not bad, f"{path.name} imports {sorted(bad)}"


def test_models_import_no_methods_or_studies():
    for path in _modules("models"):
        bad = {n for n in _imports(path) if n.split(".")[0] in ("ocp", "studies")}
        assert not bad, f"models/{path.name} imports {sorted(bad)}"


def test_study_modules_do_not_import_each_other():
    from studies import STUDY_MODULES

    for name in STUDY_MODULES:
        path = ROOT / (name.replace(".", "/") + ".py")
        bad = _imports(path) & set(STUDY_MODULES)
        assert not bad, f"{name} imports the study module(s) {sorted(bad)}"


def test_a_module_name_says_its_layer():
    """No two layers share a module name (``studies/dispersion.py`` beside ``ocp/problems/dispersion.py``
    made a name say nothing of its layer): models/, ocp/, ocp/problems/, studies/ and studies/runner/."""
    seen: dict[str, str] = {}
    for folder in ("models", "ocp", "ocp/problems", "studies", "studies/runner"):
        for path in _modules(folder):
            if path.name in ("__init__.py", "__main__.py"):
                continue
            assert path.stem not in seen, f"{folder}/{path.name} repeats {seen[path.stem]}/{path.name}"
            seen[path.stem] = folder


def test_the_runner_imports_no_study_module():
    """studies/runner/ is the framework, apart from the content: it reaches the studies only through
    ``studies.load_all``/``load_case`` (the registry), never by importing a study module."""
    from studies import STUDY_MODULES

    for path in _modules("studies/runner"):
        bad = _imports(path) & (set(STUDY_MODULES) | {"studies.sweep"})
        assert not bad, f"studies/runner/{path.name} imports the study module(s) {sorted(bad)}"


@pytest.mark.parametrize("path", [p for f in PACKAGES for p in sorted((ROOT / f).rglob("*.py"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_over_the_size_limit(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)} has {n} lines (at most {MAX_LINES}): split it"


def test_every_mutation_still_finds_its_text():
    """tests/mutations.py changes one exact text of a module; a text that an edit removed makes that
    mutation a stop of the whole run (it refuses), so each must occur exactly once, and its guards exist."""
    import sys
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        from mutations import MUTATIONS
    finally:
        sys.path.pop(0)
    stale = [(i, m.path, m.old) for i, m in enumerate(MUTATIONS, 1)
             if (ROOT / m.path).read_text().count(m.old) != 1
             or not all((ROOT / t).exists() for t in m.tests)]
    assert not stale
