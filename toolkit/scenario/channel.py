"""The graph's edge channels as a scenario writes them: delay, loss, send schedule, seed.

``[graph]`` gives the defaults for every edge; an edge written as a table may
override each of them::

    [graph]
    delay = { kind = "uniform", low = 0.3, high = 0.7 }   # or a number [s]
    loss = { kind = "bernoulli", p = 0.2 }
    send_rate = 100.0       # [Hz]; or send_every = 10 (steps)
    seed = 7                # seeds every delay and loss draw
    # or replay measured packets: delay = { kind = "trace", file = "trace.csv" }
    edges = [["leader", "f1"], { from = "f1", to = "f2", loss = { kind = "none" } }]

These readers turn the fields into the models of :mod:`toolkit.channel`
(:class:`~toolkit.channel.spec.EdgeChannel`, the delay and loss models), validation
included. Every error is a one-line :class:`~toolkit.errors.ScenarioError` naming
the field.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from typing import Any

from toolkit.channel.delay import (
    RATE_LIMIT,
    ConstantDelay,
    DelayModel,
    NormalDelay,
    SineDelay,
    TableDelay,
    UniformDelay,
)
from toolkit.channel.loss import BernoulliLoss, GilbertElliott, LossModel, NoLoss
from toolkit.channel.spec import DEFAULT_SEED, EdgeChannel
from toolkit.errors import ScenarioError
from toolkit.scenario.trace import TraceReader, is_trace
from toolkit.scenario.values import integer, known_keys, number, string, vector

EDGE_KEYS = {"delay", "loss", "send_every", "send_rate"}
"""Channel fields an edge table (or ``[graph]``, for every edge) may give."""

MAX_DELAY = 1e6
"""Longest accepted delay [s] (about 11.6 days), for every model's bounds, mean and
nominal: far beyond any horizon (at most :data:`~toolkit.scenario.caps.MAX_STEPS`
steps of at most 0.05 s, 2.5e6 s), and small enough that ``delay / step`` and
``e^{S T}`` stay well inside floating point."""
MAX_TIME = 1e9
"""Largest accepted magnitude of a time in a delay model [s] (table times, sine
period): about 32 years, far beyond any horizon."""
MAX_SPREAD_STEPS = 10**6
"""Most steps a time-varying delay may span, ``(high - low) / step`` (1000 s at 1 ms):
the packets sent before t = 0 that can still arrive are drawn over this spread when the
run starts, so setting up an edge takes time in proportion to it."""
MAX_SEND_EVERY = 10**9
"""Most steps between two packets of an edge (``send_every``, or ``send_rate`` as steps)."""


def parse_delay(value: Any, where: str, step: float) -> DelayModel:
    """A delay: a number [s] or a model table (see :mod:`toolkit.channel.delay`)."""
    if not isinstance(value, Mapping):
        d = number(value, where, nonneg=True)
        if d > MAX_DELAY:
            raise ScenarioError(where, f"a delay must be in [0, {MAX_DELAY:g}] s", d)
        if 0 < d < step * (1 - 1e-9):
            raise ScenarioError(where, f"a non-zero delay must be at least one step ({step} s)", d)
        return ConstantDelay(d)
    kind = value.get("kind")
    fields = {
        "constant": {"value"},
        "uniform": {"low", "high"},
        "normal": {"mean", "std", "low", "high"},
        "sine": {"mean", "amplitude", "period", "phase"},
        "table": {"times", "delays"},
    }
    if kind not in fields:
        raise ScenarioError(where + ".kind", f"must be one of {sorted(fields)}", kind)
    known_keys(value, where + ".", fields[kind] | {"kind", "nominal"})
    for key in sorted(fields[kind] - {"phase"}):
        if key not in value:
            raise ScenarioError(f"{where}.{key}", f"missing (a {kind} delay needs it)")
    nominal = value.get("nominal")
    nominal = None if nominal is None else delay_value(nominal, where + ".nominal", nonneg=True)
    if kind == "constant":
        return parse_delay(value["value"], where + ".value", step)
    if kind == "table":
        times = vector(value["times"], where + ".times")
        delays = vector(value["delays"], where + ".delays", len(times))
        for i, t in enumerate(times):
            if abs(t) > MAX_TIME:
                raise ScenarioError(
                    f"{where}.times[{i}]", f"a time must be in [-{MAX_TIME:g}, {MAX_TIME:g}] s", t
                )
        if not times:
            raise ScenarioError(where + ".times", "give at least one time", value["times"])
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ScenarioError(where + ".times", "must be strictly increasing", list(times))
        model: DelayModel = TableDelay(times, delays, nominal)
    elif kind == "sine":
        period = number(value["period"], where + ".period", positive=True)
        if period > MAX_TIME:
            raise ScenarioError(
                where + ".period", f"a period must be in (0, {MAX_TIME:g}] s", period
            )
        phase = number(value.get("phase", 0.0), where + ".phase")
        mean, amp = (
            delay_value(value["mean"], where + ".mean"),
            delay_value(value["amplitude"], where + ".amplitude"),
        )
        model = SineDelay(mean, amp, period, phase, nominal)
    else:
        low = delay_value(value["low"], where + ".low")
        high = delay_value(value["high"], where + ".high")
        if low > high:
            raise ScenarioError(where, f"bounds inverted: low {low} > high {high}", [low, high])
        if kind == "uniform":
            model = UniformDelay(low, high, nominal)
        else:
            std = delay_value(value["std"], where + ".std", positive=True)
            mean = delay_value(value["mean"], where + ".mean")
            model = NormalDelay(mean, std, low, high, nominal)
    check_delay_model(model, where, step)
    return model


def check_delay_model(model: DelayModel, where: str, step: float) -> None:
    """Refuse a time-varying delay model out of range.

    Its bounds must lie in [one step, :data:`MAX_DELAY`], its spread span at most
    :data:`MAX_SPREAD_STEPS` steps, and its rate stay below ``|dT/dt| < 1``.

    Raises:
        ScenarioError: naming ``where``.
    """
    lo, hi = model.bounds
    if hi > MAX_DELAY:
        raise ScenarioError(
            where, f"the delay reaches {hi:g} s; keep it in [0, {MAX_DELAY:g}] s", hi
        )
    if lo < 0:
        raise ScenarioError(where, f"the delay goes negative (lowest {lo} s); keep it >= 0", lo)
    if lo < step * (1 - 1e-9):
        raise ScenarioError(
            where, f"a time-varying delay must stay at least one step ({step} s); lowest {lo}", lo
        )
    if (hi - lo) / step > MAX_SPREAD_STEPS:
        raise ScenarioError(
            where,
            f"the delay spans {lo:g} to {hi:g} s, {(hi - lo) / step:.3g} steps of history drawn "
            f"before t = 0, above the limit {MAX_SPREAD_STEPS:.0e}; keep high - low at most "
            f"{MAX_SPREAD_STEPS * step:g} s",
            [lo, hi],
        )
    rate = getattr(model, "max_rate", 0.0)
    if rate >= RATE_LIMIT:
        raise ScenarioError(
            where,
            f"|dT/dt| reaches {rate:.3g}; the neutral-type observer needs |dT/dt| < 1 "
            "(slower or smaller variation)",
            rate,
        )


def delay_value(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A number of a delay model (a delay, mean, amplitude or spread) [s], of magnitude
    at most :data:`MAX_DELAY`.

    Raises:
        ScenarioError: naming ``where``, for a bad number or one beyond the range.
    """
    x = number(value, where, positive=positive, nonneg=nonneg)
    if abs(x) > MAX_DELAY:
        raise ScenarioError(where, f"must be at most {MAX_DELAY:g} s in magnitude", x)
    return x


