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


@pytest.fixture(scope="session")
def demo_flight(tmp_path_factory) -> tuple[Path, dict]:
    """The full demo flight (about 6 s to simulate): turns and passes, for sync and pipeline."""
    from fieldcount.sim import load_scenario

    out = tmp_path_factory.mktemp("demo_flight")
    meta = simulate(load_scenario("demo"), out)
    return out, meta


@pytest.fixture(scope="session")
def scenario_flight(tmp_path_factory):
    """A full shipped scenario, simulated once per session (slow tests only)."""
    from fieldcount.sim import load_scenario

    made: dict[str, tuple[Path, dict]] = {}

    def get(name: str) -> tuple[Path, dict]:
        if name not in made:
            out = tmp_path_factory.mktemp(f"scenario_{name}")
            made[name] = (out, simulate(load_scenario(name), out))
        return made[name]

    return get


@pytest.fixture(scope="session")
def tiny_results(tiny_flight, tmp_path_factory) -> Path:
    """The tiny flight processed once (post-flight), for the runs compared with it."""
    from builders import process_sim

    out, meta = tiny_flight
    res = tmp_path_factory.mktemp("tiny_results")
    process_sim(out, meta, res)
    return res


@pytest.fixture(scope="session")
def demo_results(demo_flight, tmp_path_factory) -> tuple[Path, Path, dict]:
    """The demo flight processed once: (results folder, flight folder, scenario.json)."""
    from builders import process_sim

    out, meta = demo_flight
    res = tmp_path_factory.mktemp("demo_results")
    process_sim(out, meta, res)
    return res, out, meta
