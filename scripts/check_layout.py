"""Check the project's shape: no import of a package module (or of a test's or script's module, or by
importlib.import_module of a literal name) inside a function or a block (in the package, its tests and
its scripts), no package module over 900 lines.

    python scripts/check_layout.py [--verbose]      # exit 1 and a list of offences if any

The layer contract itself (core < engine < fitting < systems < {media, scale} < cli) is checked by
import-linter (``lint-imports``, configured in pyproject.toml). Run by tests/test_layout.py.
"""
from __future__ import annotations

import ast
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1] / "prb_swim"
#: the folders whose package imports must sit at module top (the line limit is the package's only)
IMPORT_ROOTS = ("prb_swim", "tests", "scripts")
#: statements that open a nested scope or block: an import under one is a hidden cycle or a layer crossed
_NESTED = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.If, ast.Try, ast.With, ast.For, ast.While)
MAX_LINES = 900


#: the project's own top-level import names: the package, and the modules of tests/ and scripts/
#: (a script importing another script's module, a benchmark importing a test's)
OWN = {"prb_swim"} | {p.stem for d in ("tests", "scripts") for p in (ROOT.parent / d).glob("*.py")}


def _package_import(node) -> bool:
    """An import of the project's own modules: a statement, or importlib.import_module("...") of a
    literal name."""
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] in OWN
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] in OWN for a in node.names)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "import_module":
        arg = node.args[0] if node.args else None
        return isinstance(arg, ast.Constant) and isinstance(arg.value, str) and arg.value.split(".")[0] in OWN
    return False


def _nested_imports(tree):
    """(package import, name of the enclosing function or block) for every one below module level."""
    def walk(node, where):
        for child in ast.iter_child_nodes(node):
            if _package_import(child) and (where or isinstance(child, ast.Call)):
                yield child, where or "a call"
            inner = where
            if isinstance(child, _NESTED):
                inner = f"{child.name}()" if hasattr(child, "name") else f"a {type(child).__name__.lower()} block"
            yield from walk(child, inner)
    yield from walk(tree, None)


def offences() -> list[str]:
    out = []
    base = ROOT.parent
    for folder in IMPORT_ROOTS:
        for path in sorted((base / folder).rglob("*.py")):
            rel = path.relative_to(base)
            text = path.read_text(encoding="utf-8")
            n = text.count("\n")
            if folder == "prb_swim" and n > MAX_LINES:
                out.append(f"{rel}: {n} lines (at most {MAX_LINES})")
            for node, where in _nested_imports(ast.parse(text, str(rel))):
                out.append(f"{rel}:{node.lineno}: package import inside {where}")
    return out


if __name__ == "__main__":
    bad = offences()
    for line in bad:
        print(line)
    print(f"{len(bad)} layout offences")
    sys.exit(1 if bad else 0)
