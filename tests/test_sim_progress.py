"""The run's progress line (toolkit.sim.progress): the text for given inputs, never a
time left that was not measured after the compiled code loaded."""

from __future__ import annotations

import io

from toolkit.sim.progress import CompileStep, StepProgress, compile_text, progress_text


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_stepping_text_without_a_rate_shows_no_time_left():
    text = progress_text("paper:algorithm1", 500, 20000, 29.4)
    assert text == "paper:algorithm1:   2%|▎         | 500/20.0k steps [00:29]"
    assert "left" not in text


def test_stepping_text_with_a_rate_shows_the_time_left_and_the_rate():
    text = progress_text("paper:algorithm1", 8500, 20000, 1.2, rate=16700.0)
    assert text == (
        "paper:algorithm1:  42%|████▎     | 8.5k/20.0k steps [00:01, 00:00 left, 16.7k steps/s]"
    )
    assert progress_text("x", 1000, 2_000_000, 3725.0, rate=10.0).endswith(
        "| 1.0k/2.0M steps [1:02:05, 55:31:40 left, 10 steps/s]"
    )
    assert progress_text("x", 20000, 20000, 0.4, rate=4e4).startswith("x: 100%|██████████|")


def test_compile_text_says_what_which_step_and_the_time_so_far():
    step = CompileStep("the native block", "the steps", 2, 2, cached=False)
    assert compile_text("paper:sign", step, 12.0) == (
        "paper:sign: compiling the native block, step 2 of 2: the steps "
        "(first run only; cached afterwards) [00:12]"
    )
    cached = CompileStep("the step kernels", "the observers", 1, 2, cached=True)
    assert compile_text("p", cached, 0.0) == (
        "p: loading the step kernels, step 1 of 2: the observers [00:00]"
    )


def test_the_rate_starts_after_the_first_block_of_the_loop_proper():
    """The issue's case: 29 s of compilation, then 500 steps. No time left is shown
    until a rate is measured over steps that ran after the compiled code loaded."""
    clock, out = Clock(), io.StringIO()
    bar = StepProgress("paper:algorithm1", 20000, stream=out, mininterval=0.0, clock=clock)
    bar.phase(CompileStep("the native block", "the steps", 2, 2, cached=False))
    clock.now += 29.0  # compiling
    bar.started()
    clock.now += 0.03
    bar.update(500)
    first = out.getvalue().split("\r")[-1]
    assert "left" not in first and "[00:00]" in first and bar.rate is None
    clock.now += 0.5
    bar.update(20500 // 2)
    line = out.getvalue().split("\r")[-1].rstrip()
    assert bar.rate == (10250 - 500) / 0.5
    assert line.endswith("[00:00, 00:00 left, 19.5k steps/s]")
    assert "17:03" not in out.getvalue() and "19:11" not in out.getvalue()


def test_lines_are_throttled_padded_over_longer_ones_and_cleared():
    clock, out = Clock(), io.StringIO()
    bar = StepProgress("d", 100, stream=out, mininterval=0.5, clock=clock)
    bar.phase(CompileStep("the step kernels", "the RK4 stages", 2, 2, cached=False))
    long_line = out.getvalue()
    bar.started()
    written = out.getvalue()
    assert written[len(long_line) :].startswith("\rd:   0%|")
    assert len(written) - len(long_line) == len(long_line)  # padded over the longer one
    clock.now += 0.1
    bar.update(10)
    assert out.getvalue() == written  # within mininterval: not rewritten
    clock.now += 0.1
    bar.update(100)  # the end is always shown
    assert "100/100 steps" in out.getvalue().split("\r")[-1]
    bar.close()
    assert out.getvalue().endswith("\r")
    assert out.getvalue().split("\r")[-2].strip() == ""


def test_a_closed_stream_is_not_an_error():
    out = io.StringIO()
    bar = StepProgress("d", 10, stream=out)
    out.close()
    bar.started()
    bar.update(10)
    bar.close()
