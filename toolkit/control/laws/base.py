"""What a control law is: its gains, its declaration, and its data for one follower.

A law is a :class:`Law` declaration: a name, a frozen :class:`LawGains`
dataclass, one kernel compiled with :func:`~toolkit.control.laws.native.law_kernel`,
and the sizes of its adaptive state, constants and scratch. The kernel is
evaluated per follower at every RK4 stage; its ``py_func`` (the same source, run
by Python) is the readable reference. Example (a complete law)::

    @dataclass(frozen=True)
    class PDGains(LawGains):
        kp: float = gain(100.0, "N·m/rad", "position gain")
        kd: float = gain(10.0, "N·m·s/rad", "velocity gain")

    KP, KD = PDGains.rows("kp", "kd")

    @law_kernel
    def pd_kernel(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
        for j in range(q.shape[0]):
            z1 = q[j] - ref[Q_R, j]
            tau[j] = -gains[KP, j] * z1 - gains[KD, j] * (qd[j] - ref[DQ_R, j])
            diag[D_Z1, j], diag[D_R, j], diag[D_Z2, j] = z1, ref[DQ_R, j], qd[j] - ref[DQ_R, j]

    LAW = Law("my_pd", PDGains, pd_kernel, summary="PD on the observer reference")
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from toolkit.control.laws.layout import PER_JOINT_SIGNALS, STANDARD_SIGNALS
from toolkit.control.laws.native import is_law_kernel
from toolkit.errors import ControllerError, GainError

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
"""Law and signal names: lower-case letters, digits and ``_`` (they name files and TOML keys)."""
RESERVED_SIGNALS = frozenset((*PER_JOINT_SIGNALS, "t", "eta", "v", "q_leader", "W_norm"))
"""Record names a law's own signal may not take."""
MAX_PER_JOINT = 1024
"""Longest per-joint gain list."""


def gain(
    default: float,
    unit: str,
    doc: str,
    *,
    minimum: float = 0.0,
    strict: bool = True,
    maximum: float | None = None,
) -> Any:
    """A gain field of a :class:`LawGains` dataclass.

    Args:
        default: Default value (a number; a scenario may give one per joint).
        unit: Unit, e.g. ``"N·m/rad"`` (``"-"`` for none).
        doc: One line saying what it does.
        minimum: Lower bound.
        strict: The value must exceed ``minimum`` (else it may equal it).
        maximum: Upper bound (inclusive), or ``None``.
    """
    meta = {"unit": unit, "doc": doc, "minimum": minimum, "strict": strict, "maximum": maximum}
    return field(default=default, metadata=meta)


class GainInfo(NamedTuple):
    """Description of one gain field (``elteam laws`` prints these).

    Attributes:
        name: Field name.
        default: Default value.
        unit: Unit.
        doc: What it does.
        bounds: The accepted range, e.g. ``"> 0"``.
    """

    name: str
    default: Any
    unit: str
    doc: str
    bounds: str


def fits_joints(value: float | tuple[float, ...], p: int) -> bool:
    """Whether a gain value fits a follower of ``p`` joints: a number, one entry (for
    every joint), or one entry per joint. The one per-joint length rule, used by
    :meth:`LawGains.matrix` and by the scenario for a follower's own gains."""
    return not isinstance(value, tuple) or len(value) in (1, p)


def _bounds(meta: dict) -> str:
    low = f"{'>' if meta['strict'] else '>='} {meta['minimum']:g}"
    return low if meta["maximum"] is None else f"{low}, <= {meta['maximum']:g}"


