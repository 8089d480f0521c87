"""The law registry: built-in laws, plug-in files, and installed entry points.

A scenario names a law by its registered name only; it never imports code.
Laws come from three places:

* the built-in laws (``algorithm1``, ``algorithm2``, ``sign``, ``pd``,
  ``computed_torque``, ``no_barrier``);
* a plug-in file the user names: :func:`load_plugin` (``elteam run --plugin FILE``);
  every :class:`~toolkit.control.laws.Law` defined in the file is registered;
* installed packages, through the entry-point group :data:`ENTRY_POINT_GROUP`
  (``[project.entry-points."elteam.laws"] my_law = "my_pkg.laws:LAW"``), loaded on
  the first lookup.

A plug-in's numba kernels (``@njit(cache=True)``) cache in the private per-user folder
``$XDG_CACHE_HOME/elteam/plugins`` (mode 0700, the user's own; see
:func:`toolkit.files.private_cache`), never beside the plug-in file: numba loads its cache
index with pickle, so it must be a file nobody else can have written.

A law never sees the plant. A plug-in (or a module calling :func:`register_law`)
that imports Pinocchio or the plant side is refused: its source is checked
statically, and the modules loaded while it is imported are checked too (in a
fresh interpreter when this one has already loaded the plant).
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import dataclasses
import hashlib
import importlib.metadata
import importlib.util
import inspect
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from toolkit.control.laws.base import Law
from toolkit.errors import ControllerError, PluginError
from toolkit.files import InputFileError, check_regular_file, private_cache, read_regular_file
from toolkit.interpreter import python_command

ENTRY_POINT_GROUP = "elteam.laws"
"""Entry-point group of installed law packages; each entry is a Law (or a module of them)."""
FORBIDDEN = ("pinocchio", "pin", "example_robot_data", "toolkit.plant", "toolkit.sim")
"""Modules a law may not import (the plant side; ``toolkit.sim`` imports it)."""
ALLOWED_TOOLKIT = ("toolkit.control", "toolkit.errors")
"""The only parts of the toolkit a law module may import (and ``toolkit`` itself)."""
MAX_PLUGIN_BYTES = 1 << 20
"""Largest accepted plug-in file [bytes]."""

_PACKAGE = Path(__file__).resolve().parent
_LAWS: dict[str, Law] = {}
_PLUGINS: dict[str, tuple[str, ...]] = {}
_ENTRY_POINTS: dict[str, str] = {}
"""Entry points tried so far: name -> ``"ok"`` or why it failed."""
_entry_points_loaded = False


def _under(name: str, roots: tuple[str, ...]) -> bool:
    return any(name == r or name.startswith(r + ".") for r in roots)


def imports_in(source: str, module: str) -> set[str]:
    """Absolute names of the modules ``source`` imports (``module``: its dotted name).

    Covers ``import``, ``from ... import`` (relative too) and
    ``importlib.import_module`` / ``__import__`` with a literal name.
    """
    tree = ast.parse(source)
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
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    out.add(arg.value)
    return out


def forbidden_imports(source: str, module: str) -> list[str]:
    """The imports of ``source`` a law module may not have, sorted.

    Forbidden: :data:`FORBIDDEN`, and any part of the toolkit but
    :data:`ALLOWED_TOOLKIT` and the names in :data:`TOOLKIT_NAMES`.
    """
    bad = set()
    for name in imports_in(source, module):
        if _under(name, FORBIDDEN):
            bad.add(name)
        elif _under(name, ("toolkit",)) and name != "toolkit":
            allowed = _under(name, ALLOWED_TOOLKIT) or name.split(".", 1)[1] in TOOLKIT_NAMES
            if not allowed:
                bad.add(name)
    return sorted(bad)


TOOLKIT_NAMES = ("register_law", "load_plugin", "ToolkitError", "__version__")
"""Names a law module may import from the ``toolkit`` package itself."""


def _loaded_forbidden() -> set[str]:
    return {m for m in sys.modules if _under(m, FORBIDDEN)}


@contextlib.contextmanager
def _watch_imports() -> Iterator[set[str]]:
    """Names of forbidden modules imported (``import`` statements) inside the block."""
    seen: set[str] = set()
    real = builtins.__import__

    def hook(name, globals=None, locals=None, fromlist=(), level=0):
        module = real(name, globals, locals, fromlist, level)
        full = getattr(module, "__name__", name)
        for cand in [full] + [f"{full}.{f}" for f in fromlist or ()]:
            if _under(cand, FORBIDDEN):
                seen.add(cand)
        return module

    builtins.__import__ = hook
    try:
        yield seen
    finally:
        builtins.__import__ = real


_PROBE = """
import importlib, importlib.util, json, sys
spec = json.loads(sys.argv[1])
stdlib = [p for p in sys.path if "-packages" not in p]  # -I: no working folder here
sys.path[:] = stdlib + [p for p in spec["path"] if p and p not in stdlib]
from numba.core import config
config.CACHE_DIR = spec["cache"]
roots = tuple(spec["forbidden"])
import toolkit.control.laws
if spec["kind"] == "file":
    s = importlib.util.spec_from_file_location(spec["module"], spec["target"])
    m = importlib.util.module_from_spec(s)
    sys.modules[spec["module"]] = m
    s.loader.exec_module(m)
