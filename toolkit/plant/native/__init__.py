"""Pinocchio's C++ ``aba`` for compiled code: a small shim, built on first use.

* ``shim.cpp``: the C interface (a handle on serialized models, ``aba``, and a nominal
  model's ``crba`` and ``nonLinearEffects``);
* :mod:`~toolkit.plant.native.build`: compiles it into a private per-user cache;
* :mod:`~toolkit.plant.native.library`: loads it, decides the run's path
  (``"native"`` or ``"python-aba"``);
* :mod:`~toolkit.plant.native.kernel`: the compiled physics (saturation, disturbance,
  ``aba`` through the shim's address);
* :mod:`~toolkit.plant.native.nominal_kernel`: a model-based law's nominal terms in
  compiled code.

A :class:`NativeDynamics` (from :meth:`toolkit.plant.TeamPlant.native_dynamics`) is the
plant's kernel handle: everything compiled code needs to apply a torque command to the
plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from toolkit.plant.native.build import NativeBuildError
from toolkit.plant.native.library import (
    ENV_NATIVE,
    ENV_THREADS,
    NATIVE,
    PYTHON_ABA,
    ModelHandle,
    NativePathError,
    build_pending,
    dynamics_path,
    native_mode,
    native_threads,
    shim,
    use_python_path,
)


@dataclass(frozen=True)
class NativeDynamics:
    """The plant's physics for compiled code (see ``kernel.accelerate``).

    Attributes:
        aba: Address of the shim's ``aba``.
        handle: Address of the plant's models in the shim.
        effort: Effort limits [N·m]. Shape (nv,).
        scale: Torque scale ``1 / (1 - f)`` of the disturbed plant.
        models: The shim's handle object (keeps ``handle`` valid while this lives).
        threads: Threads the shim's ``aba`` runs on for this handle (1 or 2).
    """

    aba: int
    handle: int
    effort: np.ndarray
    scale: float
    models: ModelHandle = field(repr=False, compare=False)
    threads: int = 1


__all__ = [
    "ENV_NATIVE",
    "ENV_THREADS",
    "NATIVE",
    "PYTHON_ABA",
    "ModelHandle",
    "NativeBuildError",
    "NativeDynamics",
    "NativePathError",
    "build_pending",
    "dynamics_path",
    "native_mode",
    "native_threads",
    "shim",
    "use_python_path",
]
