"""The package's shape (issue 12): layers, no function-level package imports, module and README sizes."""
import ast
import importlib.util
import pathlib
import shutil
import subprocess

import pytest
import prb_swim

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _check_layout():
    spec = importlib.util.spec_from_file_location("check_layout", ROOT / "scripts" / "check_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_function_level_package_imports_and_no_module_over_900_lines():
    assert _check_layout().offences() == []


def test_the_layout_check_finds_imports_in_functions_and_blocks(monkeypatch):
    """The checker itself: a package import in a function, a method or an if/try block is found, as
    is a script's module imported in a function and a literal importlib.import_module of the package
    anywhere; one at module top, of another package, or of a name known only at run time, is not.
    (The constructed module imports a stand-in package, ``ownpkg``, made one of the checker's own.)"""
    check = _check_layout()
    monkeypatch.setattr(check, "OWN", check.OWN | {"ownpkg"})
    code = ("import os\nfrom ownpkg.core import io\n"
            "def f():\n    from ownpkg.engine import spec\n"
            "class C:\n    def m(self):\n        import ownpkg.media\n"
            "if os.name:\n    from ownpkg import cli\n"
            "try:\n    import numpy\nexcept ImportError:\n    pass\n"
            "def g():\n    import compare_sysid\n"
            "import importlib\nsim = importlib.import_module('ownpkg.engine.simulate')\n"
            "def h(name):\n    return importlib.import_module(name)\n")
    found = [(n.lineno, where) for n, where in check._nested_imports(ast.parse(code))]
    assert found == [(4, "f()"), (7, "m()"), (9, "a if block"), (15, "g()"), (17, "a call")]


def test_readme_at_most_300_lines():
    assert (ROOT / "README.md").read_text(encoding="utf-8").count("\n") <= 300


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter not installed")
def test_layer_contract_holds():
    proc = subprocess.run(["lint-imports"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]


def test_each_subpackage_names_its_public_api():

    for sub in ("core", "engine", "fitting", "systems", "media", "scale", "cli"):
        init = ROOT / "prb_swim" / sub / "__init__.py"
        text = init.read_text(encoding="utf-8")
        assert text.strip().startswith('"""'), f"{init}: no docstring"
    assert {"build", "simulate", "sweep"} <= set(dir(prb_swim))


def test_the_library_never_prints():
    """Only prb_swim/cli prints; everything else returns values."""
    import ast

    offenders = []
    for path in (ROOT / "prb_swim").rglob("*.py"):
        if "cli" in path.relative_to(ROOT / "prb_swim").parts or path.name == "__main__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "exit"
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "sys"):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} sys.exit")
    assert offenders == []
