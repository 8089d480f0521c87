"""The law registry: plug-in files, register_law, entry points, and the plant boundary."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import toolkit
from toolkit.cli import main
from toolkit.control.laws import available_laws, describe_laws, get_law, load_plugin, registry
from toolkit.errors import ControllerError, PluginError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_law.py"

LAW_SOURCE = """
from dataclasses import dataclass

from toolkit.control.laws import Law, LawGains, gain, law_kernel
{imports}


@dataclass(frozen=True)
class G(LawGains):
    k: float = gain(1.0, "N·m/rad", "stiffness")


@law_kernel
def kern(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    for j in range(q.shape[0]):
        tau[j] = -gains[0, j] * (q[j] - ref[0, j])
        diag[0, j] = q[j] - ref[0, j]
        diag[1, j] = qd[j] - ref[1, j]
        diag[2, j] = ref[1, j]


LAW = Law({name!r}, G, kern, summary="a test law")
{tail}
"""


def write_law(folder: Path, name: str, imports: str = "", tail: str = "", file=None) -> Path:
    path = folder / f"{file or name}.py"
    path.write_text(LAW_SOURCE.format(imports=imports, name=name, tail=tail), encoding="utf-8")
    return path


@pytest.fixture
def clean():
    """Laws registered by a test are removed after it."""
    before = set(registry._LAWS)
    plugins = dict(registry._PLUGINS)
    yield
    for name in set(registry._LAWS) - before:
        registry.unregister_law(name)
    registry._PLUGINS.clear()
    registry._PLUGINS.update(plugins)


def test_a_plugin_file_registers_its_laws(tmp_path, clean):
    path = write_law(tmp_path, "stiff")
    (law,) = load_plugin(path)
    assert law.name == "stiff" and get_law("stiff") is law
    assert law.origin == f"plugin {path}"
    assert "stiff" in available_laws() and "a test law" in describe_laws()
    assert load_plugin(path) == (law,)  # loaded once: not run again
    rec = toolkit.run_once(_short_paper().with_run(law="stiff"))
    assert rec.meta.status == "complete" and rec.meta.law_origin == law.origin


def _short_paper():
    import dataclasses

    sc = toolkit.load_scenario()
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, horizon=0.05))


def test_the_example_plugin_is_a_complete_law(clean):
    (law,) = load_plugin(EXAMPLE)
    assert law.name == "sliding_mode" and [s.name for s in law.signals] == ["sat"]
    lines = EXAMPLE.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 65  # "a complete user law in about 60 lines"


@pytest.mark.parametrize(
    "imports",
    [
        "import pinocchio",
        "import pinocchio as pin",
        "from toolkit.plant import robot",
        "from toolkit.plant.team import TeamPlant",
        "from toolkit.sim.loop import simulate",
        "import example_robot_data",
        "import importlib\nimportlib.import_module('toolkit.plant')",
        "from toolkit import run",
    ],
)
def test_a_plugin_that_imports_the_plant_is_refused(tmp_path, clean, imports):
    path = write_law(tmp_path, "leaky", imports=imports)
    with pytest.raises(PluginError, match="must not see the plant") as info:
        load_plugin(path)
    assert str(path) in str(info.value)
    assert "leaky" not in available_laws()
    assert not any(m.startswith("elteam_plugin_leaky") for m in sys.modules)


def test_a_plugin_whose_helper_imports_the_plant_is_refused(tmp_path, clean, monkeypatch):
    """Not in the file itself: a module it imports loads Pinocchio."""
    (tmp_path / "helper_dyn.py").write_text("import pinocchio\nVALUE = 1\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = write_law(tmp_path, "indirect", imports="import helper_dyn  # noqa: F401")
    with pytest.raises(PluginError, match="pinocchio"):
        load_plugin(path)
    assert "indirect" not in available_laws()


def test_a_plugin_that_reaches_the_plant_through_toolkit_is_refused(tmp_path, clean):
    """``toolkit.simulate`` loads the simulation (and so the plant) lazily: found by
    importing the plug-in in a fresh interpreter, since this one has the plant already."""
    tail = "import toolkit\nSIM = toolkit.simulate\n"
    path = write_law(tmp_path, "lazy", tail=tail)
    with pytest.raises(PluginError, match=r"toolkit\.plant|pinocchio"):
        load_plugin(path)
    assert "lazy" not in available_laws()


PROBE = """
import json, sys
from toolkit.control.laws import load_plugin
from toolkit.errors import ControllerError, PluginError
try:
    load_plugin(sys.argv[1])
    out = "loaded"
except PluginError as exc:
    out = str(exc)
print(json.dumps({"result": out, "pinocchio": "pinocchio" in sys.modules}))
"""


def test_refused_in_a_fresh_interpreter_too(tmp_path):
    """Where the plant is not loaded yet (the CLI loads plug-ins first), the modules
    loaded by the import show it; the law is not registered."""
    (tmp_path / "helper_fresh.py").write_text("import pinocchio\n", encoding="utf-8")
    path = write_law(
        tmp_path, "fresh", tail="import sys\nsys.path.insert(0, __file__.rsplit('/', 1)[0])\n"
    )
    path.write_text(path.read_text() + "import helper_fresh  # noqa\n", encoding="utf-8")
    out = subprocess.run(
        [sys.executable, "-c", PROBE, str(path)], capture_output=True, text=True, timeout=300
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert "must not see the plant" in report["result"] and "pinocchio" in report["result"]


def test_a_plugin_without_a_law_or_with_a_taken_name(tmp_path, clean):
    empty = tmp_path / "empty.py"
    empty.write_text("X = 1\n", encoding="utf-8")
    with pytest.raises(PluginError, match="defines no law"):
        load_plugin(empty)
    with pytest.raises(PluginError, match="already registered"):
        load_plugin(write_law(tmp_path, "pd", file="clash"))
    assert get_law("pd").origin == "built-in"
    with pytest.raises(PluginError, match="no such plug-in"):
        load_plugin(tmp_path / "missing.py")
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n", encoding="utf-8")
    with pytest.raises(PluginError, match="boom"):
        load_plugin(broken)


def test_register_law_checks_the_module_that_defines_it(tmp_path, clean, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    write_law(tmp_path, "okmod")
    write_law(tmp_path, "badmod", imports="import pinocchio  # noqa: F401")
    import badmod
    import okmod

    assert toolkit.register_law(okmod.LAW).name == "okmod"
    with pytest.raises(PluginError, match="pinocchio"):
        toolkit.register_law(badmod.LAW)
    assert "badmod" not in available_laws()


def test_entry_points_register_installed_laws(tmp_path, clean, monkeypatch):
    pkg = tmp_path / "site"
    pkg.mkdir()
    write_law(pkg, "from_dist", file="elteam_testlaws")
    write_law(pkg, "leaky_dist", imports="import pinocchio  # noqa: F401", file="elteam_leaky")
    dist = pkg / "elteam_testlaws-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: elteam-testlaws\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[elteam.laws]\ngood = elteam_testlaws:LAW\nbad = elteam_leaky:LAW\n"
    )
    monkeypatch.syspath_prepend(str(pkg))
    monkeypatch.setattr(registry, "_entry_points_loaded", False)
    monkeypatch.setattr(registry, "_ENTRY_POINTS", {})
    status = registry.load_entry_points()
    assert status["good"].startswith("ok") and status["bad"].startswith("failed")
    assert "pinocchio" in status["bad"]
    assert get_law("from_dist").origin.startswith("entry point good")
    assert "leaky_dist" not in available_laws()


def test_cli_laws_lists_the_builtins_and_a_plugin(capsys):
    assert main(["laws", "--plugin", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    for name in ("algorithm1", "algorithm2", "sign", "pd", "computed_torque", "no_barrier"):
        assert f"\n{name}  [" in "\n" + out, name
    assert "sliding_mode" in out and f"plugin {EXAMPLE}" in out
    assert "K2       = 20.0     [N·m·s/rad]" in out


def test_cli_refuses_a_plugin_that_imports_the_plant(tmp_path, capsys, clean):
    path = write_law(tmp_path, "cli_leaky", imports="import pinocchio  # noqa: F401")
    assert main(["run", "--plugin", str(path), "--law", "cli_leaky", "--no-figures"]) == 2
    assert "must not see the plant" in capsys.readouterr().err


def test_static_checker_sees_every_kind_of_import():
    src = textwrap.dedent(
        """
        import pinocchio as pin
        from ..plant import robot
        from . import graph
        from toolkit import register_law, simulate
        def f():
            import importlib
            return importlib.import_module('toolkit.plant.team')
        """
    )
    bad = registry.forbidden_imports(src, "toolkit.control.probe")
    assert bad == ["pinocchio", "toolkit.plant", "toolkit.plant.robot", "toolkit.plant.team",
                   "toolkit.simulate"]  # fmt: skip


# ------------------------------------------------------------- plug-ins that misbehave


def test_a_plugin_calling_sys_exit_is_a_plugin_error_naming_it(tmp_path, capsys, clean):
    path = write_law(tmp_path, "quitter", tail="import sys\nsys.exit(3)")
    with pytest.raises(PluginError, match=r"sys\.exit\(3\)") as err:
        load_plugin(path)
    assert str(path) in str(err.value) and "quitter" not in available_laws()
    assert main(["laws", "--plugin", str(path)]) == 2  # before: elteam exited 3, silently
    err = capsys.readouterr().err
    assert err.startswith("elteam: error:") and str(path) in err and "sys.exit(3)" in err


@pytest.mark.parametrize("data", [b"\xff\xfe not text\n", b"# -*- coding: klingon -*-\nx = 1\n"])
def test_a_plugin_that_is_not_text_is_a_one_line_error(tmp_path, capsys, data):
    path = tmp_path / "binary.py"
    path.write_bytes(data)
    with pytest.raises(PluginError, match="is not Python source text"):
        load_plugin(path)
    assert main(["laws", "--plugin", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "is not Python source text" in err


def test_plugin_kernels_cache_in_the_private_folder_not_beside_the_file(
    tmp_path, clean, monkeypatch
):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = tmp_path / "plugins"
    folder.mkdir()
    (law,) = load_plugin(write_law(folder, "cached_law"))
    private = tmp_path / "cache" / "elteam" / "plugins"
    assert law.kernel._cache._cache_path.startswith(str(private))
    assert list(private.rglob("*.nbi")) and not list(folder.rglob("*.nb*"))  # numba's files
    assert oct(private.stat().st_mode & 0o777) == oct(0o700)


def test_a_plugin_cache_writable_by_others_is_not_used(tmp_path, clean, monkeypatch, capsys):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(registry, "_CACHE_NOTICE", [])
    shared = tmp_path / "cache" / "elteam" / "plugins"
    shared.mkdir(parents=True)
    shared.chmod(0o777)
    (law,) = load_plugin(write_law(tmp_path, "uncached_law"))
    assert not law.kernel._cache._cache_path.startswith(str(shared))
    assert not list(shared.rglob("*")) and "writable by its group" in capsys.readouterr().err


def test_an_unknown_law_names_why_its_entry_point_failed(tmp_path, clean, monkeypatch):
    pkg = tmp_path / "site"
    pkg.mkdir()
    (pkg / "elteam_broken.py").write_text("raise RuntimeError('needs a licence server')\n")
    write_law(pkg, "leaky_ep", imports="import pinocchio  # noqa: F401", file="elteam_leaky_ep")
    dist = pkg / "elteam_broken-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: elteam-broken\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[elteam.laws]\nbroken = elteam_broken:LAW\nleaky_ep = elteam_leaky_ep:LAW\n"
    )
    monkeypatch.syspath_prepend(str(pkg))
    monkeypatch.setattr(registry, "_entry_points_loaded", False)
    monkeypatch.setattr(registry, "_ENTRY_POINTS", {})
    with pytest.raises(ControllerError, match="unknown law 'broken'") as err:
        get_law("broken")
    assert "its entry point 'broken' did not load" in str(err.value)
    assert "needs a licence server" in str(err.value)
    with pytest.raises(ControllerError, match="pinocchio"):
        get_law("leaky_ep")
    with pytest.raises(ControllerError, match="entry points that did not load: broken"):
        get_law("no_such_law")


def test_the_fresh_interpreter_probe_does_not_import_the_working_folder(
    tmp_path, clean, monkeypatch
):
    import pinocchio  # noqa: F401  (the plant is loaded: the probe runs)

    mark = tmp_path / "imported"
    planted = tmp_path / "cwd"
    planted.mkdir()
    (planted / "struct.py").write_text(
        f"open({str(mark)!r}, 'w').write('planted')\nraise ImportError('planted struct')\n"
    )
    monkeypatch.chdir(planted)
    monkeypatch.setattr(sys, "path", ["", str(planted), *sys.path])  # as python -c in there
    (law,) = load_plugin(write_law(tmp_path, "probed_law"))
    assert law.name == "probed_law" and not mark.exists()
