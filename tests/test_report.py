"""report.md: valid Markdown (checked with a CommonMark parser), figures embedded, names escaped."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import paper_metrics as _metrics
from markdown_it import MarkdownIt

from toolkit.claims import paper_claims
from toolkit.run import RunOptions, run_scenario
from toolkit.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
HOSTILE = "<img src=x onerror=alert(1)>"


def _parser() -> MarkdownIt:
    return MarkdownIt("commonmark").enable("table")


def tables(text: str) -> list[list[list[str]]]:
    """Every table of ``text`` as rows of cell texts, as a Markdown parser sees them."""
    out, rows, row, cell = [], None, None, None
    for tok in _parser().parse(text):
        if tok.type == "table_open":
            rows = []
        elif tok.type == "table_close":
            out.append(rows)
            rows = None
        elif tok.type == "tr_open":
            row = []
        elif tok.type == "tr_close":
            rows.append(row)
        elif tok.type in ("th_open", "td_open"):
            cell = ""
        elif tok.type in ("th_close", "td_close"):
            row.append(cell)
        elif tok.type == "inline" and rows is not None:
            cell += "".join(c.content for c in tok.children or () if c.type.startswith("text"))
    return out


def _tokens(text: str):
    for tok in _parser().parse(text):
        yield tok
        yield from tok.children or ()


def assert_valid(text: str) -> None:
    assert not [t for t in _tokens(text) if t.type in ("html_block", "html_inline")]
    for rows in tables(text):
        assert len({len(r) for r in rows}) == 1, rows  # every row has the header's cells


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory):
    """A short run whose scenario and follower names are HTML."""
    tmp = tmp_path_factory.mktemp("hostile")
    text = (ROOT / "examples" / "two_followers.toml").read_text()
    text = (
        text.replace('name = "two_followers"', f'name = "{HOSTILE}"')
        .replace('name = "near"', 'name = "near|<b>x</b>"')
        .replace(
            '["leader", "near"], ["near", "far"]',
            '["leader", "near|<b>x</b>"], ["near|<b>x</b>", "far"]',
        )
        .replace("horizon = 10.0", "horizon = 1.5")
        .replace('urdf = "../urdf/', f'urdf = "{(ROOT / "urdf").as_posix()}/')
    )
    path = tmp / "s.toml"
    path.write_text(text)
    sc = load_scenario(path)
    summary = run_scenario(sc, RunOptions(tmp / "out", laws=["algorithm2"], replay=True))
    return summary, tmp / "out"


def test_report_is_valid_markdown_with_the_metrics_table(hostile_run):
    summary, _ = hostile_run
    text = summary.report_path.read_text()
    assert_valid(text)
    metrics = tables(text)[0]
    assert len(metrics) == 2  # header + one run
    assert any(h.startswith("max|Z1| [rad] t≥") for h in metrics[0])  # the pipe is text again


def test_report_embeds_the_key_figures_that_exist(hostile_run):
    summary, out = hostile_run
    text = summary.report_path.read_text()
    images = [t.attrGet("src") for t in _tokens(text) if t.type == "image"]
    assert len(images) == 2
    from urllib.parse import unquote

    for src in images:
        assert (out / unquote(src)).is_file(), src
    assert any(src.endswith("z1.png") for src in images)


def test_scenario_names_are_escaped_in_markdown_and_html(hostile_run):
    summary, out = hostile_run
    text = summary.report_path.read_text()
    html = _parser().render(text)
    assert HOSTILE not in html and "<b>x</b>" not in html
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    replay = next(out.rglob("replay.html")).read_text()
    assert HOSTILE not in replay and "<b>x</b>" not in replay
    assert "near|&lt;b&gt;x&lt;/b&gt;" in replay


def test_paper_report_has_the_claims_table(tmp_path):
    from toolkit.report import RunOutput, render_report

    runs = [
        RunOutput(f"paper_{m.law}", tmp_path / f"paper_{m.law}.npz", tmp_path, m, None, ())
        for m in (_metrics("algorithm1"), _metrics("algorithm2"), _metrics("sign"))
    ]
    text = render_report(load_scenario(), runs, tmp_path)
    assert_valid(text)
    claims = tables(text)[1]
    assert claims[0] == ["claim", "measured", "met?"]
    assert len(claims) == 1 + len(paper_claims([r.metrics for r in runs]))
