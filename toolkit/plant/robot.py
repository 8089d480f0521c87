"""One robot arm: a checked URDF turned into a fixed-base Pinocchio model.

Two entry points:

* :func:`load_robot` accepts a URDF file path or URDF XML text and checks it
  strictly (below).
* :func:`~toolkit.plant.sources.resolve_robot` (in :mod:`toolkit.plant.sources`) is
  what a scenario uses. It also takes a built-in name (``follower_1`` …
  ``follower_4``, the Table-2 arms, which keep priority) or an
  `example-robot-data <https://github.com/Gepetto/example-robot-data>`_ name
  (``ur5``, ``panda``, ``so100``, ``kinova``, ``z1``, ``xarm7``,
  ``double_pendulum``, …), and it adapts the description before the checks, as its
  :class:`~toolkit.plant.adapt.RobotOverrides` say:

  - ``joints=[...]`` keeps only these movable joints, ``lock={name: value}``
    locks joints at a value [rad] or [m]. Locked joints are removed with
    ``pinocchio.buildReducedModel`` (their bodies are welded to their parents
    at the locked value). A joint excluded by ``joints`` and not given in
    ``lock`` is locked at 0 clipped into its limits.
  - ``continuous`` joints become ``revolute`` joints (so nq = nv). Their limits
    are the URDF's ``<limit lower upper>`` when it gives a range, else ±π. The
    simulator treats the angle as a real number (no wrapping), so the limits
    only bound the leader and size the RBF network; the plant never clips q.
  - ``effort``, ``velocity``, ``lower``, ``upper`` override the URDF's
    ``<limit>`` of every kept joint (a number for all, or one per kept joint in
    velocity order), e.g. for ``double_pendulum`` whose URDF has effort 0.
  - ``armature`` adds a reflected rotor inertia [kg·m²] to each kept joint
    (``pinocchio.Model.armature``, added to the diagonal of M by ``crba`` and
    ``aba``). URDF has no field for it, so it is 0 unless given; geared arms
    have armatures of order 0.01–0.5 kg·m² that the URDF omits, and which
    matter for light distal joints (see docs/robots.md, "Gains").
  - Properties 1 and 2 of the paper are checked on 20 sampled states
    (``validate=True``); a model that fails them is refused.

:func:`load_robot` parses the text itself first with a safe XML parser (no DTD,
no entity expansion, no network) and checks what the toolkit needs from a
follower, so that a bad description fails with a
:class:`~toolkit.errors.RobotModelError` that names the file, the problem and
the fix, rather than with a silent zero mass or an opaque parser message:

* the file exists, is UTF-8 and is well-formed XML (line and column reported);
* the root element is ``<robot>`` and every joint names existing links;
* there is at least one movable joint;
* no ``floating`` joint (followers have a fixed base);
* only ``revolute``, ``prismatic`` and ``fixed`` joints, so that nq = nv
  (``continuous`` and ``planar`` joints are refused; :func:`~toolkit.plant.sources.resolve_robot`
  converts ``continuous`` ones);
* every movable joint has ``<limit>`` with positive ``effort`` and ``velocity``
  and ``lower < upper``;
* every link moved by a joint has an ``<inertial>`` with positive mass and a
  positive-definite rotational inertia that satisfies the triangle
  inequalities; every other ``<inertial>`` is at least physically consistent.

The model is then built with ``pinocchio.buildModelFromXML`` from the text, so
mesh files are never needed for dynamics (``package://`` roots are only
recorded, in :attr:`Robot.package_dirs`, for the replay). ``<mimic>`` tags are
ignored (a mimic joint is an independent joint), and so are ``<dynamics damping
friction>``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio
from lxml import etree

from toolkit.errors import RobotModelError, RobotOptionError
from toolkit.plant.adapt import (
    Recipe,
    apply_limit_overrides,
    convert_continuous,
    lock_values,
    locked_as_fixed,
    locked_joints,
    movable_order,
    quiet_parser,
    total_armature,
)
from toolkit.plant.urdf_checks import check_structure, parse_urdf, read_urdf
from toolkit.urdf_gen import TABLE2, ArmParameters

__all__ = [
    "BUILTIN_ROBOTS",
    "KINDS",
    "TEXT_SOURCE",
    "JointLimits",
    "Robot",
    "RobotOptionError",
    "assemble",
    "builtin_urdf_text",
    "load_robot",
]

#: Source label of a robot given as URDF text.
TEXT_SOURCE = "<text>"
#: Source kinds :func:`~toolkit.plant.sources.resolve_robot` accepts.
KINDS = ("robot", "urdf", "urdf_text")

BUILTIN_ROBOTS: dict[str, ArmParameters] = {f"follower_{k + 1}": p for k, p in enumerate(TABLE2)}
"""Built-in robot names: the four Table-2 arms (:func:`builtin_urdf_text`)."""


def builtin_urdf_text(name: str) -> str:
    """The URDF text of the built-in robot ``name`` (a key of :data:`BUILTIN_ROBOTS`).

    It is the file shipped as ``toolkit/plant/builtin/<name>.urdf``, which
    :func:`toolkit.urdf_gen.arm_urdf_text` wrote and the tests hold equal to its
    output, so that a run need not import the URDF writer (yourdfpy and trimesh,
    0.8 s); it is generated when the file is missing.

    Raises:
        KeyError: ``name`` is no built-in robot.
    """
    from importlib import resources

    params = BUILTIN_ROBOTS[name]
    try:
        return resources.files("toolkit.plant").joinpath(f"builtin/{name}.urdf").read_text("utf-8")
    except OSError:
        from toolkit.urdf_gen import arm_urdf_text

        return arm_urdf_text(params)


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Joint limits of a robot, in joint order (read-only arrays; compared by identity).

    Attributes:
        lower: Lower position limits [rad] or [m]. Shape (nv,).
        upper: Upper position limits [rad] or [m]. Shape (nv,).
        velocity: Velocity limits [rad/s] or [m/s]. Shape (nv,).
        effort: Effort limits [N·m] or [N]. Shape (nv,).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity", "effort"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


class Robot:
    """A fixed-base robot arm with nq = nv, checked and ready for dynamics.

    Build it with :func:`load_robot` or :func:`~toolkit.plant.sources.resolve_robot`. The object is
    read-only; its ``model`` is a Pinocchio model that callers must not modify.
    Its gravity is Pinocchio's default; :class:`toolkit.plant.team.TeamPlant`
    sets its own. Robots pickle by their recipe (URDF text and options).
    """

    __slots__ = (
        "_joint_names",
        "_limits",
        "_locked",
        "_model",
        "_name",
        "_notices",
        "_package_dirs",
        "_reach",
        "_recipe",
        "_source",
        "_urdf_dir",
        "_urdf_text",
    )

    def __init__(
        self,
        name: str,
        model: pinocchio.Model,
        urdf_text: str,
        source: str,
        *,
        urdf_dir: str | None = None,
        package_dirs: Sequence[str] = (),
        locked: Mapping[str, float] | None = None,
        recipe: Recipe | None = None,
        notices: Sequence[str] = (),
    ) -> None:
        """Wrap a checked model; build one with :func:`load_robot` or ``resolve_robot``.

        Args:
            name: Robot name.
            model: Fixed-base Pinocchio model with nq = nv.
            urdf_text: URDF XML whose movable joints are exactly the model's.
            source: File path or ``"<text>"``.
            urdf_dir: Folder of the URDF file (relative mesh paths), or ``None``.
            package_dirs: Package roots for ``package://`` meshes.
            locked: Joints locked out of the model, with their values.
            recipe: How to rebuild the robot (pickling); default from ``urdf_text``.
            notices: What loading it announced (see :attr:`notices`).
        """
        self._notices = tuple(str(n) for n in notices)
        self._name = name
        self._model = model
        self._urdf_text = urdf_text
        self._source = source
        self._urdf_dir = urdf_dir
        self._package_dirs = tuple(str(p) for p in package_dirs)
        self._locked = dict(locked or {})
        self._recipe = recipe or Recipe(urdf_text, source, name, urdf_dir=urdf_dir)
        self._joint_names = tuple(str(n) for n in model.names[1:])
        self._limits = JointLimits(
            lower=np.array(model.lowerPositionLimit),
            upper=np.array(model.upperPositionLimit),
            velocity=np.array(model.velocityLimit),
            effort=np.array(model.effortLimit),
        )
        self._reach = _reach(model)

    @property
    def name(self) -> str:
        """Robot name (``name=`` argument, else the URDF's ``<robot name>``)."""
        return self._name

    @property
    def model(self) -> pinocchio.Model:
        """Fixed-base Pinocchio model (do not modify)."""
        return self._model

    @property
    def urdf_text(self) -> str:
        """URDF XML text of the model: its movable joints are exactly the model's.

        For :func:`load_robot`, the text as given. When :func:`~toolkit.plant.sources.resolve_robot`
        adapted the description, the adapted text: converted continuous joints,
        overridden limits, and each locked joint written as a ``fixed`` joint
        whose origin includes the locked value (``<mimic>`` tags dropped).
        """
        return self._urdf_text

    @property
    def source(self) -> str:
        """File path the URDF came from, or ``"<text>"``."""
        return self._source

    @property
    def urdf_dir(self) -> str | None:
        """Absolute folder of the URDF file (for relative mesh paths), or ``None`` for text."""
        return self._urdf_dir

    @property
    def package_dirs(self) -> tuple[str, ...]:
        """Absolute package roots for ``package://`` mesh URIs (replay only)."""
        return self._package_dirs

    @property
    def notices(self) -> tuple[str, ...]:
        """One line per thing loading accepted but the user should know: a name the
        upstream loader maps to another robot, a floating base dropped, a link no
        kept joint moves whose inertia is not physical. The caller prints them."""
        return self._notices

    @property
    def locked(self) -> dict[str, float]:
        """Joints locked out of the model and their values [rad] or [m] (a copy)."""
        return dict(self._locked)

    @property
    def reach(self) -> float:
        """Upper bound of the distance from the base origin to any joint, frame or COM [m].

        The sum of joint-placement translation norms along each kinematic chain,
        plus the farthest frame or centre of mass past the last joint; it holds
        in every configuration.
        """
        return self._reach

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, in velocity order. Length nv."""
        return self._joint_names

    @property
    def limits(self) -> JointLimits:
        """Joint limits read from the model."""
        return self._limits

    @property
    def nq(self) -> int:
        """Configuration dimension (= nv)."""
        return int(self._model.nq)

    @property
    def nv(self) -> int:
        """Velocity dimension (number of movable joints)."""
        return int(self._model.nv)

    def __repr__(self) -> str:
        return f"Robot(name={self._name!r}, nv={self.nv}, source={self._source!r})"

    def __reduce__(self):
        """Pickle by recipe (Pinocchio objects are rebuilt on unpickling)."""
        return (assemble, (self._recipe,))


def _reach(model: pinocchio.Model) -> float:
    dist = np.zeros(model.njoints)
    best = 0.0
    for j in range(1, model.njoints):
        dist[j] = dist[model.parents[j]] + float(
            np.linalg.norm(model.jointPlacements[j].translation)
        )
        lever = float(np.linalg.norm(model.inertias[j].lever))
        best = max(best, dist[j] + lever)
    for frame in model.frames:
        d = dist[frame.parentJoint] + float(np.linalg.norm(frame.placement.translation))
        best = max(best, d)
    return best


def load_robot(source: str | os.PathLike[str], *, name: str | None = None) -> Robot:
    """Load and check a fixed-base robot from a URDF file or URDF text.

    Args:
        source: Path of a URDF file, or URDF XML text (recognised by a leading
            ``<`` after whitespace).
        name: Robot name; default the URDF's ``<robot name>``, else the file stem.

    Returns:
        The checked robot.

    Raises:
        RobotModelError: The file is missing or unreadable, the XML is malformed,
            or the description is unusable (see the module docstring). The
            message names the file and the problem, and says how to fix it.
    """
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return _build(source.lstrip(), TEXT_SOURCE, name)
    path = Path(source)
    text = read_urdf(path, str(source))
    return _build(
        text, str(source), name, default_name=path.stem, urdf_dir=str(path.resolve().parent)
    )


def _build(
    text: str,
    source: str,
    name: str | None,
    default_name: str = "robot",
    urdf_dir: str | None = None,
) -> Robot:
    recipe = Recipe(text, source, name, default_name, urdf_dir=urdf_dir)
    return assemble(recipe)


def _build_model(text: str, source: str) -> pinocchio.Model:
    try:
        with quiet_parser() as said:
            model = pinocchio.buildModelFromXML(text)
    except Exception as exc:  # Pinocchio reports all URDF failures as ValueError/RuntimeError
        parser = f"; the URDF parser said: {said.first_line()}" if said.first_line() else ""
        raise RobotModelError(
            source,
            f"Pinocchio could not build a model from the URDF ({exc}){parser}; check the "
            "link tree (one root, no loops, every link reached)",
        ) from exc
    if model.nq != model.nv:  # pragma: no cover - excluded by the joint-type check
        raise RobotModelError(
            source, f"nq={model.nq} != nv={model.nv}; use only revolute, prismatic and fixed joints"
        )
    return model


def assemble(recipe: Recipe) -> Robot:
    """Parse, adapt, check and build a robot from its recipe (Properties 1 and 2 unchecked).

    :func:`load_robot` and :func:`~toolkit.plant.sources.resolve_robot` build their
    robots with it, and a robot unpickles through it.

    Raises:
        RobotModelError: The description is unusable (see the module docstring).
        RobotOptionError: An override does not fit the model.
    """
    src, overrides = recipe.source, recipe.overrides
    root = parse_urdf(recipe.text, src)
    has_continuous = any(j.get("type") == "continuous" for j in root.findall("joint"))
    adapted = bool((recipe.convert_continuous and has_continuous) or overrides.adapts)
    values: dict[str, float] = {}
    if not adapted:  # the text as given (resolve_robot only adds hints to the messages)
        notices = check_structure(root, src, hint=recipe.convert_continuous)
        text = recipe.text
        model = _build_model(text, src)
    else:
        order = movable_order(root, recipe.text)
        locked = locked_joints(recipe, order)
        if recipe.convert_continuous:
            convert_continuous(root)
        kept = [n for n in order if n not in locked]
        apply_limit_overrides(root, kept, overrides.limits, src)
        notices = check_structure(root, src, locked=locked, hint=True)
        full_text = etree.tostring(root, encoding="unicode")
        full = _build_model(full_text, src)
        values = lock_values(full, locked, src)
        if values:
            ids = [full.getJointId(n) for n in values]
            q_ref = pinocchio.neutral(full)
            for n, v in values.items():
                q_ref[full.idx_qs[full.getJointId(n)]] = v
            text = locked_as_fixed(root, values)
            try:
                model = pinocchio.buildReducedModel(full, ids, q_ref)
            except ValueError:
                # Pinocchio refuses to reduce when a locked joint's frame shares its name
                # with another frame (SO-100: joint and link "gripper"); the URDF with the
                # locked joints written as fixed ones gives the same model.
                model = _build_model(text, src)
        else:
            model, text = full, full_text
    if overrides.armature is not None:
        model.armature = total_armature(overrides.armature, model, src)
    robot_name = recipe.name or root.get("name") or recipe.default_name
    model.name = robot_name
    robot = Robot(
        robot_name,
        model,
        text,
        src,
        urdf_dir=recipe.urdf_dir,
        package_dirs=overrides.package_dirs,
        locked=values,
        recipe=recipe,
        notices=(*recipe.notices, *notices),
    )
    return robot
