"""The controller side never touches the plant side or Pinocchio.

Dynamic check: importing every module of ``toolkit.control`` in a fresh
interpreter loads neither Pinocchio nor ``toolkit.plant``. Static check: no file
under ``toolkit/control`` imports them (or ``toolkit.sim``), and Pinocchio is
imported only under ``toolkit/plant`` (and ``toolkit/viz``, if it ever does).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import toolkit

ROOT = Path(toolkit.__file__).resolve().parent
CONTROL = ROOT / "control"

PROBE = """
import importlib, json, pkgutil, sys
import toolkit.control as pkg
names = [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
for name in names:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules
                if m == "pinocchio" or m.startswith(("pinocchio.", "toolkit.plant", "toolkit.sim")))
print(json.dumps({"modules": names, "loaded": loaded}))
"""


def test_importing_control_loads_no_plant():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120, check=True
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    expected = {f"toolkit.control.{p.stem}" for p in CONTROL.glob("*.py") if p.stem != "__init__"}
    assert expected <= set(report["modules"])
    assert report["loaded"] == [], report["loaded"]


def imports_in(src: str, module: str) -> set[str]:
    """Absolute names of every module ``src`` imports; ``module`` is its dotted name
    (for a package ``__init__``, the package name plus ``.__init__``)."""
    tree = ast.parse(src)
    package = module.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Call):
            # importlib.import_module("...") / __import__("...") with a literal name
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    out.add(arg.value)
    return out


def imported_modules(path: Path) -> set[str]:
    module = ".".join(path.relative_to(ROOT.parent).with_suffix("").parts)
    return imports_in(path.read_text("utf-8"), module)


def is_under(name: str, *roots: str) -> bool:
    return any(name == r or name.startswith(r + ".") for r in roots)


def test_control_files_import_no_plant_statically():
    offenders = {}
    files = sorted(CONTROL.rglob("*.py"))
    assert len(files) >= 7
    for path in files:
        bad = {
            m
            for m in imported_modules(path)
            if is_under(m, "pinocchio", "pin", "toolkit.plant", "toolkit.sim")
        }
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_pinocchio_only_under_plant():
    users = sorted(
        str(p.relative_to(ROOT))
        for p in ROOT.rglob("*.py")
        if any(is_under(m, "pinocchio") for m in imported_modules(p))
    )
    assert users, "the plant side is expected to import pinocchio"
    allowed = ("plant/", "viz/")
    outside = [u for u in users if not u.startswith(allowed)]
    assert outside == [], f"pinocchio imported outside toolkit/plant (and viz): {outside}"
    # report: which modules import pinocchio (visible with pytest -rA / -s)
    print("modules importing pinocchio:", users)


def test_static_checker_sees_imports():
    """The checker itself finds plain, from-, relative and importlib imports."""
    src = (
        "import pinocchio as pin\n"
        "from ..plant import robot\n"
        "from . import graph\n"
        "from toolkit.sim.loop import build\n"
        "def f():\n"
        "    import importlib\n"
        "    return importlib.import_module('toolkit.plant.team')\n"
    )
    mods = imports_in(src, "toolkit.control.probe")
    assert {
        "pinocchio",
        "toolkit.plant",
        "toolkit.control.graph",
        "toolkit.sim.loop",
        "toolkit.plant.team",
    } <= mods
    assert "toolkit.control.graph" in imports_in("from .graph import Edge", "toolkit.control.laws")
    assert "toolkit.plant" in imports_in("from ..plant import x", "toolkit.control.__init__")
