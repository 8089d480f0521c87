"""What a sampled-data controller measures: ``controller.rate`` and ``[controller.sensor]``.

``controller.rate`` [Hz] makes each follower sample its measurements and
compute its torque at that rate, holding the torque between samples
(zero-order hold; see :mod:`toolkit.sim.drive_sampled`). ``[controller.sensor]``
adds measurement errors to what the law sees::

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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.channel.streams import SENSOR, stream
from toolkit.errors import ScenarioError


@dataclass(frozen=True)
class SensorSpec:
    """Measurement errors of every follower.

    Attributes:
        q_std: Standard deviation of the noise on ``q`` [rad]: a number, one per
            follower, or one list per follower (one per joint).
        qd_std: Standard deviation of the noise on ``q'`` [rad/s], the same shapes.
        q_quantum: Encoder resolution [rad]: ``q`` is rounded to a multiple of it
            (after the noise); ``0`` for none. The same shapes.
        seed: Root seed of the noise streams.
    """

    q_std: Any = 0.0
    qd_std: Any = 0.0
    q_quantum: Any = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        """Whether any error is non-zero."""
        return any(
            np.any(np.asarray(_flat(v)) != 0) for v in (self.q_std, self.qd_std, self.q_quantum)
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain form, as written in a scenario."""
        return {
            "q_std": _plain(self.q_std),
            "qd_std": _plain(self.qd_std),
            "q_quantum": _plain(self.q_quantum),
            "seed": self.seed,
        }


def _flat(v: Any) -> list[float]:
    if isinstance(v, (list, tuple)):
        return [x for item in v for x in _flat(item)]
    return [float(v)]


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


def parse_sensor(t: Any, where: str = "controller.sensor") -> SensorSpec:
    """``[controller.sensor]`` -> :class:`SensorSpec` (every value finite and >= 0)."""
    from toolkit.scenario import values as sc  # lazy: scenario imports this module

    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table", t)
    sc._known(t, where + ".", {"q_std", "qd_std", "q_quantum", "seed"})
    values = {}
    for key in ("q_std", "qd_std", "q_quantum"):
        values[key] = sc._nested(t.get(key, 0.0), f"{where}.{key}", nonneg=True)
    seed = sc._int(t.get("seed", 0), where + ".seed", 0, 2**63 - 1)
    return SensorSpec(values["q_std"], values["qd_std"], values["q_quantum"], seed)


def parse_rate(value: Any, step: float, where: str = "controller.rate") -> int:
    """``controller.rate`` [Hz] -> steps per sample (at most ``1 / step``, a whole number)."""
    from toolkit.scenario import values as sc

    rate = sc._num(value, where, positive=True)
    if rate > (1.0 / step) * (1 + 1e-9):
        raise ScenarioError(
            where, f"above 1/step = {1.0 / step:g} Hz; sample at most once per step", rate
        )
    period = 1.0 / rate
    every = round(period / step)
    if abs(every * step - period) > 1e-9 * max(period, 1.0):
        raise ScenarioError(
            where,
            f"the sample period {period:.6g} s is not a whole number of steps ({step} s)",
            rate,
        )
    return every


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