def parse_loss(value: Any, where: str) -> LossModel:
    """A loss model table: ``kind = "none" | "bernoulli" | "gilbert"``."""
    if not isinstance(value, Mapping):
        raise ScenarioError(where, 'must be a table like { kind = "bernoulli", p = 0.1 }', value)
    kind = value.get("kind")
    fields = {"none": set(), "bernoulli": {"p"}, "gilbert": {"p_gb", "p_bg"}}
    if kind not in fields:
        raise ScenarioError(where + ".kind", f"must be one of {sorted(fields)}", kind)
    optional = {"loss_good", "loss_bad"} if kind == "gilbert" else set()
    known_keys(value, where + ".", fields[kind] | optional | {"kind"})
    for key in sorted(fields[kind]):
        if key not in value:
            raise ScenarioError(f"{where}.{key}", f"missing (a {kind} loss needs it)")

    def prob(key: str, lo_open: bool = False, hi_closed: bool = False, default=None) -> float:
        p = number(value.get(key, default), f"{where}.{key}")
        ok = (p > 0 if lo_open else p >= 0) and (p <= 1 if hi_closed else p < 1)
        if not ok:
            span = ("(0" if lo_open else "[0") + (", 1]" if hi_closed else ", 1)")
            raise ScenarioError(f"{where}.{key}", f"a probability in {span}", p)
        return p

    if kind == "none":
        return NoLoss()
    if kind == "bernoulli":
        return BernoulliLoss(prob("p"))
    # p_bg > 0 and loss_good < 1: some packets always get through
    return GilbertElliott(
        prob("p_gb", hi_closed=True),
        prob("p_bg", lo_open=True, hi_closed=True),
        prob("loss_good", default=0.0),
        prob("loss_bad", hi_closed=True, default=1.0),
    )


