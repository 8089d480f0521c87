"""Starting a fresh Python interpreter that never imports from the working folder.

``python -c CODE`` and ``python -m MODULE`` put the working folder at the head of
``sys.path``, ahead of the standard library: a ``struct.py`` lying in the folder
where a user typed ``elteam run`` would be imported by every child interpreter
the toolkit starts. So every interpreter the toolkit starts gets ``-I``
(isolated: no working folder, no ``PYTHON*`` variables, no user site) or, where
it must still see ``PYTHONPATH``, ``-P`` (:func:`python_command`). What starts
its interpreters itself (``multiprocessing``'s forkserver, resource tracker and
spawned workers, Dask's worker processes) gets ``PYTHONSAFEPATH=1`` in its
environment (:func:`safe_path_environ`, :func:`safe_env`), the variable form of
``-P``.

A ``-P`` child still imports this very toolkit even when it came from a source
folder not on the child's path: :func:`toolkit_path_code` puts the folder that
holds the ``toolkit`` package after the standard library (never ahead of it, so
a stray module there shadows nothing) and ahead of the installed packages (so an
older installed copy does not win).

Example:
    >>> from toolkit.interpreter import python_command
    >>> python_command("-c", "pass")[1]
    '-P'
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path

__all__ = [
    "SAFE_PATH_VARIABLE",
    "python_command",
    "safe_env",
    "safe_path_environ",
    "toolkit_path_code",
    "toolkit_root",
]

SAFE_PATH_VARIABLE = "PYTHONSAFEPATH"
"""The environment variable that keeps the working folder off a child's ``sys.path``."""


def python_command(*args: str, isolated: bool = False) -> list[str]:
    """The command line of a child interpreter: ``[python, -P | -I, *args]``.

    Args:
        args: What follows the interpreter's own flag (``"-c", code, ...``).
        isolated: ``-I`` (ignores every ``PYTHON*`` variable and the user site)
            instead of ``-P`` (only the working folder is left out).
    """
    return [sys.executable, "-I" if isolated else "-P", *args]


def safe_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: ``os.environ``) with ``PYTHONSAFEPATH=1``."""
    out = dict(os.environ if env is None else env)
    out[SAFE_PATH_VARIABLE] = "1"
    return out


@contextlib.contextmanager
def safe_path_environ() -> Iterator[None]:
    """``PYTHONSAFEPATH=1`` in this process's environment inside the block.

    For interpreters started by code that passes no environment of its own (it
    inherits this process's): start them inside the block. The variable's former
    value (or absence) is restored afterwards.
    """
    old = os.environ.get(SAFE_PATH_VARIABLE)
    os.environ[SAFE_PATH_VARIABLE] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(SAFE_PATH_VARIABLE, None)
        else:
            os.environ[SAFE_PATH_VARIABLE] = old


def toolkit_root() -> str:
    """The folder that holds this ``toolkit`` package (a source tree or ``site-packages``)."""
    return str(Path(__file__).resolve().parent.parent)


def toolkit_path_code() -> str:
    """Python source that makes this toolkit importable in a ``-P`` child.

    The folder of :func:`toolkit_root` goes, unless already on ``sys.path``, just
    before the first ``site-packages`` folder (or last when there is none): after
    the standard library and after ``PYTHONPATH``, before installed packages.
    """
    root = toolkit_root()
    return (
        "def _toolkit_path():\n"
        "    import site, sys\n"
        f"    root = {root!r}\n"
        "    if root not in sys.path:\n"
        "        sites = set(site.getsitepackages()) | {site.getusersitepackages()}\n"
        "        at = next((i for i, p in enumerate(sys.path) if p in sites), len(sys.path))\n"
        "        sys.path.insert(at, root)\n"
        "_toolkit_path()\n"
        "del _toolkit_path\n"
    )
