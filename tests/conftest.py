"""Shared fixtures: simulated logs (cached per session; the plant runs once)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Deterministic property tests: the same examples on every run, so CI cannot flake;
# no per-example deadline (the machine is shared and slow at times).
settings.register_profile("clutchcal", derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("clutchcal")

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def paper_log():
    from clutchcal.sim import simulate

    return simulate("paper", seed=1)


@pytest.fixture(scope="session")
def paper_trace():
    from clutchcal.sim import simulate_trace

    return simulate_trace("paper")


@pytest.fixture(scope="session")
def proving_trace():
    from clutchcal.sim import simulate_trace

    return simulate_trace("proving-ground")
