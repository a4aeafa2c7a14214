"""Hostile inputs whose right answer is a result, not an error (issue 16, items 4-6).

The files live in ``tests/data/bad_inputs/results/`` beside the bad-input
corpus, whose base files they reuse; each case is a real ``evsim`` process in a
copy of the corpus, as in ``test_bad_inputs.py``. Each must exit 0, print no
traceback and write a ``results.json`` whose numbers hold what the input
implies. The cases that once crashed the report's figures (a map coarser than
the motor, ``speed_max_rpm = 1e-300``, a run of zero steps) run with the HTML
report, which draws every figure; the others skip it to save time.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import evsim_process
import numpy as np
import polars as pl
import pytest

from evsim.inputs.vehicle import load_vehicle
from evsim.runs.results import BATTERY_WARNING_SHARE
from evsim.sim.engine import MODE_NAMES, RunSettings, Trace, simulate

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_inputs"
QUICK = ("--no-rrd", "--no-pdf", "--no-html")


@pytest.fixture
def corpus(tmp_path: Path) -> Path:
    for sub in ("scenarios", "vehicles", "maps", "cycles", "results"):
        shutil.copytree(CORPUS / sub, tmp_path / sub)
    return tmp_path


def run_ok(root: Path, name: str, *, html: bool = False) -> dict[str, Any]:
    """Run ``results/NAME.toml``; assert exit 0 without a traceback; return results.json."""
    extras = ("--no-rrd", "--no-pdf") + (() if html else ("--no-html",))
    r = evsim_process.run_evsim(
        root,
        f"results/{name}.toml",
        "--out",
        "out",
        "-q",
        *extras,
        env=dict(os.environ),
        timeout=180,
    )
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stderr}"
    assert "Traceback" not in r.stderr + r.stdout
    if html:
        assert (root / "out" / "report.html").stat().st_size > 0
    return json.loads((root / "out" / "results.json").read_text(encoding="utf-8"))


def test_a_map_with_a_byte_order_mark_is_the_map_without_it(corpus: Path) -> None:
    bom = run_ok(corpus, "map_bom")["runs"][0]
    shutil.rmtree(corpus / "out")
    base = run_ok_base(corpus)
    # the same bytes after the mark: the same run, to the last bit
    assert bom["energy_terminal_wh"] == base["energy_terminal_wh"]
    assert bom["steps"] == base["steps"] > 0


def run_ok_base(root: Path) -> dict[str, Any]:
    r = evsim_process.run_evsim(
        root, "scenarios/ok.toml", "--out", "out", "-q", *QUICK, env=dict(os.environ), timeout=180
    )
    assert r.returncode == 0, r.stderr
    return json.loads((root / "out" / "results.json").read_text(encoding="utf-8"))["runs"][0]


def test_a_map_coarser_than_the_motor_draws_its_report(corpus: Path) -> None:
    run = run_ok(corpus, "coarse_map", html=True)["runs"][0]
    # the scenario's stop, 1 km, is reached and ends the run exactly there
    assert run["stop_reason"] == "distance 1 km"
    assert run["distance_km"] == pytest.approx(1.0, rel=1e-9)


def test_a_motor_that_cannot_turn_is_a_result_with_its_limits(corpus: Path) -> None:
    run = run_ok(corpus, "tiny_speed_max", html=True)["runs"][0]
    # top speed from 1e-300 rpm is 0: the input's 20 km/h is out of reach, and said so
    assert run["trace"]["reachable"] is False
    assert run["trace"]["top_speed_kmh"] == pytest.approx(0.0, abs=1e-12)
    assert any("torque" in w for w in run["warnings"])


def test_a_stop_before_the_first_step_is_a_run_of_zero_steps(corpus: Path) -> None:
    run = run_ok(corpus, "stop_at_once", html=True)["runs"][0]
    assert run["steps"] == 0
    assert run["distance_km"] == 0.0
    assert run["energy_wh_per_km"] is None  # no distance: no energy per km (not nan)
    # its Parquet file has every column a run of one step has, with its type, and no rows
    zero = pl.read_parquet(corpus / "out" / "timeseries" / "base.parquet")
    assert zero.height == 0
    veh = load_vehicle(corpus / "vehicles" / "ok_map.toml")
    t = np.array([0.0, 5.0])
    one = simulate(
        veh, Trace(t, np.array([0.0, 20.0 / 3.6]), name="one"), RunSettings(repeat=False)
    )
    assert one.series is not None
    assert len(one.series["time_s"]) == 1
    assert zero.columns == list(one.series)
    assert zero.schema["lap"] == pl.Int32
    assert zero.schema["mode"] == pl.Enum(list(MODE_NAMES))
    assert zero.schema["over_battery"] == pl.Boolean
    assert zero.schema["soc"] == pl.Float64


def test_a_pack_that_cannot_drive_the_input_says_so(corpus: Path) -> None:
    """5.36 V for 53.6 V: P_max = U0^2 / 4R = 5.36^2 / 0.032 = 897.8 W, below the NEDC's demand."""
    run = run_ok(corpus, "voltage_typo")["runs"][0]
    flags = run["flags"]
    assert flags["over_battery_steps"] >= BATTERY_WARNING_SHARE * run["steps"]
    battery = [w for w in run["warnings"] if "battery can deliver" in w]
    assert len(battery) == 1
    assert battery[0].startswith(f"{flags['over_battery_steps']} of {run['steps']} steps")
    # the base pack (53.6 V: 89.8 kW) never binds on this cycle: no warning there
    assert all("battery" not in w for w in run_ok_base_warnings(corpus))


