"""Check the package's shape: no function-level imports of package modules, no module over 900 lines.

    python scripts/check_layout.py [--verbose]      # exit 1 and a list of offences if any

The layer contract itself (core < engine < fitting < systems < {media, scale} < cli) is checked by
import-linter (``lint-imports``, configured in pyproject.toml). Run by tests/test_layout.py.
"""
from __future__ import annotations

import ast
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1] / "prb_swim"
MAX_LINES = 900


def _package_import(node) -> bool:
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "prb_swim"
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] == "prb_swim" for a in node.names)
    return False


def offences() -> list[str]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent)
        text = path.read_text(encoding="utf-8")
        n = text.count("\n")
        if n > MAX_LINES:
            out.append(f"{rel}: {n} lines (at most {MAX_LINES})")
        tree = ast.parse(text, str(rel))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if _package_import(node):
                        out.append(f"{rel}:{node.lineno}: package import inside {fn.name}()")
    return out


if __name__ == "__main__":
    bad = offences()
    for line in bad:
        print(line)
    print(f"{len(bad)} layout offences")
    sys.exit(1 if bad else 0)
