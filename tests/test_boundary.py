"""The controller side never touches the plant side or Pinocchio.

Dynamic check: importing every module of ``toolkit.control`` (the law package
``toolkit.control.laws`` and every law in it included) in a fresh interpreter
loads neither Pinocchio nor ``toolkit.plant``. Static check: no file under
``toolkit/control`` imports them (or ``toolkit.sim``), and Pinocchio is imported
only under ``toolkit/plant`` (and ``toolkit/viz``, if it ever does). Plug-ins: a
law file that imports the plant is refused when it is loaded, and the example
plug-in passes.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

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
    expected = {
        ".".join(("toolkit", "control", *p.relative_to(CONTROL).with_suffix("").parts))
        for p in CONTROL.rglob("*.py")
        if p.stem != "__init__"
    }
    assert {"toolkit.control.laws.pd", "toolkit.control.laws.computed_torque"} <= expected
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
    assert len(files) >= 19  # the law package and every law in it included
    assert any(p.parent.name == "laws" for p in files)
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


PLUGIN = """
from dataclasses import dataclass
{imports}
from toolkit.control.laws import Law, LawGains, gain, law_kernel


@dataclass(frozen=True)
class G(LawGains):
    k: float = gain(1.0, "N·m/rad", "stiffness")


@law_kernel
def kern(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    for j in range(q.shape[0]):
        tau[j] = -gains[0, j] * (q[j] - ref[0, j])


LAW = Law("{name}", G, kern)
"""


def test_a_plugin_that_imports_the_plant_is_refused(tmp_path):
    from toolkit.control.laws import available_laws, load_plugin
    from toolkit.errors import PluginError

    for k, imports in enumerate(("import pinocchio", "from toolkit.plant.team import TeamPlant")):
        path = tmp_path / f"leak{k}.py"
        path.write_text(PLUGIN.format(imports=imports, name=f"leak{k}"), encoding="utf-8")
        with pytest.raises(PluginError, match="must not see the plant"):
            load_plugin(path)
        assert f"leak{k}" not in available_laws()


def test_the_example_plugin_imports_no_plant():
    path = ROOT.parent / "examples" / "my_law.py"
    bad = {m for m in imports_in(path.read_text("utf-8"), "my_law") if is_under(m, *FORBIDDEN)}
    assert bad == set()


FORBIDDEN = ("pinocchio", "pin", "toolkit.plant", "toolkit.sim")


def _plant_imports() -> dict[str, set[str]]:
    """Every toolkit.plant module each plant module imports, function-level imports included."""
    folder = Path(__file__).resolve().parents[1] / "toolkit" / "plant"
    out: dict[str, set[str]] = {}
    for path in folder.glob("*.py"):
        if path.name == "__init__.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            found |= {n.split(".")[2] for n in names if n.startswith("toolkit.plant.")}
        out[path.stem] = found - {path.stem}
    return out


def test_the_plant_modules_import_each_other_without_a_circle():
    graph = _plant_imports()
    assert {"robot", "team", "validate", "sources"} <= set(graph)

    def reaches(start: str, goal: str, seen: frozenset = frozenset()) -> bool:
        return any(
            n == goal or (n not in seen and reaches(n, goal, seen | {n}))
            for n in graph.get(start, ())
        )

    circles = sorted(m for m in graph if reaches(m, m))
    assert circles == []
    # validation sits above the robot and the team, never below them
    assert "validate" in graph["sources"] and {"robot", "team"} <= graph["validate"]
    assert not reaches("robot", "validate") and not reaches("team", "validate")
