"""What a stored case depends on: the hash of the code it runs (:func:`case_code_version`).

The case store (:mod:`studies.runner.engine`) keys a case on its study, scenario, inputs and this hash.
models/ and ocp/ are hashed whole (every case may reach any of them through a solver); of
``studies/`` only what the case function reaches: the function itself and the functions, classes,
constants and ``studies`` modules it names, followed name by name.  Figure, table, report and
output code is not reached from a case function, so editing it keeps every stored case.

Every source is read once, when this module is imported (:data:`SOURCES`), and hashed from there: the
code a process runs is the code it imported, so an edit made while a run goes on does not key that
run's cases on code they did not run (the next run keys on the edit).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import linecache
import sys
from pathlib import Path
from typing import Callable

LIBRARY = ("models", "ocp")
"""The folders every case may run (physics, methods, problem solvers): hashed whole into each key."""
ROOT = Path(__file__).resolve().parents[2]
"""The package's root: the folder that holds models/, ocp/ and studies/."""


def _read_sources() -> dict[str, bytes]:
    """Path relative to :data:`ROOT` -> contents of every ``.py`` file under models/, ocp/ and studies/."""
    return {str(path.relative_to(ROOT)): path.read_bytes()
            for folder in (*LIBRARY, "studies") for path in sorted((ROOT / folder).rglob("*.py"))}


SOURCES = _read_sources()
"""The package's sources as this process found them when it imported this module."""


@functools.cache
def source_hash(folders: tuple[str, ...]) -> str:
    """Hash of the ``.py`` sources under ``folders`` of the package's root (paths and contents, as
    :data:`SOURCES` holds them)."""
    digest = hashlib.sha256()
    for folder in folders:
        for relative in sorted(r for r in SOURCES if Path(r).parts[0] == folder):
            digest.update(relative.encode())
            digest.update(SOURCES[relative])
    return digest.hexdigest()[:16]


def _text(path: str) -> str | None:
    """The source of the file at ``path`` as :data:`SOURCES` holds it (None for a file outside it)."""
    try:
        relative = str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return None
    data = SOURCES.get(relative)
    return None if data is None else data.decode()


def _getsource(obj) -> str:
    """``inspect.getsource`` of ``obj`` read from :data:`SOURCES`, not from its file as it is now."""
    path = inspect.getsourcefile(obj)
    text = _text(path) if path else None
    if text is not None:  # linecache never re-reads an entry without a modification time
        linecache.cache[path] = (len(text), None, text.splitlines(True), path)
    return inspect.getsource(obj)


def case_code_version(fn: Callable) -> str:
    """Hash of the code a case of ``fn`` runs: :data:`LIBRARY` whole, and ``fn`` with every function,
    class, constant and ``studies`` module it names, followed through its own module and ``studies``.

    So the stored cases survive an edit of plotting, report, LaTeX, output or a study's figure
    code, and are recomputed when the case function, a helper it calls, a constant it reads, or
    anything in models/ or ocp/ changes.  A constant is hashed by the source that defines it (not by its
    value, which a cache changes), so the key is the same in every process and over a run.
    """
    digest = hashlib.sha256(source_hash(LIBRARY).encode())
    for name, text in sorted(_reached_sources(fn).items()):
        digest.update(f"{name}\n{text}\n".encode())
    return digest.hexdigest()[:16]


def _reached_sources(fn: Callable) -> dict[str, str]:
    """Qualified name -> source (or repr) of everything ``fn`` reaches inside its module and ``studies``."""
    home = getattr(fn, "__module__", "") or ""

    def ours(obj) -> bool:
        module = getattr(obj, "__name__" if inspect.ismodule(obj) else "__module__", "") or ""
        return module == home or module == "studies" or module.startswith("studies.")

    found: dict[str, str] = {}
    todo = [fn]
    while todo:
        obj = todo.pop()
        if isinstance(obj, functools.partial):
            found[f"partial:{obj.func.__qualname__}"] = repr((obj.args, sorted(obj.keywords.items())))
            todo.append(obj.func)
            continue
        label = obj.__name__ if inspect.ismodule(obj) else f"{obj.__module__}.{obj.__qualname__}"
        if label in found:
            continue
        if inspect.ismodule(obj):
            text = _text(obj.__file__)
            found[label] = Path(obj.__file__).read_text() if text is None else text
            continue
        try:
            found[label] = _getsource(obj)
        except (OSError, TypeError):  # no source file (a REPL, a generated function): its bytecode
            code = getattr(obj, "__code__", None)
            found[label] = (repr((code.co_code, code.co_consts)) if code is not None
                            else type(obj).__qualname__)
        namespace = vars(sys.modules[obj.__module__]) if obj.__module__ in sys.modules else {}
        for name in sorted(_names(obj)):
            value = namespace.get(name)
            if inspect.isfunction(value) or inspect.isclass(value) or inspect.ismodule(value) \
                    or isinstance(value, functools.partial):
                if ours(value):
                    todo.append(value)
            elif name in namespace and not callable(value):
                found[f"{obj.__module__}.{name}"] = _constant(obj.__module__, name, value)
    return found


def _constant(module: str, name: str, value) -> str:
    """What a global constant contributes: the source of the statements that define it (followed through
    ``from studies... import``), so a module-level cache that fills up changes nothing; else, for a name
    defined outside ``studies`` (models/ and ocp/ are hashed whole), a plain number or text's ``repr``
    or the type's name."""
    text = _definition(module, name)
    if text:
        return text
    if isinstance(value, (bool, int, float, str, bytes, type(None))):
        return repr(value)
    return type(value).__qualname__


def _definition(module: str, name: str, depth: int = 0) -> str:
    """Source of the top-level statements of ``module`` that assign ``name`` ('' if none)."""
    spec = sys.modules.get(module)
    path = getattr(spec, "__file__", None)
    if not path or depth > 5:
        return ""
    source, tree = _parsed(path)
    parts = []
    for node in tree.body:
        if isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
            if name in names:
                parts.append(ast.get_source_segment(source, node) or "")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("studies"):
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    parts.append(_definition(node.module, alias.name, depth + 1))
    return "\n".join(parts)


@functools.lru_cache(maxsize=64)
def _parsed(path: str) -> tuple[str, ast.Module]:
    source = _text(path)
    source = Path(path).read_text() if source is None else source
    return source, ast.parse(source)


def _names(obj) -> set[str]:
    """Global names the code of a function (or of a class's methods) uses, nested code included."""
    codes = [obj.__code__] if inspect.isfunction(obj) else [
        f.__code__ for f in vars(obj).values() if inspect.isfunction(f)]
    names: set[str] = set()
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if inspect.iscode(c))
    return names
