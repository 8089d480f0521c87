"""House rules of the package layout (issues 16 and 21).

These are structure checks, not behaviour checks. They fail, naming the offender, when:

- a module arrives without its test file;
- a function outgrows :data:`MAX_FUNCTION_LINES`;
- a module imports a ``_private`` name of another module (the module is the unit of privacy);
- an internal ``_module.py`` is imported from outside its package;
- a layer imports from a layer above it (the ``import-linter`` contracts in ``pyproject.toml``,
  run here through ``lint-imports``), or a top-level module sits in no layer at all;
- a package states no public face (``__all__`` in its ``__init__.py``);
- a module grows past :data:`LONG_MODULE_LINES` without saying in its docstring why it is one
  concept all the same.

Modules are cut by concept, not by length: one concept per module, whatever its length.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "toolkit"
TESTS = ROOT / "tests"

#: Function length limit [lines], signature and docstring included (the aim is about 80).
MAX_FUNCTION_LINES = 90
#: A module longer than this [lines] is a smell: its docstring must say why it is one concept
#: (a paragraph starting "Length:"). It is not a cap.
LONG_MODULE_LINES = 800


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _all_modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _test_names(module: Path) -> list[str]:
    """Test files accepted for `module`: test_<mod>.py, or test_<parent>_<mod>.py in a package."""
    stem = module.stem.lstrip("_")
    names = [f"test_{stem}.py"]
    if module.parent != PACKAGE:
        names.append(f"test_{module.parent.name}_{stem}.py")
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


def test_a_long_module_says_why_it_is_one_concept():
    unexplained = []
    for p in _modules() + sorted(PACKAGE.rglob("__init__.py")):
        text = p.read_text(encoding="utf-8")
        if text.count("\n") > LONG_MODULE_LINES:
            doc = ast.get_docstring(ast.parse(text)) or ""
            if not re.search(r"^Length:", doc, re.MULTILINE):
                unexplained.append(f"{p.relative_to(ROOT)}: {text.count(chr(10))} lines")
    assert not unexplained, (
        f"modules over {LONG_MODULE_LINES} lines whose docstring has no 'Length:' paragraph "
        "(say why this is one concept, or split it where two concepts meet):\n  "
        + "\n  ".join(unexplained)
    )


# ------------------------------------------------------------------------------ privacy


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str | None:
    """The absolute module an ``ImportFrom`` reads from (relative imports resolved)."""
    if not node.level:
        return node.module
    base = module.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_imports(files: dict[str, Path], known: dict[str, Path]) -> list[str]:
    """Every ``from toolkit.x import _name`` and ``module._name`` that crosses a module boundary.

    Args:
        files: The modules to scan, by dotted name.
        known: Every toolkit module by dotted name (to tell a module from a name in it).

    Returns:
        One line per offence: ``file:line: importer uses module._name``.
    """
    found = []
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases: dict[str, str] = {}  # local name -> toolkit module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("toolkit") and a.asname:
                        aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                source = _resolve(module, path, node)
                if not source or not source.startswith("toolkit"):
                    continue
                for a in node.names:
                    full = f"{source}.{a.name}"
                    if full in known:
                        aliases[a.asname or a.name] = full
                    elif _private(a.name) and source != module:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {source}.{a.name}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and _private(node.attr)
                and isinstance(node.value, ast.Name)
                and aliases.get(node.value.id, module) != module
            ):
                found.append(
                    f"{path.relative_to(ROOT)}:{node.lineno}: {aliases[node.value.id]}.{node.attr}"
                )
    return found


def test_no_private_name_crosses_a_module_boundary():
    known = _all_modules()
    found = private_imports(known, known)
    assert not found, (
        "private names used outside their module (make the name public, or merge the two "
        "modules if they are one concept):\n  " + "\n  ".join(found)
    )


def test_the_privacy_scan_sees_both_forms(tmp_path, monkeypatch):
    """The scan catches a private import and a private attribute, and lets a module's own pass."""
    pkg = tmp_path / "toolkit"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def _hidden(): pass\n_x = _hidden()\n")
    (pkg / "b.py").write_text("from toolkit.a import _hidden\n")
    (pkg / "c.py").write_text("from toolkit import a as mod\nmod._hidden()\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    files = {_module_name(p): p for p in sorted(pkg.glob("*.py"))}
    found = private_imports(files, files)
    assert [f.split(": ", 1)[1] for f in found] == ["toolkit.a._hidden", "toolkit.a._hidden"]
    assert found[0].startswith("toolkit/b.py:1") and found[1].startswith("toolkit/c.py:2")


def test_internal_modules_stay_inside_their_package():
    known = _all_modules()
    outside = []
    for module, path in known.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.ImportFrom):
                source = _resolve(module, path, node) or ""
                targets = [source, *(f"{source}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                parts = t.split(".")
                for i, part in enumerate(parts):
                    if _private(part) and t in known:
                        home = ".".join(parts[:i])
                        if not (module == home or module.startswith(home + ".")):
                            outside.append(f"{path.relative_to(ROOT)}:{node.lineno}: {t}")
    assert not outside, "internal modules imported from outside their package:\n  " + "\n  ".join(
        outside
    )


def test_every_package_states_its_public_face():
    faceless = [
        str(p.relative_to(ROOT))
        for p in sorted(PACKAGE.rglob("__init__.py"))
        if p.parent.name != "scenarios"  # data only: the packaged scenario files
        and "__all__" not in p.read_text(encoding="utf-8")
    ]
    assert not faceless, "packages without __all__ in __init__.py:\n  " + "\n  ".join(faceless)


# ------------------------------------------------------------------------------- layers


def _contracts() -> list[dict]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return config["tool"]["importlinter"]["contracts"]


def test_every_top_level_module_sits_in_a_layer():
    top = [c for c in _contracts() if c["type"] == "layers" and c["containers"] == ["toolkit"]]
    (layers,) = top
    placed = {name.strip("() ") for layer in layers["layers"] for name in re.split(r"[|:]", layer)}
    tops = {
        p.stem if p.is_file() else p.name
        for p in PACKAGE.iterdir()
        if (p.suffix == ".py" and p.name != "__init__.py") or (p / "__init__.py").is_file()
    } - {"scenarios"}  # data only
    assert not tops - placed, f"top-level modules in no layer of pyproject.toml: {tops - placed}"
    assert not placed - tops, f"layers naming no module: {placed - tops}"


def test_the_import_contracts_hold():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports())"
    done = subprocess.run(
        [sys.executable, "-P", "-c", code],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
