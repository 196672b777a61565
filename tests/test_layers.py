"""The code's shape, pinned: the import layers (pyproject.toml's import-linter contracts), the
declared public API, and keyword-only parameters."""

import ast
import re
import shutil
import subprocess

import pytest

import arraycal

from .conftest import ROOT


def test_import_layers_hold():
    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed")
    r = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "broken" in r.stdout and " 0 broken" in r.stdout


def test_every_public_name_resolves():
    for name in arraycal.__all__:
        assert getattr(arraycal, name) is not None, name


def test_readme_python_section_lists_the_public_api():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`arraycal\.(\w+)`", section)) - {"__all__"}
    assert named == set(arraycal.__all__) - {"__version__"}


def _functions():
    for path in sorted((ROOT / "arraycal").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                yield path.relative_to(ROOT), node


CASADI_PROTOCOL = {"get_reverse"}  # casadi.Callback methods: casadi calls them positionally


def test_functions_take_at_most_four_positional_parameters():
    """A function of more than four parameters takes the rest by keyword."""
    wide = []
    for path, node in _functions():
        if node.name in CASADI_PROTOCOL:
            continue
        pos = [a.arg for a in node.args.posonlyargs + node.args.args]
        pos = [a for a in pos if a not in ("self", "cls")]
        if len(pos) > 4:
            wide.append(f"{path}:{node.lineno} {node.name}({', '.join(pos)})")
    assert not wide, "\n".join(wide)


def test_modules_stay_small():
    big = [
        f"{p.relative_to(ROOT)}: {n} lines"
        for p in (ROOT / "arraycal").rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > 520
    ]
    assert not big, big
