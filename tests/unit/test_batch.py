"""The variant-batched engine against evsim.sim.engine.simulate, run by run.

Tolerances:

* ``SAME`` 1e-9 relative: ranges and energies per km of the batch against
  ``simulate`` (issue 4's acceptance; observed agreement is 1e-12 or better:
  the batch accumulates laps with the engine's own sequential sums);
* step counts, flag counts and stop reasons: exactly equal;
* different chunkings and worker counts: ranges bit-identical (chunk
  boundaries only change how energy sums are grouped: 1e-12).
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import polars as pl
import pytest

from evsim.errors import InputError
from evsim.inputs.cycles import constant_speed, load_bundled
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.vehicle import load_vehicle
from evsim.sim.batch import (
    needs_simulate,
    rows_equal,
    run_batch,
    scalar_only_parameters,
    variant_set,
    with_values,
)
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

SAME = 1e-9
AUX = StepParams(0.0, 0.0, 350.0)


def trace(name: str, grade: np.ndarray | None = None) -> Trace:
    cyc = constant_speed(81.0, duration_s=3600.0) if name == "const81" else load_bundled(name)
    return Trace(cyc.time_s, cyc.speed_mps, grade if grade is not None else cyc.grade_pct, name)


def reference(veh_spec, table: pl.DataFrame, tr: Trace, settings: RunSettings, base_over=None):
    """simulate() of each row: the vehicle by load_vehicle overrides, the loads by settings."""
    out = []
    for row in table.iter_rows(named=True):
        over = {**(base_over or {})}
        over.update({k: v for k, v in row.items() if not k.startswith(("road.", "loads."))})
        p = settings.params
        aux = row.get("loads.auxiliary_w", row.get("auxiliary.power_w", p.auxiliary_w))
        params = StepParams(
            row.get("road.slope_pct", p.slope_pct), row.get("loads.payload_kg", p.payload_kg), aux
        )
        veh = load_vehicle(veh_spec, over)
        out.append(simulate(veh, tr, replace(settings, params=params, keep_series=False)))
    return out


def assert_agrees(df: pl.DataFrame, runs) -> None:
    for i, r in enumerate(runs):
        row = df.row(i, named=True)
        for t in r.thresholds:
            got = row[f"range_{t.label}_km"]
            if t.distance_m is None:
                assert got is None
                continue
            assert got * 1000.0 == pytest.approx(t.distance_m, rel=SAME, abs=1e-9)
            assert row[f"time_{t.label}_s"] == pytest.approx(t.time_s, rel=SAME, abs=1e-9)
            assert row[f"lap_{t.label}"] == t.lap
        assert row["energy_wh_per_km"] == pytest.approx(r.energy_wh_per_km("terminal"), rel=SAME)
        assert row["energy_cell_wh_per_km"] == pytest.approx(r.energy_wh_per_km("cell"), rel=SAME)
        assert row["distance_km"] * 1000 == pytest.approx(r.distance_m, rel=SAME)
        assert row["duration_s"] == pytest.approx(r.duration_s, rel=SAME)
        assert row["charge_drawn_c"] == pytest.approx(r.charge_c, rel=SAME)
        assert row["recovered_wh"] * 3600 == pytest.approx(r.recovered_j, rel=SAME, abs=1e-6)
        assert row["energy_motor_wh"] * 3600 == pytest.approx(r.totals_j["motor"], rel=SAME)
        assert row["energy_brake_wh"] * 3600 == pytest.approx(
            r.totals_j["brake"], rel=SAME, abs=1e-6
        )
        assert row["steps"] == r.n_steps
        assert row["stop_reason"] == r.stop_reason
        for f in ("limited", "over_torque", "over_speed", "over_battery", "outside_map"):
            assert row[f"{f}_steps"] == r.flags[f"{f}_steps"], f


@pytest.fixture(scope="module")
def e2o():
    return load_vehicle("e2o")


@pytest.mark.parametrize("cycle", ["nedc", "idc", "jp1015", "const81"])
def test_batch_equals_simulate(e2o, cycle):
    rng = np.random.default_rng(7)
    n = 4
    table = pl.DataFrame(
        {
            "drivetrain.gear_ratio": rng.uniform(7.0, 11.0, n),
            "vehicle.mass_kg": rng.uniform(900.0, 1200.0, n),
            "regen.fraction": rng.uniform(0.3, 1.0, n),
            "regen.max_power_w": rng.uniform(3000.0, 20000.0, n),
            "road.slope_pct": rng.uniform(-0.5, 1.0, n),
        }
    )
    tr = trace(cycle)
    s = RunSettings(params=AUX, soc_thresholds=(0.2, 0.0))
    df = run_batch(table, tr, s, vehicle=e2o, workers=1)
    assert df["engine"].unique().to_list() == ["batch"]
    assert_agrees(df, reference("e2o", table, tr, s))


def test_a_single_pass_below_every_threshold_drives_to_the_end_of_its_input(e2o):
    """Every threshold at or above the initial SOC, repeat = false: the engine drives the
    input to its end; the batch gave no distance, energy or reason (a probe's study of a
    logged trip that starts below its stop)."""
    table = pl.DataFrame({"vehicle.mass_kg": [950.0, 1100.0], "battery.initial_soc": [0.15, 0.18]})
    tr = trace("nedc")
    s = RunSettings(params=AUX, soc_thresholds=(0.2,), repeat=False)
    df = run_batch(table, tr, s, vehicle=e2o, workers=1)
    assert df["engine"].unique().to_list() == ["batch"]
    runs = reference("e2o", table, tr, s)
    assert [r.stop_reason for r in runs] == ["end of input", "end of input"]
    assert_agrees(df, runs)
    assert df["distance_km"][0] == pytest.approx(11.0132, abs=1e-4)


def test_graded_input_thresholds_initial_soc_and_payload(e2o):
    cyc = load_bundled("idc")
    grade = np.where(np.arange(cyc.time_s.size) % 200 < 100, 1.5, -1.0)
    tr = trace("idc", grade)
    rng = np.random.default_rng(5)
    table = pl.DataFrame(
        {
            "vehicle.mass_kg": rng.uniform(900.0, 1200.0, 3),
            "battery.initial_soc": [1.0, 0.8, 0.65],
            "loads.payload_kg": rng.uniform(0.0, 200.0, 3),
        }
    )
    s = RunSettings(params=AUX, soc_thresholds=(0.7, 0.2, 0.05))
    df = run_batch(table, tr, s, vehicle=e2o, workers=1)
    assert_agrees(df, reference("e2o", table, tr, s))
    # a threshold at or above the initial SOC is reached at the start
    assert df["range_30_km"][2] == 0.0


def test_single_pass_without_reaching_the_stop(e2o):
    tr = trace("idc")
    table = pl.DataFrame(
        {"auxiliary.power_w": [100.0, 800.0], "drivetrain.gear_ratio": [8.0, 10.0]}
    )
    s = RunSettings(params=AUX, repeat=False, soc_thresholds=(0.99, 0.2))
    df = run_batch(table, tr, s, vehicle=e2o, workers=1)
    assert df["range_80_km"].null_count() == 2
    assert set(df["stop_reason"]) == {"end of input"}
    assert_agrees(df, reference("e2o", table, tr, s))


def test_every_parameter_varies_per_variant_in_one_group(e2o):
    tr = trace("nedc")
    table = pl.DataFrame(
        {
            "battery.resistance_ohm": [0.008, 0.012, 0.008, 0.02],
            "regen.fade_speed_kmh": [0.0, 5.0, 10.0, 5.0],
            "vehicle.rotating_mass_in_inertia": [True, False, True, False],
        }
    )
    s = RunSettings(params=AUX)
    notes: list[str] = []
    df = run_batch(table, tr, s, vehicle=e2o, workers=1, log=notes.append)
    assert_agrees(df, reference("e2o", table, tr, s))
    assert scalar_only_parameters() == []  # the compiled kernel takes them all per variant
    assert not any("groups" in n for n in notes)


def test_loss_model_coefficients_vary_per_variant():
    veh = load_vehicle("e2o_calibrated")
    tr = trace("jp1015")
    table = pl.DataFrame(
        {
            "motor.loss_model.copper_w_per_nm2": [0.9, 1.8, 2.5],
            "motor.loss_model.constant_w": [200.0, 450.0, 600.0],
            "motor.loss_model.base_speed_rpm": [3426.0, 4100.0, 4900.0],
        }
    )
    s = RunSettings(params=AUX)
    df = run_batch(table, tr, s, vehicle=veh, workers=1)
    assert_agrees(df, reference("e2o_calibrated", table, tr, s))


def test_a_sequence_of_vehicles(e2o):
    vs = [load_vehicle("e2o", {"tyres.diameter_m": d}) for d in (0.5, 0.55, 0.6)]
    tr = trace("idc")
    s = RunSettings(params=AUX)
    df = run_batch(vs, tr, s, workers=1)
    assert "tyres.diameter_m" in df.columns
    for v, got in zip(vs, df["range_80_km"], strict=True):
        r = simulate(v, tr, replace(s, keep_series=False))
        assert got * 1000 == pytest.approx(r.thresholds[0].distance_m, rel=SAME)


def test_chunks_and_workers_do_not_change_results(e2o):
    tr = trace("idc")
    rng = np.random.default_rng(3)
    table = pl.DataFrame(
        {
            "drivetrain.gear_ratio": rng.uniform(7, 11, 30),
            "vehicle.mass_kg": rng.uniform(900, 1200, 30),
        }
    )
    s = RunSettings(params=AUX)
    a = run_batch(table, tr, s, vehicle=e2o, workers=1)
    b = run_batch(table, tr, s, vehicle=e2o, workers=1, chunk_cells=2000)  # many chunks
    c = run_batch(table, tr, s, vehicle=e2o, workers=2, chunk_cells=2000)
    d = run_batch(table, tr, s, vehicle=e2o, workers=1, chunk_cells=300)  # steps in blocks too
    assert rows_equal(b, c)  # processes: bit-identical
    for other in (b, d):
        assert other["range_80_km"].equals(a["range_80_km"])
        assert other["range_100_km"].equals(a["range_100_km"])
        np.testing.assert_allclose(other["energy_wh_per_km"], a["energy_wh_per_km"], rtol=1e-12)


def test_features_beyond_the_batch_fall_back_to_simulate_and_say_so(e2o):
    tr = trace("idc")
    s = RunSettings(params=AUX, trace_miss="follow")
    assert needs_simulate(s) == "trace_miss = 'follow'"
    assert needs_simulate(RunSettings(max_distance_m=1e4)) == "a distance stop"
    assert needs_simulate(RunSettings()) is None
    notes: list[str] = []
    table = pl.DataFrame({"vehicle.mass_kg": [950.0, 1100.0]})
    df = run_batch(table, tr, s, vehicle=e2o, workers=1, log=notes.append)
    assert set(df["engine"]) == {"simulate"}
    assert any("one by one with evsim.sim.engine.simulate" in n for n in notes)
    assert_agrees(df, reference("e2o", table, tr, s))


def test_an_input_that_draws_no_charge_never_reaches_its_threshold(e2o):
    tr = Trace(np.array([0.0, 10.0, 20.0]), np.zeros(3), None, "idle")
    table = pl.DataFrame({"loads.auxiliary_w": [0.0, 100.0]})
    df = run_batch(table, tr, RunSettings(params=AUX), vehicle=e2o, workers=1)
    assert df["range_80_km"][0] is None
    assert df["stop_reason"][0].startswith("no net charge")
    # with an auxiliary load the idling car empties its pack in 720000 C * 53.6 V / 100 W
    assert df["time_100_s"][1] == pytest.approx(720000.0 / (100.0 / 53.6), rel=1e-3)


def test_values_are_checked_against_the_vehicle_file_bounds(e2o):
    tr = trace("idc")
    with pytest.raises(InputError, match=r"regen\.fraction.*variant 1"):
        run_batch(
            pl.DataFrame({"regen.fraction": [0.5, 1.2]}),
            tr,
            RunSettings(),
            vehicle=e2o,
            bounds=all_parameter_paths(),
        )
    with pytest.raises(InputError, match=r"vehicle\.mass_kg.*variant 0: not a finite"):
        run_batch({"vehicle.mass_kg": [math.nan]}, tr, RunSettings(), vehicle=e2o)
    with pytest.raises(InputError, match=re.escape('did you mean "vehicle.mass_kg"')):
        run_batch(pl.DataFrame({"vehicle.mas_kg": [1000.0]}), tr, RunSettings(), vehicle=e2o)
    with pytest.raises(InputError, match="no loss model"):
        run_batch({"motor.loss_model.constant_w": [100.0]}, tr, RunSettings(), vehicle=e2o)
    with pytest.raises(InputError, match="base vehicle"):
        run_batch({"vehicle.mass_kg": [1000.0]}, tr, RunSettings())


def test_with_values_builds_what_load_vehicle_builds(e2o):
    over = {
        "vehicle.mass_kg": 1100.0,
        "drivetrain.gear_ratio": 9.5,
        "motor.power_max_w": 25000.0,
        "battery.capacity_ah": 180.0,
        "environment.wind_mps": 2.0,
    }
    a = with_values(e2o, over)
    b = load_vehicle("e2o", over)
    tr = trace("idc")
    s = RunSettings(params=AUX, keep_series=False)
    assert simulate(a, tr, s).range_km == simulate(b, tr, s).range_km
    # a loss model's defaulted base speed follows power / torque, as in build_vehicle
    cal = load_vehicle("e2o_calibrated")
    assert cal.parameters["motor.loss_model.base_speed_rpm"] is not None  # given in the file
    vs = variant_set({"vehicle.mass_kg": [1000.0, 1100.0]}, e2o)
    assert vs.vehicle(1).chassis.mass_kg == 1100.0
    assert math.isclose(vs.vehicle(0).chassis.mass_kg, 1000.0)


def test_local_workers_are_capped_at_the_cores(monkeypatch):
    """BUG (probe): ``workers = 60`` on 2 cores started 63 processes, one per chunk up to
    the number asked; a million would fork one per chunk. More processes than cores add
    nothing to a CPU-bound kernel, so the pool is at most the cores (at least 2)."""
    from evsim.sim import batch

    monkeypatch.setattr(batch.os, "cpu_count", lambda: 2)
    assert batch._workers_and_scheduler(10**9, 1_000_000, None)[0] == 2
    assert batch._workers_and_scheduler(10**9, 1, None)[0] == 1
    monkeypatch.setenv("EVSIM_WORKERS", "500")
    assert batch._workers_and_scheduler(10**9, None, None)[0] == 2
    monkeypatch.setattr(batch.os, "cpu_count", lambda: 1)  # a pool still possible on one core
    assert batch._workers_and_scheduler(10**9, 8, None)[0] == 2
    monkeypatch.setattr(batch.os, "cpu_count", lambda: 64)
    assert batch._workers_and_scheduler(10**9, 48, None)[0] == 48
