"""The ``[controller]`` section: the laws, their gains, the RBF network, the nominal
model of model-based laws, sampled-data control and the sensor model."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from toolkit.control.laws import Law, LawGains, available_laws, get_law
from toolkit.errors import ControllerError, GainError, ScenarioError
from toolkit.scenario.caps import MAX_LIST
from toolkit.scenario.sensor import SensorSpec, parse_sensor
from toolkit.scenario.values import field_names, integer, known_keys, number, string


@dataclass(frozen=True)
class NetworkSpec:
    """RBF network options.

    Attributes:
        nodes: Number of nodes ``l``.
        width: Gaussian width ``sigma``, for ``centers = "paper"``.
        centers: ``"paper"`` (the paper's box) or ``"scaled"`` (from joint ranges).
    """

    nodes: int = 6
    width: float = 2.0
    centers: str = "paper"


@dataclass(frozen=True)
class NominalSpec:
    """The nominal model a model-based law gets (``[controller.nominal]``).

    It is built on the plant side, as a model of its own (never the plant's), from
    this description; by default each follower's own robot description.

    Attributes:
        robot: A robot name (built-in or example-robot-data) for the nominal model,
            or ``None`` for the follower's own description.
        urdf: A URDF file (relative to the scenario file) instead, or ``None``.
        printed: Use the paper's printed eq. (61) (Table-2 arms only; it has errata,
            see the README's "Notes on the paper").
        mass_scale: Factor on every link mass.
        inertia_scale: Factor on every link's rotational inertia about its centre of
            mass; ``None`` for ``mass_scale`` (a uniform change of density).
    """

    robot: str | None = None
    urdf: str | None = None
    printed: bool = False
    mass_scale: float = 1.0
    inertia_scale: float | None = None

    def describe(self) -> dict[str, Any]:
        """Plain-data form (the ``[controller.nominal]`` table)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


NOMINAL_KEYS = tuple(f.name for f in dataclasses.fields(NominalSpec))
"""Fields of ``[controller.nominal]``."""


@dataclass(frozen=True)
class ControllerSpec:
    """Control laws and gains.

    Attributes:
        law: The law a single run uses (a registered name).
        laws: The laws ``elteam run`` runs in turn.
        gains: Gains per law name, for the laws the scenario gives gains for;
            the others take their defaults (:meth:`gains_for`).
        network: RBF network options.
        nominal: The nominal model of model-based laws.
        rate: Sampled-data control [Hz]: each follower samples and computes its
            torque at this rate and holds it (zero-order hold); ``None``: the law
            is evaluated at every RK4 stage (continuous time).
        sensor: Measurement errors the law sees (:mod:`toolkit.scenario.sensor`).
        auto: The laws whose gains are derived from the model before the run
            (``gains.<law> = "auto"`` or ``{ auto = true, ... }``), each with the
            gain fields set by hand in its table (kept as set).
    """

    law: str
    laws: tuple[str, ...]
    gains: Mapping[str, LawGains]
    network: NetworkSpec = NetworkSpec()
    nominal: NominalSpec = NominalSpec()
    rate: float | None = None
    sensor: SensorSpec = field(default_factory=SensorSpec)
    auto: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def is_auto(self, law: str) -> bool:
        """Whether ``law``'s gains are derived from the model (``"auto"``)."""
        return law in dict(self.auto)

    def hand_set(self, law: str) -> tuple[str, ...]:
        """The gain fields of ``law`` set by hand in ``[controller.gains.<law>]``."""
        return dict(self.auto).get(law, ())

    @property
    def sampled(self) -> bool:
        """Sampled-data control (a rate, or sensor errors, which sample every step)."""
        return self.rate is not None or self.sensor.active

    def gains_for(self, law: str) -> LawGains:
        """The scenario's gains of ``law``, or its defaults."""
        if law in self.gains:
            return self.gains[law]
        return get_law(law).gains()


def law_named(name: Any, where: str) -> Law:
    """The registered law ``name``.

    Raises:
        ScenarioError: at ``where``, listing the registered laws, for any other name.
    """
    if isinstance(name, str):
        try:
            return get_law(name)
        except ControllerError:
            pass
    raise ScenarioError(
        where,
        f"unknown law; registered: {list(available_laws())} (a plug-in's law needs "
        "--plugin FILE, toolkit.load_plugin or an installed elteam.laws entry point)",
        name,
    )


def parse_controller(t: Mapping[str, Any]) -> ControllerSpec:
    """``[controller]`` -> :class:`ControllerSpec`: laws, gains, network, nominal model,
    rate and sensor, each checked.

    Raises:
        ScenarioError: naming the offending field.
    """
    known_keys(t, "controller.", field_names(ControllerSpec))
    if "law" in t:
        law_named(t["law"], "controller.law")
    laws = t.get("laws", [t.get("law", "algorithm1")])
    if not isinstance(laws, list) or not laws:
        raise ScenarioError("controller.laws", "must be a non-empty list of law names", laws)
    for i, law in enumerate(laws):
        law_named(law, f"controller.laws[{i}]")
        if law in laws[:i]:
            raise ScenarioError(f"controller.laws[{i}]", "each law may be listed once", law)
    law = t.get("law", laws[0])
    gains, auto = _parse_gains(t.get("gains", {}))
    network = _parse_network(t.get("network", {}))
    nominal = NominalSpec(**parse_nominal_fields(t.get("nominal", {}), "controller.nominal"))
    rate = number(t["rate"], "controller.rate", positive=True) if "rate" in t else None
    sensor = parse_sensor(t["sensor"]) if "sensor" in t else SensorSpec()
    return ControllerSpec(law, tuple(laws), gains, network, nominal, rate, sensor, auto)


AUTO = "auto"
"""The value of ``gains.<law>`` (or its ``auto = true`` key) that derives its gains
from the model before the run (:mod:`toolkit.sim.tuning`)."""


def _parse_gains(raw_gains: Any) -> tuple[dict[str, LawGains], tuple]:
    """``[controller.gains.<law>]``: each law's gains, defaults filled in, and the
    ``"auto"`` laws with their hand-set fields."""
    if not isinstance(raw_gains, Mapping):
        raise ScenarioError("controller.gains", "must be a table of tables, one per law", raw_gains)
    gains: dict[str, LawGains] = {}
    auto = []
    for name, table in raw_gains.items():
        where = f"controller.gains.{name}"
        spec = law_named(name, where)
        if table == AUTO:
            table = {}
            auto.append((name, ()))
        elif isinstance(table, Mapping) and AUTO in table:
            if not isinstance(table[AUTO], bool):
                raise ScenarioError(f"{where}.auto", "must be true or false", table[AUTO])
            table = {k: v for k, v in table.items() if k != AUTO}
            if raw_gains[name][AUTO]:
                auto.append((name, tuple(table)))
        elif not isinstance(table, Mapping):
            raise ScenarioError(where, 'must be a table of gains or "auto"', table)
        gains[name] = spec.make_gains(**gain_overrides(table, where, spec))
    return gains, tuple(auto)


def _parse_network(n: Any) -> NetworkSpec:
    """``[controller.network]``: the RBF network options."""
    if not isinstance(n, Mapping):
        raise ScenarioError("controller.network", "must be a table", n)
    known_keys(n, "controller.network.", field_names(NetworkSpec))
    centers = n.get("centers", "paper")
    if centers not in ("paper", "scaled"):
        raise ScenarioError("controller.network.centers", "must be 'paper' or 'scaled'", centers)
    network = NetworkSpec(
        nodes=integer(n.get("nodes", 6), "controller.network.nodes"),
        width=number(n.get("width", 2.0), "controller.network.width", positive=True),
        centers=centers,
    )
    if network.nodes > 10_000:
        raise ScenarioError("controller.network.nodes", "at most 10000 nodes", network.nodes)
    return network


def parse_nominal_fields(t: Any, where: str) -> dict[str, Any]:
    """Validated fields of a ``[controller.nominal]`` table (or a follower's ``nominal``).

    Returns:
        The fields given, as :class:`NominalSpec` keywords.

    Raises:
        ScenarioError: for an unknown key, a bad value, or more than one model source.
    """
    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table", t)
    known_keys(t, where + ".", set(NOMINAL_KEYS))
    out: dict[str, Any] = {}
    for key in ("robot", "urdf"):
        if key in t:
            out[key] = string(t[key], f"{where}.{key}")
    if "printed" in t:
        if not isinstance(t["printed"], bool):
            raise ScenarioError(f"{where}.printed", "must be true or false", t["printed"])
        out["printed"] = t["printed"]
    sources = [k for k in ("robot", "urdf") if k in out] + (
        ["printed"] if out.get("printed") else []
    )
    if len(sources) > 1:
        raise ScenarioError(where, f"give at most one of robot, urdf, printed, got {sources}")
    for key in ("mass_scale", "inertia_scale"):
        if key in t:
            out[key] = number(t[key], f"{where}.{key}", positive=True)
    return out


def gain_overrides(g: Any, where: str, law: Law) -> dict[str, Any]:
    """Validated gain fields of one law's table (any gain may be a list, one per joint).

    Returns:
        ``{gain: value}``, a number or a tuple of at most :data:`MAX_LIST` numbers.

    Raises:
        ScenarioError: for an unknown gain or a value the law's gains refuse.
    """
    if not isinstance(g, Mapping):
        raise ScenarioError(where, "must be a table", g)
    known_keys(g, where + ".", {f.name for f in dataclasses.fields(law.gains)})
    kw: dict[str, Any] = {}
    for key, value in g.items():
        if isinstance(value, list):
            if not value or len(value) > MAX_LIST:
                raise ScenarioError(f"{where}.{key}", f"give 1 to {MAX_LIST} entries", len(value))
            items = [(f"{where}.{key}[{i}]", v) for i, v in enumerate(value)]
        else:
            items = [(f"{where}.{key}", value)]
        parsed = []
        for field_name, v in items:
            x = number(v, field_name)
            try:
                law.make_gains(**{key: x})
            except GainError as exc:
                raise ScenarioError(field_name, str(exc), v) from exc
            parsed.append(x)
        kw[key] = tuple(parsed) if isinstance(value, list) else parsed[0]
    return kw


def controller_dict(c: ControllerSpec) -> dict[str, Any]:
    """Plain-data form of ``[controller]``, as :func:`parse_controller` reads it back."""
    return {
        "law": c.law,
        "laws": list(c.laws),
        "gains": {k: _gains_dict(c, k, g) for k, g in c.gains.items()},
        "network": dataclasses.asdict(c.network),
        "nominal": c.nominal.describe(),
        **({"rate": c.rate} if c.rate is not None else {}),
        **({"sensor": c.sensor.to_dict()} if c.sensor.active else {}),
    }


def _gains_dict(c: ControllerSpec, law: str, g: LawGains) -> Any:
    """One law's gains as a scenario gives them (``"auto"`` with its hand-set fields)."""
    if not c.is_auto(law):
        return g.to_dict()
    hand = c.hand_set(law)
    if not hand:
        return AUTO
    return {AUTO: True, **{k: v for k, v in g.to_dict().items() if k in hand}}