def parse_send(table: Mapping[str, Any], where: str, step: float, default: int = 1) -> int:
    """Steps between two packets, from ``send_every`` [steps] or ``send_rate`` [Hz]."""
    if "send_every" in table and "send_rate" in table:
        raise ScenarioError(where + ".send_rate", "give send_every or send_rate, not both")
    if "send_every" in table:
        return integer(table["send_every"], where + ".send_every", 1, MAX_SEND_EVERY)
    if "send_rate" not in table:
        return default
    rate = number(table["send_rate"], where + ".send_rate", positive=True)
    period = 1.0 / rate
    if not period <= MAX_SEND_EVERY * step:  # inf for a subnormal rate
        raise ScenarioError(
            where + ".send_rate",
            f"a send period of {period:.6g} s is more than {MAX_SEND_EVERY:.0e} steps; "
            f"give a rate in [{1.0 / (MAX_SEND_EVERY * step):g}, {1.0 / step:g}] Hz",
            rate,
        )
    if period < step * (1 - 1e-9):
        raise ScenarioError(
            where + ".send_rate",
            f"a send period of {period:.6g} s is shorter than the step {step} s; "
            f"use at most {1.0 / step:g} Hz",
            rate,
        )
    every = round(period / step)
    if abs(every * step - period) > 1e-9 * max(period, 1.0):
        raise ScenarioError(
            where + ".send_rate",
            f"the send period {period:.6g} s is not a whole number of steps ({step} s)",
            rate,
        )
    return every


TRACE_REPLACES = ("loss", "send_every", "send_rate")
"""Fields a trace delay stands in for (an edge with a trace must not give them)."""


def parse_trace_channel(
    table: Mapping[str, Any],
    where: str,
    default: EdgeChannel,
    trace: TraceReader,
    key: tuple[str, str] | None,
) -> EdgeChannel:
    """The channel of an edge whose delay is a trace (its own or the ``[graph]`` one).

    ``key=None`` parses the ``[graph]`` defaults: the trace is remembered in
    ``trace.default`` and an ideal placeholder returned.

    Raises:
        ScenarioError: naming a loss or send field given beside the trace, or the trace.
    """
    for f in TRACE_REPLACES:
        if f in table:
            raise ScenarioError(
                f"{where}.{f}",
                "a trace delay replays the measured losses and send times; remove this field",
                table[f],
            )
    if default.loss != NoLoss() or default.send_every != 1:
        field = "graph.loss" if default.loss != NoLoss() else "graph.send_every"
        raise ScenarioError(
            field,
            f"{where} has a trace delay, which replays the losses and send times; "
            "give this field on the other edges only",
        )
    spec = trace_spec(table["delay"], where + ".delay") if "delay" in table else trace.default
    if key is None:
        trace.default = spec
        return EdgeChannel()
    model = trace.edge(spec, *key)
    if model is None:  # not in the trace: refused once every edge is read
        return EdgeChannel()
    check_delay_model(model, spec[1], trace.step)
    return EdgeChannel(model)


def trace_spec(value: Mapping[str, Any], where: str) -> tuple[str, str, float | None]:
    """``(file, where, nominal)`` of a trace delay table, checked."""
    known_keys(value, where + ".", {"kind", "file", "nominal"})
    if "file" not in value:
        raise ScenarioError(where + ".file", "missing (a trace delay needs it)")
    file = string(value["file"], where + ".file")
    nominal = value.get("nominal")
    nominal = None if nominal is None else delay_value(nominal, where + ".nominal", nonneg=True)
    return file, where, nominal


def parse_edge_channel(
    table: Mapping[str, Any],
    where: str,
    step: float,
    default: EdgeChannel,
    edge: bool = True,
    trace: TraceReader | None = None,
    key: tuple[str, str] | None = None,
) -> EdgeChannel:
    """One edge's channel: its own fields over ``default`` (the ``[graph]`` ones).

    ``edge=False`` parses the ``[graph]`` defaults themselves, where a zero delay
    beside a loss model is fine (every edge may give its own delay). A trace delay
    (:mod:`toolkit.scenario.trace`) needs ``trace``, and ``key`` (``(source, target)``)
    on an edge.
    """
    own = table.get("delay")
    if is_trace(own) or (own is None and trace is not None and trace.default is not None):
        if trace is None:
            raise ScenarioError(where + ".delay", "a trace delay is read only within a scenario")
        return parse_trace_channel(table, where, default, trace, key if edge else None)
    delay = parse_delay(table["delay"], where + ".delay", step) if "delay" in table else None
    loss = parse_loss(table["loss"], where + ".loss") if "loss" in table else default.loss
    every = parse_send(table, where, step, default.send_every)
    ch = EdgeChannel(default.delay if delay is None else delay, loss, every)
    if edge and isinstance(ch.delay, ConstantDelay) and ch.delay.value == 0.0 and not ch.ideal:
        raise ScenarioError(
            where + ".delay",
            "a zero-delay edge is an ideal link (an algebraic loop); give it a delay of at "
            "least one step to model loss or a send rate",
            0.0,
        )
    return ch


def parse_seed(t: Mapping[str, Any], where: str) -> int:
    """``graph.seed``: root of every channel draw (default 0)."""
    return integer(t.get("seed", DEFAULT_SEED), where, 0, 2**63 - 1)
