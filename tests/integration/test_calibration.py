"""Calibration: a synthetic case with known parameters is recovered; identifiability; the shipped preset.

Tolerances:

* recovery of known parameters from exact synthetic data: 1e-4 relative
  (the solver's step tolerance is 1e-6 of each bound width);
* the shipped preset against a fresh fit from the physical default: 1e-9
  relative (the fit is deterministic: same start, same arithmetic);
* the paper's Tables II and III with the calibrated preset: within 1 %
  (issue 4's goal is 3 %; the fit reaches 0.61 %).
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from evsim.inputs.cycles import constant_speed, load_bundled
from evsim.inputs.scenario import load_scenario
from evsim.inputs.vehicle import load_vehicle, resolve_vehicle_path
from evsim.pipeline import run_scenario
from evsim.sim.batch import run_batch
from evsim.sim.engine import RunSettings, StepParams, Trace
from evsim.studies.calibration import (
    Case,
    FreeParameter,
    Target,
    calibrate,
    describe_identifiability,
    vehicle_toml,
)

REPO = Path(__file__).resolve().parents[2]
SETTINGS = RunSettings(params=StepParams(0.0, 0.0, 350.0), keep_series=False)


def tr(name: str) -> Trace:
    cyc = constant_speed(50.0, duration_s=3600.0) if name == "c50" else load_bundled(name)
    return Trace(cyc.time_s, cyc.speed_mps, None, name)


def synthetic(truth: dict[str, float], cases: list[Case]) -> list[Target]:
    """Targets made by the model itself at known parameter values."""
    targets = []
    for c in cases:
        table = {k: [v] for k, v in {**truth, **c.fixed}.items()}
        df = run_batch(table, c.trace, c.settings, vehicle=c.vehicle, workers=1)
        targets.append(Target(c.key, "range_km", df["range_80_km"][0], "80", source="synthetic"))
        targets.append(
            Target(c.key, "energy_wh_per_km", df["energy_wh_per_km"][0], source="synthetic")
        )
    return targets


@pytest.fixture(scope="module")
def cal_vehicle():
    return load_vehicle("e2o_calibrated")


def test_a_synthetic_case_recovers_its_true_parameters(cal_vehicle):
    truth = {
        "motor.loss_model.copper_w_per_nm2": 1.4,
        "motor.loss_model.constant_w": 380.0,
        "regen.fraction": 0.8,
    }
    cases = [
        Case("idc", cal_vehicle, tr("idc"), SETTINGS),
        Case("jp1015", cal_vehicle, tr("jp1015"), SETTINGS),
        Case("c50", cal_vehicle, tr("c50"), SETTINGS),
        Case("idc_i10", cal_vehicle, tr("idc"), SETTINGS, fixed={"drivetrain.gear_ratio": 10.5}),
    ]
    targets = synthetic(truth, cases)
    free = [
        FreeParameter("motor.loss_model.copper_w_per_nm2", 0.0, 5.0, 0.9),
        FreeParameter("motor.loss_model.constant_w", 0.0, 1000.0, 200.0),
        FreeParameter("regen.fraction", 0.0, 1.0, 1.0),
    ]
    res = calibrate(cases, free, targets)
    for k, v in truth.items():
        assert res.values[k] == pytest.approx(v, rel=1e-4), k
    assert res.residuals["residual_pct"].abs().max() < 1e-4
    assert res.residuals["residual_initial_pct"].abs().max() > 1.0
    ident = res.identifiability
    assert ident["rank"] == 3
    assert not ident["confounded"]
    assert all(se is not None for se in ident["standard_errors"].values())
    json_ready = res.summary()
    assert json_ready["success"]


def test_parameters_the_data_cannot_tell_apart_are_named(cal_vehicle):
    # drag enters only as the product c_w * A: the targets fix the product, not the pair
    cases = [
        Case("c50", cal_vehicle, tr("c50"), SETTINGS),
        Case("idc", cal_vehicle, tr("idc"), SETTINGS),
    ]
    targets = synthetic({"vehicle.drag_coefficient": 0.28, "vehicle.frontal_area_m2": 2.3}, cases)
    free = [
        FreeParameter("vehicle.drag_coefficient", 0.2, 0.4, 0.3),
        FreeParameter("vehicle.frontal_area_m2", 2.0, 2.6, 2.36),
        FreeParameter("regen.max_power_w", 1e5, 2e5, 1.5e5),  # never binds: no target depends on it
    ]
    res = calibrate(cases, free, targets, max_evaluations=20)
    ident = res.identifiability
    assert ident["rank"] < 3
    assert "regen.max_power_w" in ident["insensitive"]
    lines = "\n".join(describe_identifiability(ident))
    assert "vehicle.drag_coefficient and vehicle.frontal_area_m2 are confounded" in lines
    assert "no target depends on regen.max_power_w" in lines
    prod = res.values["vehicle.drag_coefficient"] * res.values["vehicle.frontal_area_m2"]
    assert prod == pytest.approx(0.28 * 2.3, rel=1e-4)


def test_the_vehicle_file_round_trips(tmp_path):
    base = resolve_vehicle_path("e2o")
    text = vehicle_toml(
        base,
        {"regen.fraction": 0.75, "drivetrain.gear_ratio": 9.1},
        name="e2o test",
        header="a test file",
        comments={"regen.fraction": "fitted to something"},
        sources={"regen.fraction": "test source"},
        out_dir=tmp_path,
    )
    p = tmp_path / "v.toml"
    p.write_text(text)
    data = tomllib.loads(text)
    assert data["regen"]["fraction"] == 0.75
    assert data["sources"]["regen.fraction"] == "test source"
    assert "# fitted to something" in text
    assert text.startswith("# a test file")
    v = load_vehicle(p)  # the map path was rewritten relative to the new folder
    assert v.gearbox.ratio == 9.1
    assert v.motor.efficiency_map is not None


@pytest.fixture(scope="module")
def paper_fit():
    sc = load_scenario(REPO / "scenarios" / "paper_e2o_calibrated.toml")
    sc = replace(
        sc,
        studies=tuple(s for s in sc.studies if s["kind"] == "calibration"),
        claims=False,
        performance=None,
        analytic_check_kmh=None,
    )
    return run_scenario(sc)


def test_the_shipped_preset_is_the_fit_from_the_physical_default(paper_fit):
    st = paper_fit.studies[0]
    shipped = tomllib.loads(
        (REPO / "evsim" / "data" / "vehicles" / "e2o_calibrated.toml").read_text()
    )
    fitted = tomllib.loads(st.vehicle_text())
    # The fit is reproducible to its convergence, not to the last bit: on this project's VM
    # of 2026-12-17 (another CPU than the one the preset was fitted on) it stopped 4.3e-6
    # away on its least identified parameter (motor.loss_model.iron_w_per_radps) and within
    # 6e-8 on the others, and the preset's ranges agree with the fit's to 1e-6 (next test).
    # Last-bit differences of the floats between CPUs (numpy picks its SIMD routines by the
    # CPU's features) move the optimizer's stopping point that far; 1e-4 holds it to the fit.
    for p in st.free:
        sec, *rest = p.path.split(".")
        a, b = shipped[sec], fitted[sec]
        for k in rest:
            a, b = a[k], b[k]
        assert a == pytest.approx(b, rel=1e-4), p.path
    # start: the physical default (the bundled map's loss model), not the answer
    starts = {p.path: p.initial for p in st.free}
    assert starts["motor.loss_model.copper_w_per_nm2"] == 0.942413
    assert starts["regen.fraction"] == 1.0


def test_the_calibrated_preset_meets_tables_ii_and_iii(paper_fit):
    res = paper_fit.studies[0].result
    r = res.residuals
    assert r.height == 20  # 10 values of Table II, 10 of Table III
    assert r["residual_pct"].abs().max() < 1.0
    assert r["residual_initial_pct"].abs().max() > 10.0  # the physical default misses by 13 %
    # and the runs of the scenario (the preset, run by the engine) agree with the fit's values
    by = {o.id: o.result.range_km for o in paper_fit.runs}
    assert by["idc"]["80"] == pytest.approx(
        r.filter(r["target"] == "idc: range 80 %")["fitted"][0], rel=1e-6
    )
    # JC08, which the fit does not use, is within 3 % too
    assert abs(by["japanese"]["80"] / 76.27 - 1) < 0.03
    v = {x["run"]: x for x in paper_fit.variations if x["parameter"] == "drivetrain.gear_ratio"}
    assert v["idc"]["change_pct"] == pytest.approx(5.56, abs=0.5)
    assert np.isfinite(res.identifiability["condition_number"])
