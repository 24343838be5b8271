"""Shared builders: small simulated flights, made once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest
from builders import tiny_scenario

from fieldcount.sim import simulate


@pytest.fixture(scope="session")
def tiny_flight(tmp_path_factory) -> tuple[Path, dict]:
    """A simulated tiny flight folder and its scenario.json content."""
    out = tmp_path_factory.mktemp("tiny_flight")
    meta = simulate(tiny_scenario(), out)
    return out, meta