else:
    importlib.import_module(spec["target"])
bad = sorted(n for n in sys.modules if any(n == r or n.startswith(r + ".") for r in roots))
print(json.dumps(bad))
"""


def _probe(kind: str, target: str, module: str) -> list[str]:
    """Forbidden modules loaded by importing ``target`` in a fresh interpreter."""
    spec = json.dumps(
        {
            "kind": kind,
            "target": target,
            "module": module,
            "forbidden": FORBIDDEN,
            "path": sys.path,
            "cache": str(plugin_cache_dir()),
        }
    )
    out = subprocess.run(  # -I: a struct.py in the working folder is not imported
        python_command("-c", _PROBE, spec, isolated=True),
        capture_output=True,
        text=True,
        timeout=300,
    )
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise PluginError(target, f"cannot be imported: {tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


_CACHE_NOTICE: list[str] = []


def plugin_cache_dir() -> Path:
    """The private folder plug-in kernels cache in (``private_cache("plugins")``; a
    private temporary folder, said once on stderr, when the cache fails its check)."""
    folder, reason = private_cache("plugins")
    if reason and not _CACHE_NOTICE:
        _CACHE_NOTICE.append(reason)
        print(
            f"elteam: not caching plug-in kernels on disk ({reason}); they compile anew "
            "in each process",
            file=sys.stderr,
            flush=True,
        )
    return folder


@contextlib.contextmanager
def _kernel_cache() -> Iterator[None]:
    """Kernels decorated inside the block cache in :func:`plugin_cache_dir` (numba fixes a
    dispatcher's cache folder when it is decorated)."""
    from numba.core import config

    old = config.CACHE_DIR
    config.CACHE_DIR = str(plugin_cache_dir())
    try:
        yield
    finally:
        config.CACHE_DIR = old


def _read_source(source: str, data: bytes) -> str:
    """The text of a plug-in, decoded as Python does (UTF-8 or its coding cookie)."""
    try:
        return importlib.util.decode_source(data)
    except (UnicodeDecodeError, SyntaxError, LookupError) as exc:
        raise PluginError(source, f"is not Python source text ({_one_line(exc)})") from exc


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _refuse(source: str, names: list[str]) -> PluginError:
    return PluginError(
        source,
        f"a law must not see the plant, but this imports {', '.join(names)}. A law gets q, "
        "q', its observer's reference, its envelope and its gains; a model-based law declares "
        "needs_nominal=True and gets the nominal model from [controller.nominal]",
    )


def _check_source(source: str, text: str, module: str) -> None:
    try:
        bad = forbidden_imports(text, module)
    except SyntaxError as exc:
        raise PluginError(source, f"is not valid Python: {exc}") from exc
    if bad:
        raise _refuse(source, bad)


def _module_source(module_name: str) -> tuple[str, str] | None:
    """``(file, source)`` of a loaded module, or ``None`` (``__main__``, no file)."""
    module = sys.modules.get(module_name)
    if module is None or module_name == "__main__":
        return None
    try:
        return inspect.getsourcefile(module) or module_name, inspect.getsource(module)
    except (OSError, TypeError):
        return None


def register_law(law: Law, *, origin: str | None = None, replace: bool = False) -> Law:
    """Register a law under its name; returns the registered law.

    The module that defines its kernel is checked: it may not import Pinocchio
    or the plant side (``toolkit.plant``, ``toolkit.sim``), nor any of the
    toolkit but ``toolkit.control`` and ``toolkit.errors``.

    Args:
        law: The declaration.
        origin: Where it came from (default: its kernel's module).
        replace: Allow replacing a registered law of the same name.

    Raises:
        ControllerError: for a name already taken (unless ``replace``) or not a Law.
        PluginError: for a module that imports the plant.
    """
    if not isinstance(law, Law):
        raise ControllerError(f"register_law takes a Law declaration, got {law!r}")
    old = _LAWS.get(law.name)
    if old is not None and old.kernel is law.kernel and old.gains is law.gains:
        return old
    if old is not None and not replace:
        raise ControllerError(
            f"a law named {law.name!r} is already registered ({old.origin}); choose another name"
        )
    module = law.kernel.py_func.__module__
    found = _module_source(module)
    builtin = found is not None and Path(found[0]).resolve().parent == _PACKAGE
    if found is not None and not builtin:  # the built-ins: see tests/test_boundary.py
        _check_source(found[0], found[1], module)
    law = dataclasses.replace(law, origin=origin or law.origin or f"module {module}")
    _LAWS[law.name] = law
    return law


def unregister_law(name: str) -> None:
    """Remove a law from the registry (built-ins included; mainly for tests)."""
    _LAWS.pop(name, None)


def load_plugin(path: str | Path) -> tuple[Law, ...]:
    """Load a plug-in file and register every law it defines.

    Loading the same file again returns its laws without running it again.

    Raises:
        PluginError: for a missing or oversized file, an import error, a file that
            imports the plant (statically, or so that it ends up loaded), or one
            that defines no law.
    """
    p = Path(path)
    try:
        size = check_regular_file(p).st_size
    except FileNotFoundError:
        raise PluginError(str(path), "no such plug-in file") from None
    except InputFileError as exc:
        raise PluginError(str(path), exc.problem) from None
    key = str(p.resolve())
    if key in _PLUGINS:
        return tuple(_LAWS[n] for n in _PLUGINS[key] if n in _LAWS)
    if size > MAX_PLUGIN_BYTES:
        raise PluginError(str(path), f"larger than a plug-in may be ({MAX_PLUGIN_BYTES} bytes)")
    try:
        raw = read_regular_file(p, MAX_PLUGIN_BYTES)
    except InputFileError as exc:
        raise PluginError(str(path), exc.problem) from None
    text = _read_source(str(path), raw)
    module = f"elteam_plugin_{p.stem}_{hashlib.sha1(key.encode()).hexdigest()[:8]}"
    _check_source(str(path), text, module)
    spec = importlib.util.spec_from_file_location(module, p)
    if spec is None or spec.loader is None:
        raise PluginError(str(path), "cannot be loaded as a Python module")
    names = _import_guarded(
        str(path),
        module,
        lambda: spec.loader.exec_module(_new_module(spec)),
        ("file", key),
        f"plugin {path}",
    )
    _PLUGINS[key] = names
    return tuple(_LAWS[n] for n in names)


def _new_module(spec):
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    return mod


def _import_guarded(
    source: str, module: str, run, probe: tuple[str, str], origin: str
) -> tuple[str, ...]:
    """Run an import, refuse it if it loads the plant; register the laws it defines."""
    before_laws = set(_LAWS)
    before = _loaded_forbidden()
    try:
        with _kernel_cache(), _watch_imports() as imported:
            run()
    except PluginError:
        _rollback(module, before_laws)
        raise
    except SystemExit as exc:  # else elteam would end, silently, with the plug-in's code
        _rollback(module, before_laws)
        raise PluginError(
            source,
            f"called sys.exit({exc.code!r}) while being imported; a plug-in only defines laws",
        ) from exc
    except Exception as exc:
        _rollback(module, before_laws)
        advice = ""
        if "cannot cache" in str(exc):
            advice = "; set NUMBA_CACHE_DIR to a writable folder"
        raise PluginError(source, f"failed to load: {type(exc).__name__}: {exc}{advice}") from exc
    loaded = sorted((_loaded_forbidden() - before) | imported)
    if not loaded and before:  # this interpreter had the plant already: ask a fresh one
        loaded = _probe(*probe, module)
    if loaded:
        _rollback(module, before_laws)
        raise _refuse(source, loaded)
    mod = sys.modules.get(module)
    for value in list(vars(mod).values()) if mod is not None else []:
        own = isinstance(value, Law) and value.kernel.py_func.__module__ == module
        if own and (value.name not in _LAWS or _LAWS[value.name].kernel is not value.kernel):
            try:
                register_law(value, origin=origin)
            except ControllerError as exc:
                _rollback(module, before_laws)
                raise PluginError(source, str(exc)) from exc
    names = tuple(n for n in _LAWS if n not in before_laws)
    for n in names:
        _LAWS[n] = dataclasses.replace(_LAWS[n], origin=origin)
    if not names:
        raise PluginError(source, "defines no law (a module-level Law(...) declaration)")
    return names


def _rollback(module: str, before_laws: set[str]) -> None:
    for n in [n for n in _LAWS if n not in before_laws]:
        del _LAWS[n]
    sys.modules.pop(module, None)


def load_entry_points() -> dict[str, str]:
    """Load the installed ``elteam.laws`` entry points (once); returns name -> status.

    An entry point that fails or is refused is skipped; its status says why.
    """
    global _entry_points_loaded
    if _entry_points_loaded:
        return dict(_ENTRY_POINTS)
    _entry_points_loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        source = f"entry point {ep.name} ({ep.value})"
        try:
            found = importlib.util.find_spec(ep.module)
            if found is not None and found.origin and found.origin.endswith(".py"):
                text = _read_source(source, Path(found.origin).read_bytes())
                _check_source(source, text, ep.module)
            names = _import_guarded(source, ep.module, ep.load, ("module", ep.module), source)
            value = ep.load()
            if isinstance(value, Law) and value.name not in _LAWS:
                register_law(value, origin=source)
            _ENTRY_POINTS[ep.name] = f"ok: {', '.join(names)}"
        except (PluginError, ControllerError) as exc:
            _ENTRY_POINTS[ep.name] = f"failed: {exc}"
        except Exception as exc:  # find_spec, ep.load: the package itself is broken
            _ENTRY_POINTS[ep.name] = f"failed: {type(exc).__name__}: {_one_line(exc)}"
    return dict(_ENTRY_POINTS)


def get_law(name: str) -> Law:
    """The registered law called ``name``.

    Raises:
        ControllerError: for an unknown name, listing the registered ones.
    """
    if name not in _LAWS:
        load_entry_points()
    if name not in _LAWS:
        failed = {k: v for k, v in _ENTRY_POINTS.items() if v.startswith("failed")}
        why = ""
        if name in failed:
            why = f"; its entry point {name!r} did not load: {failed[name][len('failed: ') :]}"
        elif failed:
            why = "; entry points that did not load: " + ", ".join(
                f"{k} ({v[len('failed: ') :]})" for k, v in failed.items()
            )
        raise ControllerError(
            f"unknown law {name!r}{why}; registered: {list(_LAWS)} (load a plug-in file with "
            "--plugin FILE or toolkit.load_plugin)"
        )
    return _LAWS[name]


def available_laws() -> tuple[str, ...]:
    """Names of the registered laws, built-ins first."""
    load_entry_points()
    return tuple(_LAWS)


def describe_laws() -> str:
    """Every registered law with its gains (units, defaults, bounds) and origin."""
    lines = []
    for name in available_laws():
        law = _LAWS[name]
        flags = [
            "barrier" if law.barrier else "no barrier",
            "model-based" if law.needs_nominal else "model-free",
        ]
        lines.append(f"{name}  [{', '.join(flags)}]  ({law.origin})")
        if law.summary:
            lines.append(f"    {law.summary}")
        for g in law.gains.describe():
            lines.append(f"    {g.name:<8} = {g.default!s:<8} [{g.unit}]  {g.bounds:<8}  {g.doc}")
        for s in law.signals:
            lines.append(f"    signal {s.name} [{s.unit}]: {s.doc}")
    failed = {k: v for k, v in _ENTRY_POINTS.items() if v.startswith("failed")}
    for k, v in failed.items():
        lines.append(f"(entry point {k}: {v})")
    return "\n".join(lines)