@dataclass(frozen=True)
class LawGains:
    """Base of a law's gains: a frozen dataclass whose fields are :func:`gain` fields.

    Every field holds a number, or a tuple of one number per joint. Values are
    checked at construction; a bad one raises :class:`~toolkit.errors.GainError`
    naming the law, the field and the value. A kernel reads gains as rows of a
    (n_fields, p) matrix, in field order (see :meth:`rows`).
    """

    law_name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if "unit" not in f.metadata:
                raise ControllerError(
                    f"{type(self).__name__}.{f.name}: declare every gain with gain(default, unit, "
                    "doc)"
                )
            object.__setattr__(self, f.name, self._checked(f, getattr(self, f.name)))

    @classmethod
    def _label(cls) -> str:
        return cls.law_name or cls.__name__

    def _checked(self, f: dataclasses.Field, value: Any) -> float | tuple[float, ...]:
        if isinstance(value, (list, tuple, np.ndarray)):
            items = list(np.asarray(value, dtype=object).ravel()) if len(value) else []
            if not items or len(items) > MAX_PER_JOINT:
                raise GainError(
                    self._label(), f.name, value, f"give a number or 1..{MAX_PER_JOINT} per joint"
                )
            return tuple(self._scalar(f, v, value) for v in items)
        return self._scalar(f, value, value)

    def _scalar(self, f: dataclasses.Field, v: Any, shown: Any) -> float:
        meta = f.metadata
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise GainError(self._label(), f.name, shown, f"must be a number [{meta['unit']}]")
        x = float(v)
        low, high = meta["minimum"], meta["maximum"]
        ok = math.isfinite(x) and (x > low if meta["strict"] else x >= low)
        ok = ok and (high is None or x <= high)
        if not ok:
            raise GainError(
                self._label(), f.name, shown, f"must be finite and {_bounds(meta)} [{meta['unit']}]"
            )
        return x

    @classmethod
    def rows(cls, *names: str) -> tuple[int, ...]:
        """Row index of each named gain in the kernel's ``gains`` matrix."""
        order = [f.name for f in dataclasses.fields(cls)]
        for name in names:
            if name not in order:
                raise ControllerError(f"{cls.__name__} has no gain {name!r}; it has {order}")
        return tuple(order.index(name) for name in names)

    @classmethod
    def describe(cls) -> tuple[GainInfo, ...]:
        """Name, default, unit, doc and bounds of every gain."""
        return tuple(
            GainInfo(f.name, f.default, f.metadata["unit"], f.metadata["doc"], _bounds(f.metadata))
            for f in dataclasses.fields(cls)
        )

    def matrix(self, p: int) -> np.ndarray:
        """The gains broadcast per joint. Shape (n_fields, p).

        Raises:
            GainError: for a per-joint tuple whose length is not ``p``.
        """
        out = np.empty((len(dataclasses.fields(self)), p))
        for k, f in enumerate(dataclasses.fields(self)):
            value = getattr(self, f.name)
            if not fits_joints(value, p):
                raise GainError(
                    self._label(), f.name, value, f"has {len(value)} entries for {p} joints"
                )
            out[k] = value
        return out

    def to_dict(self) -> dict[str, float | list[float]]:
        """Plain-data form (tuples as lists)."""
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in dataclasses.fields(self)
        }


class Signal(NamedTuple):
    """A diagnostic signal a law declares; the simulation records it per joint.

    Attributes:
        name: Record name (see :data:`NAME_PATTERN`; not one of :data:`RESERVED_SIGNALS`).
        unit: Unit.
        doc: What it is.
    """

    name: str
    unit: str
    doc: str


class FollowerContext(NamedTuple):
    """What a law may use to size its constants for one follower.

    Attributes:
        index: Follower index.
        name: Follower name.
        p: Joints.
        lower: Joint lower limits [rad]. Shape (p,).
        upper: Joint upper limits [rad]. Shape (p,).
        velocity: Joint speed limits [rad/s]. Shape (p,).
        effort: Effort limits [N·m]. Shape (p,).
        network: RBF options of the scenario (``nodes``, ``width``, ``centers``).
    """

    index: int
    name: str
    p: int
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    network: Any


class FollowerLaw(NamedTuple):
    """A law's data for one follower.

    Attributes:
        law: The law.
        gains: Its gains.
        gain_matrix: Gains per joint. Shape (n_gains, p).
        consts: The law's constants. 2-D.
        n_state: Length of the adaptive state.
        n_scratch: Length of the scratch.
        p: Joints.
    """

    law: Law
    gains: LawGains
    gain_matrix: np.ndarray
    consts: np.ndarray
    n_state: int
    n_scratch: int
    p: int


def _no_constants(ctx: FollowerContext) -> np.ndarray:
    return np.zeros((0, 0))


def _zero(p: int, consts: np.ndarray) -> int:
    return 0


