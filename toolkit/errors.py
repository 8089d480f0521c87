"""Exceptions of the toolkit.

Every error the toolkit raises on purpose derives from :class:`ToolkitError`.
Errors carry the offending values as attributes, and their message says how to
mend the input.
"""

from __future__ import annotations

import reprlib
from collections.abc import Sequence
from typing import Any

_REPR = reprlib.Repr()
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 8
_REPR.maxstring = _REPR.maxother = 80
_REPR.maxlevel = 3


class ToolkitError(Exception):
    """Root of every error raised on purpose by the toolkit.

    Errors pickle with their message and attributes intact, so that one raised in a
    sweep worker (process pool or Dask) reaches the parent as the same error.
    """

    def __reduce__(self):
        # The subclasses' constructors take other arguments than ``self.args``
        # (the formatted message), so rebuild without calling them.
        return (_rebuild, (type(self), self.args, self.__dict__))


def _rebuild(cls: type, args: tuple, state: dict) -> ToolkitError:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


class ScenarioError(ToolkitError, ValueError):
    """A scenario field is missing, mistyped or out of range.

    Attributes:
        field: Dotted name of the offending field, e.g. ``"graph.edges[2].delay"``.
        value: The offending value (may be ``None`` when the field is missing).
    """

    def __init__(self, field: str, message: str, value: Any = None) -> None:
        self.field = field
        self.value = value
        shown = "" if value is None else f" (got {short_repr(value)})"
        super().__init__(f"{field}: {message}{shown}")


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to at most ``limit`` characters, for an error message.

    A huge offending value (a list of 10^6 rows) is never repr'd in full (:mod:`reprlib`).
    """
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class GraphError(ToolkitError, ValueError):
    """The communication graph is malformed or violates Assumption 1.

    Attributes:
        unreachable: Follower names no directed path from the leader reaches.
    """

    def __init__(self, message: str, unreachable: tuple[str, ...] = ()) -> None:
        self.unreachable = unreachable
        super().__init__(message)


class LeaderError(ToolkitError, ValueError):
    """The exosystem violates Assumption 3 or has inconsistent shapes.

    Attributes:
        eigenvalues: Eigenvalues of S, when relevant.
    """

    def __init__(self, message: str, eigenvalues: Any = None) -> None:
        self.eigenvalues = eigenvalues
        super().__init__(message)


class ConstraintError(ToolkitError, ValueError):
    """A BLF envelope is infeasible (non-positive bound or Z1(0) outside).

    Attributes:
        follower: Index of the offending follower (0-based), if known.
        joint: Index of the offending joint (0-based), if known.
        time: Time [s] at which the envelope fails, if known.
    """

    def __init__(
        self,
        message: str,
        follower: int | None = None,
        joint: int | None = None,
        time: float | None = None,
    ) -> None:
        self.follower = follower
        self.joint = joint
        self.time = time
        super().__init__(message)


class ControllerError(ToolkitError, ValueError):
    """Unknown controller name, a malformed law declaration or invalid gains."""


class GainError(ControllerError):
    """A gain of a control law is out of range or of the wrong type.

    Attributes:
        law: Name of the law (or of its gains class, before the law is declared).
        field: The gain's name.
        value: The offending value.
    """

    def __init__(self, law: str, field: str, value: Any, message: str) -> None:
        self.law = law
        self.field = field
        self.value = value
        super().__init__(f"{law}: gain {field} = {short_repr(value)}: {message}")


class PluginError(ControllerError):
    """A law plug-in cannot be loaded, or is refused (e.g. it imports the plant).

    Attributes:
        source: The plug-in file, module or entry point.
    """

    def __init__(self, source: str, message: str) -> None:
        self.source = source
        super().__init__(f"{source}: {message}")


class RobotModelError(ToolkitError, ValueError):
    """A robot description cannot be used as a follower.

    Attributes:
        source: The file path or robot name the model came from.
    """

    def __init__(self, source: str, message: str) -> None:
        self.source = source
        super().__init__(f"{source}: {message}")


class RobotOptionError(RobotModelError):
    """A robot option (name, ``joints``, ``lock``, a limit override) is unusable.

    Attributes:
        source: The file path or robot name the model came from.
        option: The option at fault: ``"robot"``, ``"joints"``, ``"lock"``,
            ``"effort"``, ``"velocity"``, ``"lower"``, ``"upper"``, ``"armature"``
            or ``"package_dirs"``.
        value: The offending value.
        choices: What would have been accepted (robot names, joint names), if any.
    """

    def __init__(
        self,
        source: str,
        option: str,
        message: str,
        value: Any = None,
        choices: Sequence[str] = (),
    ) -> None:
        self.option = option
        self.value = value
        self.choices = tuple(choices)
        super().__init__(source, message)


class RecordError(ToolkitError, ValueError):
    """A results file is missing, torn, or carries forbidden content."""


class ReplayError(ToolkitError, ValueError):
    """A record cannot be replayed, or a replay page or server is unsafe."""


class OutputError(ToolkitError, ValueError):
    """An output path cannot be used: a file where a folder is needed, a folder
    where a file is needed, or a folder that cannot be created.

    Attributes:
        path: The offending path.
    """

    def __init__(self, path: object, message: str) -> None:
        self.path = path
        super().__init__(f"{path}: {message}")


class SimulationFault(ToolkitError):
    """A run stopped on a numerical fault.

    Attributes:
        kind: Fault kind, e.g. ``"barrier"``, ``"non_finite"``, ``"plant"``.
        time: Simulation time [s] of the fault.
        follower: Follower index (0-based) or ``None``.
        joint: Joint index (0-based) or ``None``.
    """

    def __init__(
        self,
        kind: str,
        time: float,
        message: str,
        follower: int | None = None,
        joint: int | None = None,
    ) -> None:
        self.kind = kind
        self.time = time
        self.follower = follower
        self.joint = joint
        super().__init__(message)


class DeployError(ToolkitError, ValueError):
    """A deployment cannot start or go on: a missing transport package, a refused
    endpoint or listen address, an unusable key or certificate file, a channel
    model that cannot run on a real wire.

    The message names the offending value and says how to mend it (the flag to
    pass, the package to install, the file mode to set).
    """
