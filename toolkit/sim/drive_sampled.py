"""The sampled-data path: the laws sample at ``controller.rate`` and hold (zero-order hold).

Builds the run's sensors and :class:`~toolkit.sim.sampled.SampledDriver` and
hands them to :func:`toolkit.sim.sampled.run_sampled`, which steps the plant
continuously between the laws' samples.
"""

from __future__ import annotations

import time

from toolkit.scenario.sensor import parse_rate
from toolkit.sim.assemble import per_joint
from toolkit.sim.sampled import SampledDriver, run_sampled
from toolkit.sim.sensors import Sensors
from toolkit.sim.stepping import Outcome, Stepping, record_buffer


def run_sampled_loop(st: Stepping) -> Outcome:
    """The sampled-data loop of a prepared run.

    Returns:
        How it ended, with ``meas``: what the laws measured ``(q, q')``, each of shape
        (rows, nv) (held between samples). Ctrl-C raised inside gives an empty outcome.
    """
    wall = time.perf_counter()
    try:
        return _run(st, wall)
    except KeyboardInterrupt:
        st.stop.requested = st.stop.requested or "SIGINT"
        return Outcome(None, 0, 0, wall)


def _run(st: Stepping, wall: float) -> Outcome:
    loop = st.loop
    sc, plant = loop.scenario, loop.plant
    r = parse_rate(sc.controller.rate, st.h) if sc.controller.rate is not None else 1
    sensors = Sensors(
        sc.controller.sensor,
        [f.name for f in sc.followers],
        loop.offsets,
        st.n_steps // r + 1,
        per_joint,
    )
    fill = None
    if loop.nominal is not None:
        loop.nominal.bind(st.buf.nominal)
        fill = loop.nominal.fill
    aba, model, data, _ = plant.forward_dynamics_call()
    driver = SampledDriver(st.buf, aba, model, data, r, sensors, fill)
    n_rows = st.rec.shape[0]
    meas = (record_buffer((n_rows, plant.nv)), record_buffer((n_rows, plant.nv)))
    fault, k_done, rows_done = run_sampled(
        driver,
        st.stream,
        st.n_steps,
        st.every,
        st.rec,
        st.rec_eta,
        st.rec_v,
        meas,
        st.fault,
        st.faults,
        st.continue_saturation,
        st.stop,
        st.on_row,
    )
    return Outcome(fault, k_done, rows_done, wall, meas)


__all__ = ["run_sampled_loop"]
