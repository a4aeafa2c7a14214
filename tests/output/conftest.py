"""Fixtures of the output tests: the paper scenario's recording, written once per session."""

from __future__ import annotations

import copy
import dataclasses
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from evsim.runs.results import RunOutcome, ScenarioResult


@dataclass(frozen=True)
class Recording:
    path: Path
    #: Wall-clock time of the ``evsim`` process that wrote it [s] (its runs included).
    write_s: float


@pytest.fixture(scope="session")
def paper_recording(
    paper_result: ScenarioResult, tmp_path_factory: pytest.TempPathFactory
) -> Recording:
    """``recording.rrd`` of ``scenarios/paper_e2o.toml`` as ``evsim`` writes it, by ``evsim``
    itself in a fresh process: there (on POSIX) a child forked before the runs is handed the
    results, pickled, and writes it. The tests compare it with ``paper_result``, run here:
    the same runs, bit for bit (the engine is deterministic)."""
    import subprocess

    out = tmp_path_factory.mktemp("recording") / "out"
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "paper_e2o.toml"
    t0 = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "evsim",
            str(scenario),
            "--out",
            str(out),
            "--no-pdf",
            "--no-html",
            "-q",
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return Recording(out / "recording.rrd", time.perf_counter() - t0)


def skip_or_fail(reason: str) -> None:
    """Skip with the reason; fail instead where every test must run (CI sets
    ``EVSIM_REQUIRE_ALL_TESTS``)."""
    if os.environ.get("EVSIM_REQUIRE_ALL_TESTS"):
        pytest.fail(f"{reason}; EVSIM_REQUIRE_ALL_TESTS is set")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def require_tool() -> Callable[[str], None]:
    """``require_tool(reason)``: skip (or, in CI, fail) a test whose tool is missing."""
    return skip_or_fail


@pytest.fixture(scope="session")
def rerun_exe() -> str:
    """The ``rerun`` command of this environment (the venv's, even when not on PATH)."""
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.is_file() else shutil.which("rerun")
    if exe is None:
        skip_or_fail("the 'rerun' command (rerun-sdk) is not installed in this environment")
    assert exe is not None
    return exe


#: A small logged-trip scenario: two winter trips and a summer trip of
#: ``cycles/measured/tum_i3`` (TripB19 has an empty soc_pct cell), measured HVAC.
TRIP_SCENARIO = """\
[scenario]
name = "trips_small"
title = "Three logged trips"

[vehicle]
preset = "e2o"

[loads]
hvac = "measured"

[[runs]]
id = "a24"
cycle = "tum_i3/TripA24"
repeat = false

[[runs]]
id = "b33"
cycle = "tum_i3/TripB33"
repeat = false

[[runs]]
id = "b19"
cycle = "tum_i3/TripB19"
repeat = false
"""


@pytest.fixture(scope="session")
def trip_result(tmp_path_factory: pytest.TempPathFactory) -> ScenarioResult:
    """:data:`TRIP_SCENARIO` run once per session (about 2 s)."""
    from evsim.inputs.scenario import load_scenario
    from evsim.pipeline import run_scenario

    path = tmp_path_factory.mktemp("trips") / "trips.toml"
    path.write_text(TRIP_SCENARIO, encoding="utf-8")
    return run_scenario(load_scenario(path))


@pytest.fixture(scope="session")
def many_runs() -> Callable[[ScenarioResult, RunOutcome, int], ScenarioResult]:
    """A copy of a scenario result whose runs are ``n`` copies of ``base``, ids ``r0``,
    ``r1``, ... and names ``run 0``, ...; no variations (for the limits on views per run)."""

    def make(sr: ScenarioResult, base: RunOutcome, n: int) -> ScenarioResult:
        runs = []
        for i in range(n):
            o = copy.copy(base)
            o.spec = dataclasses.replace(base.spec, id=f"r{i}", name=f"run {i}")
            runs.append(o)
        out = copy.copy(sr)
        out.runs, out.variation_runs, out.variations = runs, [], []
        return out

    return make