@dataclass(frozen=True)
class Law:
    """A control law declaration.

    Attributes:
        name: Registered name (see :data:`NAME_PATTERN`).
        gains: Its :class:`LawGains` subclass; its defaults are the law's defaults.
        kernel: The kernel, compiled with ``law_kernel`` (``njit(LAW_SIGNATURE,
            cache=True)``). It must write ``tau``, ``dstate`` and every ``diag`` row:
            ``Z1 = q - q_r``, ``Z2``, ``r`` and then its own :attr:`signals`.
        summary: One line for ``elteam laws``.
        signals: Its own diagnostic signals, recorded after ``Z1, Z2, r``.
        barrier: A ``Z1`` on or beyond the envelope stops the run (the BLF laws, whose
            barrier term is singular there). The simulation checks it before the law
            is called. Without it, crossings are only counted in the metrics.
        needs_nominal: The kernel reads a nominal model ``M_n, h_n`` (from the
            scenario's ``[controller.nominal]``): a model-based law.
        constants: ``constants(ctx) -> array``: the law's constant block for a follower.
        state_size: ``state_size(p, consts) -> int``: length of the adaptive state.
        scratch_size: ``scratch_size(p, consts) -> int``: length of the scratch.
        origin: Where it came from (set by the registry).
    """

    name: str
    gains: type[LawGains]
    kernel: Any
    summary: str = ""
    signals: tuple[Signal, ...] = ()
    barrier: bool = False
    needs_nominal: bool = False
    constants: Callable[[FollowerContext], np.ndarray] = _no_constants
    state_size: Callable[[int, np.ndarray], int] = _zero
    scratch_size: Callable[[int, np.ndarray], int] = _zero
    origin: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise ControllerError(
                f"law name {self.name!r}: use 1-40 lower-case letters, digits or '_', "
                "starting with a letter"
            )
        g = self.gains
        if not (isinstance(g, type) and issubclass(g, LawGains) and dataclasses.is_dataclass(g)):
            raise ControllerError(
                f"{self.name}: gains must be a frozen dataclass deriving from LawGains, got {g!r}"
            )
        bound = g.__dict__.get("law_name", "")
        if bound and bound != self.name:
            raise ControllerError(
                f"{self.name}: the gains class {g.__name__} already belongs to law {bound!r}; "
                "give each law its own class (a subclass will do)"
            )
        if not is_law_kernel(self.kernel):
            raise ControllerError(
                f"{self.name}: the kernel {self.kernel!r} is not compiled for LAW_SIGNATURE; "
                "decorate it with @law_kernel"
            )
        object.__setattr__(self, "signals", tuple(Signal(*s) for s in self.signals))
        names = [s.name for s in self.signals]
        for s in names:
            if not NAME_PATTERN.match(s) or s in RESERVED_SIGNALS:
                raise ControllerError(
                    f"{self.name}: signal name {s!r} is not allowed (lower-case, not one of "
                    f"{sorted(RESERVED_SIGNALS)})"
                )
        if len(set(names)) != len(names):
            raise ControllerError(f"{self.name}: signal names must be unique, got {names}")
        for what in ("constants", "state_size", "scratch_size"):
            if not callable(getattr(self, what)):
                raise ControllerError(f"{self.name}: {what} must be callable")
        g.law_name = self.name  # gain errors name the law from now on

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Names of the ``diag`` rows: ``Z1, Z2, r`` and the law's own."""
        return (*STANDARD_SIGNALS, *(s.name for s in self.signals))

    @property
    def n_diag(self) -> int:
        """Rows of ``diag``."""
        return len(STANDARD_SIGNALS) + len(self.signals)

    @property
    def reference(self) -> Callable:
        """The kernel's Python source function, the readable reference."""
        return self.kernel.py_func

    def make_gains(self, **values: Any) -> LawGains:
        """The law's gains: its defaults with ``values`` replaced (checked)."""
        known = [f.name for f in dataclasses.fields(self.gains)]
        for k in values:
            if k not in known:
                raise ControllerError(f"{self.name} has no gain {k!r}; its gains are {known}")
        return dataclasses.replace(self.gains(), **values)

    def for_follower(self, gains: LawGains, ctx: FollowerContext) -> FollowerLaw:
        """The law's data for one follower.

        Raises:
            ControllerError: for gains of another law, or bad sizes from the law.
            GainError: for a per-joint gain of the wrong length.
        """
        if type(gains) is not self.gains:
            raise ControllerError(
                f"{self.name}: gains of type {type(gains).__name__}, expected {self.gains.__name__}"
            )
        consts = np.ascontiguousarray(self.constants(ctx), dtype=float)
        if consts.ndim != 2 or not np.all(np.isfinite(consts)):
            raise ControllerError(
                f"{self.name}: constants() must return a finite 2-D array, got shape {consts.shape}"
            )
        sizes = []
        for what in (self.state_size, self.scratch_size):
            k = what(ctx.p, consts)
            if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
                raise ControllerError(f"{self.name}: {what.__name__}() gave {k!r}, not a size")
            sizes.append(int(k))
        return FollowerLaw(self, gains, gains.matrix(ctx.p), consts, *sizes, ctx.p)
