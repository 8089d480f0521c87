"""The Python ``aba`` path: RK4 steps with Pinocchio's ``aba`` called from Python.

Each step's four stages alternate one forward-dynamics call (plant side) with one
compiled stage of the laws (:mod:`toolkit.sim.kernels`); the observer side comes
block after block from the run's :class:`~toolkit.sim.stream.ReferenceStream`.
A model-based law evaluates its nominal terms between the two halves of each stage.
:data:`DRIVER` is this path's row of the driver table (:data:`toolkit.sim.loop.DRIVERS`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from toolkit.control.observer import estimate_block_kernel
from toolkit.plant.native import PYTHON_ABA
from toolkit.records.meta import Fault, FaultKind
from toolkit.sim import kernels
from toolkit.sim.assemble import ClosedLoop
from toolkit.sim.stepping import Outcome, Stepping, run_stream_blocks, show_compile_step, stages


def run_python(st: Stepping, stage: Callable, stage_mid: Callable) -> Outcome:
    """The run on the Python ``aba`` path, block after block, to the horizon, a fault or a stop.

    Args:
        st: The prepared run.
        stage: The compiled stage that ends a step and records
            (see :func:`toolkit.sim.stepping.stages`).
        stage_mid: The compiled mid-step stage.

    Returns:
        How it ended; ``wall_start`` is when the loop proper started (compiled code
        loaded).
    """
    show_compile_step(st, estimate_block_kernel, "the step kernels", "the observers", 1, 2,
                      False)  # fmt: skip

    def stages_load() -> None:
        show_compile_step(st, kernels.stage, "the step kernels", "the RK4 stages", 2, 2, False)

    def block(k0: int, B: int, RE: np.ndarray, out: Outcome) -> None:
        _run_block(st, stage, stage_mid, k0, B, RE, out)

    return run_stream_blocks(st, stage, block, stages_load)


class PythonAbaDriver:
    """The Python loop: Pinocchio's ``aba`` called from Python between compiled stages;
    every continuous-time run can take it."""

    name = "Python aba loop"
    path = PYTHON_ABA

    def supports(self, loop: ClosedLoop) -> str | None:
        """``None`` unless the control is sampled-data (that is the sampled driver's)."""
        if loop.scenario.controller.sampled:
            return "sampled-data control holds its torque between samples"
        return None

    def run(self, st: Stepping) -> Outcome:
        """The run on the Python ``aba`` path (see :func:`run_python`)."""
        return run_python(st, *stages(st))


DRIVER = PythonAbaDriver()
"""The Python ``aba`` path's row of :data:`toolkit.sim.loop.DRIVERS`."""


def _run_block(st: Stepping, stage, stage_mid, k0: int, B: int, RE, out: Outcome) -> None:
    """Step through one block of ``B`` steps from step ``k0``; ``out`` follows the progress."""
    aba, model, data, _ = st.loop.team.plant.forward_dynamics_call()
    buf, h, every, rec = st.buf, st.h, st.every, st.rec
    work, ipar, tau_aba = buf.work, buf.iparams, buf.tau_aba
    Xq, Xqd, Xsq, Xsqd = buf.q, buf.qd, buf.qs, buf.qds
    COMBINE, STAGE2, STAGE3, STAGE4 = (
        kernels.COMBINE,
        kernels.STAGE2,
        kernels.STAGE3,
        kernels.STAGE4,
    )
    for j in range(B):
        s = 2 * j
        k = k0 + j
        try:
            qdd = aba(model, data, Xq, Xqd, tau_aba)
            c2 = stage_mid(STAGE2, work, ipar, qdd, RE, s + 1)
            if c2 != -1:
                out.fault = st.fault(c2, (k + 0.5) * h)
                return
            qdd = aba(model, data, Xsq, Xsqd, tau_aba)
            c3 = stage_mid(STAGE3, work, ipar, qdd, RE, s + 1)
            if c3 != -1:
                out.fault = st.fault(c3, (k + 0.5) * h)
                return
            qdd = aba(model, data, Xsq, Xsqd, tau_aba)
            c4 = stage_mid(STAGE4, work, ipar, qdd, RE, s + 2)
            if c4 != -1:
                out.fault = st.fault(c4, (k + 1) * h)
                return
            qdd = aba(model, data, Xsq, Xsqd, tau_aba)
        except Exception as exc:
            what = f"the plant raised {type(exc).__name__}: {exc}"
            out.fault = Fault(FaultKind.PLANT, k * h, what)
            return
        row = (k + 1) // every if (k + 1) % every == 0 else -1
        c1 = stage(COMBINE, work, ipar, qdd, RE, s + 2, rec, row)
        if c1 != -1:
            entry = st.fault(c1, (k + 1) * h)
            if entry.kind == FaultKind.SATURATION and st.continue_saturation:
                st.faults.append(entry)
            else:
                out.fault = entry
                return
        out.k_done = k + 1
        if row >= 0:
            out.rows_done = row + 1
            st.on_row(row)
        if st.stop.requested:
            return


__all__ = ["DRIVER", "PythonAbaDriver", "run_python"]
