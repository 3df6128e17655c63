"""Fixtures of the campaign tests: the envelope and specs (helpers: campaign_records.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from campaign_records import SHORT, write_spec

from subeps.tools.campaign.envelope import load_envelope
from subeps.tools.campaign.spec import load_campaign_spec


@pytest.fixture(scope="session")
def env():
    return load_envelope("suboff70")


@pytest.fixture(scope="session")
def spec():
    return load_campaign_spec()


@pytest.fixture(scope="session")
def vspec(spec):
    return spec["verdict"]


@pytest.fixture(scope="session")
def short_spec_path(tmp_path_factory) -> Path:
    return write_spec(tmp_path_factory.mktemp("spec") / "short.toml", **SHORT)
