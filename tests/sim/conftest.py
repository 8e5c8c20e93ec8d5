"""Fixtures for the sim tests (helpers live in simhelpers.py)."""

from __future__ import annotations

import pytest

from sim.scenario import load_scenario
from simhelpers import Driver


@pytest.fixture
def driver_factory():
    made = []

    def make(scenario, **kw):
        if not hasattr(scenario, "world"):
            scenario = load_scenario(scenario)
        d = Driver(scenario, **kw)
        made.append(d)
        return d
    yield make
    for d in made:
        d.close()
