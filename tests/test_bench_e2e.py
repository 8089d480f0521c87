"""The end-to-end breakdown's parts (the full ``elteam run`` is what ``elteam bench`` times)."""

from __future__ import annotations

import ast
import importlib

from toolkit.bench import e2e


def test_import_times_are_summed_per_package():
    stderr = "\n".join(
        [
            "import time: self [us] | cumulative | imported package",
            "import time:      1000 |       1000 |   scipy.linalg",
            "import time:      2000 |       3000 | scipy",
            "import time:       500 |        500 |     _numba",
            "import time:       300 |        300 | numba",
            "not an import line",
            "import time: garbage | x | y",
        ]
    )
    top = e2e._top_imports(stderr)
    assert [k for k, _ in top] == ["scipy", "numba"]
    assert top[0][1] == 3000e-6 and abs(top[1][1] - 800e-6) < 1e-15
    assert len(e2e._top_imports(stderr, count=1)) == 1


def test_the_child_snippet_imports_what_exists():
    """The instrumented child imports by name: the names must resolve after a move."""
    for node in ast.walk(ast.parse(e2e._E2E_CHILD)):
        if isinstance(node, ast.ImportFrom):
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), (node.module, alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                importlib.import_module(alias.name)


def test_elteam_command_is_runnable():
    cmd = e2e._elteam_command()
    assert cmd[-1].endswith("elteam") or cmd[-2:] == ["-m", "toolkit.cli"]
