"""Shared fixtures: short variants of the paper scenario."""

from __future__ import annotations

import dataclasses

import pytest

from toolkit.scenario import Scenario, load_scenario


def shortened(scenario: Scenario, horizon: float, step: float | None = None, **sim) -> Scenario:
    """The scenario with another horizon (and step or other sim fields)."""
    fields = {"horizon": horizon, **sim}
    if step is not None:
        fields["step"] = step
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, **fields))


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The embedded paper scenario."""
    return load_scenario()
