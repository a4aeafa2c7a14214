"""Every bundled scenario runs through the CLI, and its outputs hold the invariants.

Each ``scenarios/*.toml`` runs as ``python -m evsim FILE --out TMP --no-rrd --no-pdf
--no-html`` (the slow artefacts have their own tests). Tolerances: energy balance
1e-9 relative (issue 3); distance = integral of speed 1e-12 relative.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import evsim_process
import numpy as np
import polars as pl
import pytest

from evsim.sim.engine import ENERGY_KINDS

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))


def test_the_paper_scenario_is_bundled():
    assert REPO / "scenarios" / "paper_e2o.toml" in SCENARIOS


@pytest.fixture(scope="module", params=SCENARIOS, ids=lambda p: p.stem)
def scenario_out(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param.stem) / "out"
    # forked from a warm process (tests/evsim_process.py): python -m evsim without its imports
    proc = evsim_process.run_evsim(
        out.parent,
        str(request.param),
        *("--out", str(out), "--no-rrd", "--no-pdf", "--no-html", "-q"),
        env=dict(os.environ),
        timeout=300,
    )
    return request.param, out, proc


def test_scenario_runs_and_writes_results(scenario_out):
    path, out, proc = scenario_out
    assert proc.returncode == 0, proc.stderr
    assert (out / "results.json").is_file()
    assert not list(out.parent.glob(".evsim-staging-*"))  # staging folder cleaned up
    doc = json.loads((out / "results.json").read_text())
    assert doc["scenario"]["file"] == str(path.resolve())
    assert doc["runs"], "a scenario with no runs"


def test_scenario_energy_balance_in_results(scenario_out):
    _, out, proc = scenario_out
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "results.json").read_text())
    for r in doc["runs"]:
        kinds = r["energy_by_kind_wh"]
        assert set(kinds) == set(ENERGY_KINDS)
        assert sum(kinds.values()) == pytest.approx(r["energy_cell_wh"], rel=1e-9), r["id"]


def test_scenario_time_series_hold_the_invariants(scenario_out):
    _, out, proc = scenario_out
    assert proc.returncode == 0, proc.stderr
    files = sorted((out / "timeseries").glob("*.parquet"))
    assert files
    for f in files:
        df = pl.read_parquet(f)
        t = df["time_s"].to_numpy()
        dt = df["dt_s"].to_numpy()
        v_mean = df["speed_mean_mps"].to_numpy()
        d = df["distance_m"].to_numpy()
        assert d[-1] == pytest.approx(float(np.sum(v_mean * dt)), rel=1e-12), f.name
        assert np.all(np.diff(t) > 0), f.name
        cell = sum(df[f"energy_{k}_j"].to_numpy() for k in ENERGY_KINDS)
        np.testing.assert_allclose(cell, df["energy_cell_j"].to_numpy(), rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_scenario_validates(path):
    proc = evsim_process.run_evsim(REPO, "validate", str(path), env=dict(os.environ), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "valid scenario" in proc.stdout
