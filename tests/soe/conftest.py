"""Shared fixtures of the SOE tests: the vehicle and coarse specs that keep the suite fast."""

from __future__ import annotations

import pytest

from subeps.sim.vehicle import load_vehicle
from subeps.tools.soe.spec import load_spec


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle("suboff70")


@pytest.fixture(scope="session")
def default_spec():
    return load_spec()
