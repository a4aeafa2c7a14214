"""Shared fixtures. Keep this small: one bundled vehicle and one run of the paper scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from evsim.inputs.scenario import load_scenario
from evsim.inputs.vehicle import load_vehicle
from evsim.model.components import Vehicle
from evsim.pipeline import run_scenario
from evsim.runs.results import ScenarioResult

REPO = Path(__file__).resolve().parents[1]
PAPER_SCENARIO = REPO / "scenarios" / "paper_e2o.toml"


@pytest.fixture(scope="session")
def e2o() -> Vehicle:
    """The bundled Mahindra e2o (frozen dataclasses: safe to share)."""
    return load_vehicle("e2o")


@pytest.fixture(scope="session")
def paper_result() -> ScenarioResult:
    """``scenarios/paper_e2o.toml`` run once per session through the orchestrator (about 1 s)."""
    return run_scenario(load_scenario(PAPER_SCENARIO))
