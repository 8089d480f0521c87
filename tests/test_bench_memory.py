"""Peak memory of a run, measured in a wrapper process (here a tiny one)."""

from __future__ import annotations

import ast
import importlib
import math
import sys

from toolkit.bench import memory


def test_rss_is_read_on_linux():
    rss = memory.rss_mib()
    if sys.platform.startswith("linux"):
        assert 1.0 < rss < 1e6
    else:
        assert math.isnan(rss)


def test_the_child_snippet_imports_what_exists():
    code = memory._MEMORY_RUN.format(n=2, horizon=0.01, every=1)
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.ImportFrom):
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), (node.module, alias.name)


def test_peak_memory_of_a_tiny_run():
    out = memory.peak_memory(n=2, horizon=0.5, every=10)
    assert out["arms"] == 2 and out["horizon"] == 0.5 and out["record_every"] == 10
    assert out["peak_mib"] >= out["rss_loop_mib"] > 10.0
    assert out["total_s"] >= out["loop_s"] > 0
    assert out["record_mib"] == 51 * (11 * 4 + 2) * 8 / 2**20  # 51 rows of 46 columns
