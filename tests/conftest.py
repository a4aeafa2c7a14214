"""Shared fixtures. Keep this small: one bundled vehicle and one run of the paper scenario."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from evsim.inputs.scenario import load_scenario
from evsim.inputs.vehicle import load_vehicle
from evsim.model.components import Vehicle
from evsim.pipeline import run_scenario
from evsim.runs.results import ScenarioResult

# A suite started as a background job (`cmd &` in a script) inherits SIGINT ignored, and
# so would every evsim process a test starts: the Ctrl-C tests would see a run that cannot
# be interrupted. A handler here is reset to the default in each exec'd child, which then
# receives Ctrl-C as a user's terminal delivers it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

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
