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

The noise of follower ``f`` comes from two streams of its own
(:func:`toolkit.channel.streams.stream` with ``f``'s name and ``SENSOR`` for ``q``,
``SENSOR_RATE`` for ``q'``), so a record is bit-identical wherever it runs. The noise
is drawn as the run reaches it, :data:`CHUNK_SAMPLES` samples at a time, and not at
all for a follower whose standard deviations are zero: a run holds one chunk, however
long, and a sample costs the same whatever the run's length. Sensor errors without
``controller.rate`` sample at every step.
"""

from __future__ import annotations

import numpy as np

from toolkit.channel.streams import SENSOR, SENSOR_RATE, stream
from toolkit.scenario.budget import NOISE_CHUNK
from toolkit.scenario.sensor import SensorSpec

CHUNK_SAMPLES = NOISE_CHUNK
"""Samples of noise drawn at once (the figure the memory estimate counts)."""


class _Stream:
    """One follower's noise of one kind, ``(samples, p)`` rows drawn chunk by chunk."""

    def __init__(self, seed: int, name: str, purpose: int, p: int, std: np.ndarray) -> None:
        self.seed, self.name, self.purpose, self.p, self.std = seed, name, purpose, p, std
        self.rng: np.random.Generator | None = None

    def rows(self, count: int) -> np.ndarray:
        """The next ``count`` rows of noise. Shape (count, p)."""
        if self.rng is None:
            self.rng = stream(self.seed, self.name, self.purpose)
        return self.rng.standard_normal((count, self.p)) * self.std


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
        self.nv = int(offsets[-1])
        self.samples = int(samples)
        self.q_std = per_joint(spec.q_std, offsets, "controller.sensor.q_std")
        self.qd_std = per_joint(spec.qd_std, offsets, "controller.sensor.qd_std")
        self.quantum = per_joint(spec.q_quantum, offsets, "controller.sensor.q_quantum")
        self.seed = spec.seed
        self.names = list(names)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.chunk = max(1, min(self.samples, CHUNK_SAMPLES))
        self.restart()

    def _streams(self) -> list[tuple[slice, _Stream | None, _Stream | None]]:
        """Per follower: its joints, and its ``q`` and ``q'`` noise streams (``None``: zero)."""
        out = []
        for i, name in enumerate(self.names):
            sl = slice(int(self.offsets[i]), int(self.offsets[i + 1]))
            p = sl.stop - sl.start
            if not (np.any(self.q_std[sl]) or np.any(self.qd_std[sl])):
                out.append((sl, None, None))  # no noise: nothing drawn
                continue
            q = _Stream(self.seed, name, SENSOR, p, self.q_std[sl])
            qd = _Stream(self.seed, name, SENSOR_RATE, p, self.qd_std[sl])
            out.append((sl, q, qd))
        return out

    def restart(self) -> None:
        """Draw the noise from the first sample again."""
        self.streams = self._streams()
        self.start = -self.chunk  # first sample of the chunk held
        self.block_q = np.zeros((self.chunk, self.nv))
        self.block_qd = np.zeros((self.chunk, self.nv))

    def _next_chunk(self) -> None:
        self.start += self.chunk
        count = min(self.chunk, self.samples - self.start)
        for sl, q, qd in self.streams:
            if q is not None:
                self.block_q[:count, sl] = q.rows(count)
                self.block_qd[:count, sl] = qd.rows(count)

    def noise(self, sample: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``q`` and ``q'`` noise of sample ``sample``. Shapes (nv,).

        Samples are drawn in order: a later one draws the chunks up to it, an earlier
        one than the chunk held starts the draws over.
        """
        if sample < self.start:
            self.restart()
        while sample >= self.start + self.chunk:
            self._next_chunk()
        r = sample - self.start
        return self.block_q[r], self.block_qd[r]

    def rows(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``q`` and ``q'`` noise of samples ``first .. first + count - 1``, as
        :meth:`noise` gives them one by one. Shapes (count, nv)."""
        out_q, out_qd = np.zeros((count, self.nv)), np.zeros((count, self.nv))
        i = 0
        while i < count:
            sample = first + i
            self.noise(sample)  # the chunk holding it
            r0 = sample - self.start
            take = min(count - i, self.chunk - r0)
            out_q[i : i + take] = self.block_q[r0 : r0 + take]
            out_qd[i : i + take] = self.block_qd[r0 : r0 + take]
            i += take
        return out_q, out_qd

    @property
    def noise_q(self) -> np.ndarray:
        """Every sample's ``q`` noise, drawn afresh (for inspection). Shape (samples, nv)."""
        return self._all()[0]

    @property
    def noise_qd(self) -> np.ndarray:
        """Every sample's ``q'`` noise, drawn afresh (for inspection). Shape (samples, nv)."""
        return self._all()[1]

    def _all(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd = np.zeros((self.samples, self.nv)), np.zeros((self.samples, self.nv))
        for sl, sq, sqd in self._streams():
            if sq is not None:
                q[:, sl] = sq.rows(self.samples)
                qd[:, sl] = sqd.rows(self.samples)
        return q, qd

    def measure(self, sample: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q')`` as measured at sample ``sample`` [rad], [rad/s]. Shapes (nv,)."""
        noise_q, noise_qd = self.noise(sample)
        qm = q + noise_q
        quant = self.quantum > 0
        if quant.any():
            qm[quant] = np.round(qm[quant] / self.quantum[quant]) * self.quantum[quant]
        return qm, qd + noise_qd
