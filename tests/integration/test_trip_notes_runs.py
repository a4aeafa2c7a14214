"""Runs of logged trips take their dataset's notes (weather, extra load) unless told otherwise.

A dataset in a temporary folder (TripA30 copied as ``trips/TripA30.csv`` and a
``trips.csv`` saying "rainy" and "+ 100 kg") is run by absolute path, as a
user's scenario outside the repository would. A run that takes the notes must
be exactly the run that sets the same values itself (same floats: the same
vehicle and settings reach the engine), and the scenario's own values win.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest

from evsim.cli import main

REPO = Path(__file__).resolve().parents[2]
TRIP = REPO / "cycles" / "measured" / "tum_i3" / "trips" / "TripA30.csv"
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html", "-q")


def run(tmp: Path, runs: str, extra: str = "") -> dict[str, dict]:
    sc = tmp / "s.toml"
    sc.write_text(
        f'[vehicle]\npreset = "bmw_i3_60ah"\n[loads]\nhvac = "measured"\n{extra}\n{runs}',
        encoding="utf-8",
    )
    assert main([str(sc), "--out", str(tmp / "out"), *NO_EXTRAS]) == 0
    doc = json.loads((tmp / "out" / "results.json").read_text(encoding="utf-8"))
    return {r["id"]: r for r in [*doc["runs"], *doc.get("variation_runs", [])]} | {
        "_variations": doc.get("variations", [])
    }


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    (root / "trips").mkdir()
    shutil.copy(TRIP, root / "trips" / "TripA30.csv")
    (root / "trips.csv").write_text(
        "trip,season,weather,energy_wh_measured,note\nTripA30,summer,rainy,1.0,+ 100 kg\n",
        encoding="utf-8",
    )
    return root


def one(rid: str, trip: Path, extra: str = "") -> str:
    return f'[[runs]]\nid = "{rid}"\ncycle = "{trip}"\nrepeat = false\n{extra}\n'


@pytest.fixture(scope="module")
def runs(data, tmp_path_factory) -> dict[str, dict]:
    trip = data / "trips" / "TripA30.csv"
    return run(
        tmp_path_factory.mktemp("runs"),
        one("notes", trip)
        + one(
            "same_by_hand",
            trip,
            'loads = { payload_kg = 100.0, trip_notes = "ignore" }\n'
            'overrides = { "environment.road_wet" = true }',
        )
        + one("ignore", trip, 'loads = { trip_notes = "ignore" }')
        + one(
            "dry_payload_0",
            trip,
            'loads = { payload_kg = 0.0 }\noverrides = { "environment.road_wet" = false }',
        ),
    )


def test_notes_are_applied_and_said(runs):
    r = runs["notes"]
    tn = r["simulated"]["trip_notes"]
    assert tn["weather"] == "rainy"
    assert tn["note"] == "+ 100 kg"
    assert tn["line"] == 2
    assert tn["applied"] == {"environment.road_wet": True, "loads.payload_kg": 100.0}
    assert tn["not_applied"] == {}
    assert r["payload_kg"] == 100.0
    assert r["overrides"] == {"environment.road_wet": True}


def test_a_run_with_notes_is_the_run_that_sets_them(runs):
    a, b = runs["notes"], runs["same_by_hand"]
    assert a["simulated"]["energy_wh"] == b["simulated"]["energy_wh"]
    assert a["simulated"]["soc_end"] == b["simulated"]["soc_end"]
    assert b["simulated"]["trip_notes"] is None


def test_the_scenarios_values_win(runs):
    r = runs["dry_payload_0"]
    tn = r["simulated"]["trip_notes"]
    assert tn["applied"] == {}
    assert set(tn["not_applied"]) == {"environment.road_wet", "loads.payload_kg"}
    assert r["payload_kg"] == 0.0
    assert r["overrides"] == {"environment.road_wet": False}
    # a dry road, no payload: the same as reading no notes at all
    assert r["simulated"]["energy_wh"] == runs["ignore"]["simulated"]["energy_wh"]


def test_the_wet_road_and_the_load_cost_energy(runs):
    # rolling times 1.42 and 100 kg more: clearly more, well short of double
    ratio = runs["notes"]["simulated"]["energy_wh"] / runs["ignore"]["simulated"]["energy_wh"]
    assert 1.05 < ratio < 1.5


def test_the_measured_totals_never_come_from_the_index(runs):
    # the index says 1.0 Wh; the reference is the log's own U I
    assert runs["notes"]["measured"]["energy_wh"] > 500.0


def test_the_terminal_says_what_the_notes_set(data, tmp_path, capsys):
    sc = tmp_path / "s.toml"
    trip = data / "trips" / "TripA30.csv"
    sc.write_text(f'[vehicle]\npreset = "bmw_i3_60ah"\n{one("a30", trip)}', encoding="utf-8")
    assert main([str(sc), "--out", str(tmp_path / "o"), "--no-rrd", "--no-pdf", "--no-html"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "note:" in ln)
    assert "environment.road_wet = true, loads.payload_kg = 100" in line
    assert f"{data / 'trips.csv'} line 2" in line
    assert "trip_notes = 'ignore'" in line


def test_a_payload_variation_starts_from_the_notes_value(data, tmp_path):
    trip = data / "trips" / "TripA30.csv"
    sc = tmp_path / "v.toml"
    sc.write_text(
        f'[vehicle]\npreset = "bmw_i3_60ah"\n{one("a30", trip)}'
        '[[variations]]\nparameter = "loads.payload_kg"\nto = 300.0\nruns = ["a30"]\n',
        encoding="utf-8",
    )
    assert main([str(sc), "--out", str(tmp_path / "v"), *NO_EXTRAS]) == 0
    doc = json.loads((tmp_path / "v" / "results.json").read_text(encoding="utf-8"))
    (row,) = doc["variations"]
    assert row["from"] == 100.0
    assert row["to"] == 300.0
    assert row["energy_after_wh_per_km"] > row["energy_before_wh_per_km"]
    ts = tmp_path / "v" / "timeseries"
    base = pq.read_table(ts / "a30.parquet", columns=["mass_kg", "rolling_coefficient"])
    var = pq.read_table(ts / "a30_loads.payload_kg=300.parquet", columns=base.column_names)
    m_base, m_var = base["mass_kg"].to_numpy(), var["mass_kg"].to_numpy()
    # the variant carries 300 kg where its base run carried the notes' 100 kg
    assert np.all(m_var - m_base[0] == 200.0)
    assert np.all(m_base == m_base[0])
    # and keeps the wet road the notes gave its base run (the same rolling coefficient)
    assert np.array_equal(
        var["rolling_coefficient"].to_numpy(), base["rolling_coefficient"].to_numpy()
    )


def test_a_bundled_trip_named_in_a_scenario_takes_its_notes(tmp_path):
    got = run(tmp_path, one("a16", "tum_i3/TripA16"))
    tn = got["a16"]["simulated"]["trip_notes"]
    assert tn["weather"] == "rainy"
    assert tn["applied"] == {"environment.road_wet": True}
    assert got["a16"]["overrides"] == {"environment.road_wet": True}
