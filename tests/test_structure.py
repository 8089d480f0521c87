"""House rules of the package layout: every module has its test file, no module grows past the size
the team agreed on (issue 16).

These are structure checks, not behaviour checks: they fail when a new module arrives without tests
or when a module or function outgrows the limits below, and the message names the offender.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "toolkit"
TESTS = ROOT / "tests"

#: Module length limit [lines]: the aim is about 500, with a little slack for docstrings.
MAX_MODULE_LINES = 520
#: Function length limit [lines], signature and docstring included (the aim is about 80).
MAX_FUNCTION_LINES = 90


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py")


def _test_names(module: Path) -> list[str]:
    """Test files accepted for `module`: test_<mod>.py, or test_<parent>_<mod>.py in a package."""
    names = [f"test_{module.stem}.py"]
    if module.parent != PACKAGE:
        names.append(f"test_{module.parent.name}_{module.stem}.py")
    return names


def test_every_module_has_its_test_file():
    missing = [
        f"{p.relative_to(ROOT)} (add tests/{' or tests/'.join(_test_names(p))})"
        for p in _modules()
        if not any((TESTS / n).is_file() for n in _test_names(p))
    ]
    assert not missing, "modules without a test file:\n  " + "\n  ".join(missing)


def test_the_rule_sees_packages_and_top_level_modules():
    assert _test_names(PACKAGE / "run.py") == ["test_run.py"]
    assert _test_names(PACKAGE / "sweep" / "parse.py") == ["test_parse.py", "test_sweep_parse.py"]


def test_no_module_outgrows_the_limit():
    long = [
        f"{p.relative_to(ROOT)}: {n} lines"
        for p in _modules() + sorted(PACKAGE.rglob("__init__.py"))
        if (n := p.read_text(encoding="utf-8").count("\n")) > MAX_MODULE_LINES
    ]
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split by concern):\n  " + "\n  ".join(
        long
    )


def test_no_function_outgrows_the_limit():
    long = []
    for p in _modules():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(ROOT)}:{node.name}: {n} lines")
    assert not long, (
        f"functions over {MAX_FUNCTION_LINES} lines (cut into named steps):\n  " + "\n  ".join(long)
    )