def run_ok_base_warnings(root: Path) -> list[str]:
    shutil.rmtree(root / "out")
    return list(run_ok_base(root)["warnings"])


def test_variation_values_that_round_alike_get_their_own_runs(corpus: Path) -> None:
    doc = run_ok(corpus, "variation_close_values")
    ids = [v["variant_run"] for v in doc["variations"]]
    assert ids == [
        "base@drivetrain.gear_ratio=10.5",
        "base@drivetrain.gear_ratio=10.5000001",
    ]
    files = sorted(p.name for p in (corpus / "out" / "timeseries").glob("*.parquet"))
    assert files == [
        "base.parquet",
        "base_drivetrain.gear_ratio=10.5.parquet",
        "base_drivetrain.gear_ratio=10.5000001.parquet",
    ]


def test_a_1e300_kg_car_draws_the_pack_limit_and_recovers_nothing_it_never_had(
    corpus: Path,
) -> None:
    """It once got -17,956 Wh/km: braking returned kinetic energy the pack never delivered."""
    run = run_ok(corpus, "mass_1e300")["runs"][0]
    # the pack's limit U0^2/(4R) = 53.6^2 / 0.032 W while it accelerates and cruises (15 s of
    # each 20 s lap of 83.3 m), nothing back from braking: 89.78 kW * 15 s / 83.3 m
    expected = 53.6**2 / 0.032 * 15.0 / 3600.0 / (250.0 / 3.0 / 1000.0)  # 4489.0 Wh/km
    assert run["energy_wh_per_km"] == pytest.approx(expected, rel=1e-9)
    assert any("battery can deliver" in w for w in run["warnings"])


def test_a_map_zero_beyond_the_envelope_is_never_a_lossless_drive(corpus: Path) -> None:
    run = run_ok(corpus, "map_zero_beyond")["runs"][0]
    # 0 -> 50 km/h in 2 s demands far more than 60 N m: the map's 0 there is read at the envelope
    assert run["flags"]["outside_map_steps"] == 1
    assert run["flags"]["over_torque_steps"] == 1
    series = pl.read_parquet(corpus / "out" / "timeseries" / "base.parquet")
    first = series.row(0, named=True)
    assert first["outside_map"]
    assert 0.18 < first["motor_efficiency"] < 0.8  # between the 30 and 60 N m rows at T_max(n)
    assert first["motor_elec_power_w"] == pytest.approx(
        first["motor_mech_power_w"] / first["motor_efficiency"], rel=1e-12
    )


def test_a_study_of_a_run_without_a_range_is_a_result(corpus: Path) -> None:
    doc = run_ok(corpus, "study_distance_stop")
    table = pl.read_parquet(corpus / "out" / "studies" / "o.parquet")
    assert sorted(table["vehicle.mass_kg"].unique().to_list())[:1] == [900.0]
    assert doc["runs"][0]["stop_reason"] == "distance 1 km"


def test_a_study_variant_of_1e300_kg_gets_the_engines_result(corpus: Path) -> None:
    run_ok(corpus, "study_mass_1e300")
    table = pl.read_parquet(corpus / "out" / "studies" / "o.parquet")
    heavy = table.filter((pl.col("vehicle.mass_kg") == 1e300) & (pl.col("role") == "oat"))
    assert heavy["stop_reason"].to_list() == ["lowest SOC threshold"]
    assert heavy["energy_wh_per_km"][0] > 0.0
    assert heavy["over_battery_steps"][0] > 0
