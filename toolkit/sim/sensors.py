"""Measurement errors applied: each follower's noise and encoder quantisation, per sample.

``controller.rate`` [Hz] makes each follower sample its measurements and
compute its torque at that rate, holding the torque between samples
(zero-order hold; see :mod:`toolkit.sim.drive_sampled`). ``[controller.sensor]``
adds measurement errors to what the law sees (:class:`toolkit.scenario.sensor.SensorSpec`,
parsed with the sample rate in :mod:`toolkit.scenario.sensor`)::

    [controller]
    rate = 200.0                 # [Hz]; a whole number of steps per sample

    [controller.sensor]
    q_std = 1e-3                 # [rad], Gaussian; a number, one per follower or per joint
    qd_std = [0.01, 0.02, 0.01, 0.01]   # [rad/s]
    q_quantum = 1e-4             # [rad], encoder resolution (0: none)
    seed = 3

The noise of follower ``f`` comes from its own stream
(:func:`toolkit.channel.streams.stream` with ``f``'s name and ``SENSOR``), drawn
up front for every sample of the run, so a record is bit-identical wherever it
runs. Sensor errors without ``controller.rate`` sample at every step.
"""

from __future__ import annotations

import numpy as np

from toolkit.channel.streams import SENSOR, stream
from toolkit.scenario.sensor import SensorSpec


class Sensors:
    """The measurements every follower's law sees, per sample.

    Args:
        spec: The sensor errors.
        names: Follower names (key the streams).
        offsets: Joint offsets. Shape (n + 1,).
        samples: Samples of the run.
        per_joint: ``(value, offsets, where) -> (nv,)``, broadcasting a field.
    """

    def __init__(
        self, spec: SensorSpec, names: list[str], offsets: np.ndarray, samples: int, per_joint
    ) -> None:
        nv = int(offsets[-1])
        q_std = per_joint(spec.q_std, offsets, "controller.sensor.q_std")
        qd_std = per_joint(spec.qd_std, offsets, "controller.sensor.qd_std")
        self.quantum = per_joint(spec.q_quantum, offsets, "controller.sensor.q_quantum")
        self.noise_q = np.zeros((samples, nv))
        self.noise_qd = np.zeros((samples, nv))
        for i, name in enumerate(names):
            sl = slice(int(offsets[i]), int(offsets[i + 1]))
            rng = stream(spec.seed, name, SENSOR)
            p = sl.stop - sl.start
            self.noise_q[:, sl] = rng.standard_normal((samples, p)) * q_std[sl]
            self.noise_qd[:, sl] = rng.standard_normal((samples, p)) * qd_std[sl]

    def measure(self, sample: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q')`` as measured at sample ``sample`` [rad], [rad/s]. Shapes (nv,)."""
        qm = q + self.noise_q[sample]
        quant = self.quantum > 0
        if quant.any():
            qm[quant] = np.round(qm[quant] / self.quantum[quant]) * self.quantum[quant]
        return qm, qd + self.noise_qd[sample]
