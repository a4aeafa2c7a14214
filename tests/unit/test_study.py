"""Parameter studies: the spec, the variants of each kind, elasticities, tornado, records, outputs.

Tolerances: elasticities against finite differences of ``simulate`` runs at
1e-9 relative (the batch agrees with simulate to that); sample moments of
20,000 draws within 3 standard errors.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from evsim.errors import ScenarioError
from evsim.inputs.cycles import load_bundled
from evsim.inputs.scenario import load_scenario
from evsim.inputs.vehicle import load_vehicle
from evsim.output import figures as F
from evsim.pipeline import run_scenario
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate
from evsim.studies.study import check_studies, low_high, parameter_values, sample

HEAD = """
[scenario]
name = "t"
[vehicle]
preset = "e2o"
[stop]
soc = [0.2, 0.0]
[[runs]]
id = "idc"
cycle = "idc"
record = false
[[runs]]
id = "jp"
cycle = "jp1015"
record = false
loads = { auxiliary_w = 500.0 }
"""


def scenario(tmp_path: Path, body: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text(HEAD + body, encoding="utf-8")
    return load_scenario(p)


def checked(tmp_path: Path, body: str) -> None:
    sc = scenario(tmp_path, body)
    check_studies(list(sc.studies), [r.id for r in sc.runs], sc.file)


# --------------------------------------------------------------------------- the spec


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            '[[studies]]\nname = "a"\nkind = "oat"\nruns = ["idc"]\n[[studies.parameters]]\npath = "vehicle.mas_kg"\nvalues = [1.0]\n',
            'did you mean "vehicle.mass_kg"',
        ),
        (
            '[[studies]]\nname = "a"\nkind = "oat"\nruns = ["idx"]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\nvalues = [1000.0]\n',
            "unknown run id",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "oat"\nruns = ["idc"]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\n',
            "give the values or a range",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "oat"\nruns = ["idc"]\n[[studies.parameters]]\npath = "regen.fraction"\nvalues = [0.5, 1.5]\n',
            "<= 1",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "random"\nruns = ["idc"]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\ndistribution = "normal"\nmean = 1000.0\nstd = 50.0\n',
            "needs a number of samples",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "random"\nruns = ["idc"]\nsamples = 5\n[[studies.parameters]]\npath = "vehicle.mass_kg"\ndistribution = "triangular"\nlow = 900.0\nhigh = 1100.0\n',
            "needs mode",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "calibration"\nruns = ["idc"]\n[[studies.parameters]]\npath = "regen.fraction"\nlow = 0.2\n',
            "needs bounds",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "grid"\nruns = ["idc"]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\nrange = { start = 900.0, stop = 1100.0, num = 4000 }\n[[studies.parameters]]\npath = "drivetrain.gear_ratio"\nrange = { start = 7.0, stop = 11.0, num = 4000 }\n',
            "the grid has 16000000 variants",
        ),
        (
            '[[studies]]\nname = "a"\nkind = "oat"\nruns = ["idc"]\nrecord = [{ "drivetrain.gear_ratio" = 9.0 }]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\nvalues = [1000.0]\n',
            "not a parameter of this study",
        ),
    ],
)
def test_bad_studies_are_refused_with_the_key(tmp_path, body, message):
    with pytest.raises(ScenarioError, match="studies") as e:
        checked(tmp_path, body)
    assert message in str(e.value)


def test_unknown_kind_is_refused_at_load(tmp_path):
    with pytest.raises(ScenarioError, match="kind"):
        scenario(
            tmp_path,
            '[[studies]]\nname = "a"\nkind = "sweeep"\nruns = ["idc"]\n[[studies.parameters]]\npath = "vehicle.mass_kg"\nvalues = [1.0]\n',
        )


def test_parameter_values_lists_and_ranges():
    p = {"values": None, "range": {"start": 7.0, "stop": 11.0, "num": 5, "step": None}}
    assert parameter_values(p) == [7.0, 8.0, 9.0, 10.0, 11.0]
    p = {"values": None, "range": {"start": 7.5, "stop": 10.5, "num": None, "step": 0.5}}
    assert parameter_values(p) == pytest.approx([7.5, 8.0, 8.5, 9.0, 9.5, 10.0, 10.5])
    assert parameter_values({"values": [3.0, 1.0], "range": None}) == [3.0, 1.0]


def _p(path, dist, **kw):
    base = dict.fromkeys(("mean", "std", "median", "sigma", "mode", "low", "high"))
    return {"path": path, "distribution": dist, **base, **kw}


def test_sampling_is_seeded_bounded_and_has_the_stated_moments():
    ps = [
        _p("a", "uniform", low=2.0, high=4.0),
        _p("b", "normal", mean=10.0, std=2.0),
        _p("c", "normal", mean=10.0, std=2.0, low=9.0, high=13.0),
        _p("d", "lognormal", median=350.0, sigma=0.5),
        _p("e", "triangular", low=0.0, mode=1.0, high=4.0),
    ]
    n = 20_000
    x = sample(ps, n, seed=1)
    y = sample(ps, n, seed=1)
    z = sample(ps, n, seed=2)
    for k in x:
        assert np.array_equal(x[k], y[k])
        assert not np.array_equal(x[k], z[k])
    se = 3.0 / math.sqrt(n)
    assert x["a"].min() >= 2.0
    assert x["a"].max() <= 4.0
    assert abs(x["a"].mean() - 3.0) < se * (2.0 / math.sqrt(12)) * 1.01 + 1e-12
    assert abs(x["b"].mean() - 10.0) < se * 2.0
    assert abs(x["b"].std() - 2.0) < 0.05
    assert x["c"].min() >= 9.0
    assert x["c"].max() <= 13.0
    assert abs(np.median(x["d"]) - 350.0) < 350.0 * 0.5 * 4 * se
    assert x["e"].min() >= 0.0
    assert x["e"].max() <= 4.0
    assert abs(x["e"].mean() - 5.0 / 3.0) < se * 0.85
    # the tornado of an unbounded distribution spans its 5 % and 95 % quantiles
    lo, hi = low_high(ps[1], "random")
    assert (lo, hi) == pytest.approx((10.0 - 1.6449 * 2.0, 10.0 + 1.6449 * 2.0), rel=1e-4)


def test_draws_that_overflow_are_the_distributions_fault_not_the_values():
    """sigma 1e300 made exp() infinite, and the message was 'value out of bounds, got inf'
    on variant 0; it names the distribution now. Truncated by bounds, it samples."""
    from evsim.errors import InputError

    wide = _p("vehicle.mass_kg", "lognormal", median=1000.0, sigma=1e300)
    with pytest.raises(InputError) as err:
        sample([wide], 20, seed=0)
    msg = str(err.value)
    assert msg.startswith("vehicle.mass_kg: ")
    assert "of 20 draws of its lognormal distribution (median 1000, sigma 1e+300)" in msg
    assert "overflow to infinity" in msg
    x = sample([{**wide, "low": 900.0, "high": 1100.0}], 20, seed=0)["vehicle.mass_kg"]
    assert ((x >= 900.0) & (x <= 1100.0)).all()


def test_a_study_notes_its_variants_beyond_a_limit_and_its_idle_parameters(tmp_path: Path):
    """Variants a plain run would warn about (175 kW of auxiliary load: every step beyond the
    pack) fed the statistics in silence, and so did a parameter the run's physics never
    reads (the 0-60 time is checked, not simulated): both are notes now (a probe)."""
    p = tmp_path / "s.toml"
    p.write_text(
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n[stop]\nlaps = 1\n'
        '[[runs]]\nid = "c"\nconstant = { speed_kmh = 40.0, duration_s = 60 }\n'
        '[[studies]]\nname = "o"\nkind = "oat"\nruns = ["c"]\n'
        '[[studies.parameters]]\npath = "vehicle.acceleration_0_60_s"\nvalues = [10.0, 12.0]\n'
        '[[studies.parameters]]\npath = "loads.auxiliary_w"\nvalues = [300.0, 175000.0]\n'
    )
    st = run_scenario(load_scenario(p)).studies[0]
    notes = st.summary()["notes"]
    (batt,) = [n for n in notes if "over_battery_steps" in n]
    n_hit = int((st.table["over_battery_steps"] > 0).sum())
    assert n_hit >= 2  # the 175 kW value and its tornado variant
    assert batt.startswith(f"run c: {n_hit} of {st.table.height} variants (not the base run)")
    assert "more power than the battery can deliver" in batt
    (idle,) = [n for n in notes if "changes none" in n]
    assert idle.startswith("run c: vehicle.acceleration_0_60_s changes none of its results")
    assert not [n for n in notes if "loads.auxiliary_w changes none" in n]
    assert not [n for n in notes if "over_torque_steps" in n]  # 40 km/h on the level


def test_a_calibration_says_what_it_did_not_fit_and_what_it_cannot_estimate(tmp_path: Path):
    """One target for two parameters, one of which no target depends on (the top speed is
    checked, not simulated): the vehicle file called it 'fitted', and a standard error was
    quoted from s^2 with no residual left (a probe). Neither now."""
    p = tmp_path / "c.toml"
    p.write_text(
        '[scenario]\nname = "c"\n[vehicle]\npreset = "e2o"\n[stop]\nsoc = [0.2]\n'
        '[[runs]]\nid = "c50"\nconstant = { speed_kmh = 50.0 }\n'
        '[[studies]]\nname = "fit"\nkind = "calibration"\nruns = ["c50"]\n'
        "targets_from = []\nmax_evaluations = 30\n"
        '[[studies.targets]]\nrun = "c50"\nrange_km = { "80" = 110.0 }\n'
        '[[studies.parameters]]\npath = "vehicle.drag_coefficient"\nlow = 0.2\nhigh = 0.4\n'
        '[[studies.parameters]]\npath = "vehicle.top_speed_kmh"\nlow = 50.0\nhigh = 150.0\n'
    )
    st = run_scenario(load_scenario(p)).studies[0]
    ident = st.result.identifiability
    assert ident["n_targets"] == 1
    assert ident["standard_errors"] == {
        "vehicle.drag_coefficient": None,
        "vehicle.top_speed_kmh": None,
    }
    assert "vehicle.top_speed_kmh" in ident["insensitive"]
    text = st.vehicle_text()
    assert re.search(r"\ntop_speed_kmh = 81.0 +# not fitted \(81\): no target depends on it", text)
    assert "fitted: vehicle.drag_coefficient; not fitted (no target depends on them): " in text
    assert "1 values of the scenario's targets" in text
    from evsim.studies.calibration import describe_identifiability

    assert any("no residual is left" in line for line in describe_identifiability(ident))


def test_a_study_of_a_run_without_a_range_shows_none(tmp_path: Path, capsys) -> None:
    """A one-pass run that ends before its threshold has no range: its tornado bars were
    ranked 1 and 2 with '-' for both ranges, and the elasticity table had a column of
    dashes headed 'elasticity 80 %' (a probe). Its tornado is its energy per km now, and
    the elasticity table only the energy's column."""
    p = tmp_path / "n.toml"
    p.write_text(
        '[scenario]\nname = "n"\n[vehicle]\npreset = "e2o"\n[stop]\nsoc = [0.2]\n'
        '[[runs]]\nid = "c"\nconstant = { speed_kmh = 50.0, duration_s = 600 }\nrepeat = false\n'
        '[[studies]]\nname = "o"\nkind = "oat"\nruns = ["c"]\n'
        '[[studies.parameters]]\npath = "vehicle.mass_kg"\nvalues = [800.0, 1200.0]\n'
    )
    st = run_scenario(load_scenario(p)).studies[0]
    # ranked by its energy per km instead (a study of a logged trip had no tornado)
    (bar,) = st.tornado
    assert bar["rank"] == 1
    assert "swing_km" not in bar
    lo, hi = bar["energy_at_low_wh_per_km"], bar["energy_at_high_wh_per_km"]
    assert bar["swing_wh_per_km"] == hi - lo
    assert hi > lo  # 1200 kg draws more than 800 kg
    capsys.readouterr()
    st.print_summary()
    out = capsys.readouterr().out
    assert "tornado (energy at the terminals" in out
    assert "range at the parameter's low" not in out
    assert "elasticity 80 %" not in out
    f = F.with_rc(lambda: [F.fig_tornado("o", "s1", st.tornado)])[0]
    assert f is not None
    assert "energy at the terminals [Wh/km] (no range)" in f.svg


def test_a_study_notes_a_load_its_runs_events_set(tmp_path: Path) -> None:
    """A scheduled payload at 600 s replaced the study's payload values from then on, in
    silence (a probe); the study notes it."""
    p = tmp_path / "e.toml"
    p.write_text(
        '[scenario]\nname = "e"\n[vehicle]\npreset = "e2o"\n[stop]\nlaps = 1\n'
        '[[runs]]\nid = "c"\nconstant = { speed_kmh = 40.0, duration_s = 1200 }\n'
        "[[runs.events]]\nat_time_s = 600\nset = { payload_kg = 200.0 }\n"
        '[[studies]]\nname = "o"\nkind = "oat"\nruns = ["c"]\n'
        '[[studies.parameters]]\npath = "loads.payload_kg"\nvalues = [0.0, 100.0]\n'
    )
    notes = run_scenario(load_scenario(p)).studies[0].summary()["notes"]
    (line,) = [n for n in notes if "scheduled events" in n]
    assert line == (
        "run c: its scheduled events set payload_kg (first at time 600 s): from there on every "
        "variant drives the event's payload_kg, not the study's loads.payload_kg"
    )


# --------------------------------------------------------------------------- oat, end to end


OAT = """
[[studies]]
name = "oat"
kind = "oat"
runs = ["idc", "jp"]
record = [{ "drivetrain.gear_ratio" = 10.5 }]
[[studies.parameters]]
path = "drivetrain.gear_ratio"
values = [8.0, 10.5]
[[studies.parameters]]
path = "vehicle.mass_kg"
values = [900.0, 1000.0, 1140.0]
[[studies.parameters]]
path = "road.slope_pct"
values = [0.0, 2.0]
[[studies.parameters]]
path = "auxiliary.power_w"
values = [200.0, 700.0]
"""


@pytest.fixture(scope="module")
def oat(tmp_path_factory):
    sc = scenario(tmp_path_factory.mktemp("oat"), OAT)
    sr = run_scenario(sc)
    return sc, sr, sr.studies[0]


def _simulate(rid: str, over: dict, slope: float = 0.0, aux: float | None = None) -> float:
    cyc = load_bundled("idc" if rid == "idc" else "jp1015")
    tr = Trace(cyc.time_s, cyc.speed_mps, None, rid)
    veh = load_vehicle("e2o", over)
    a = aux if aux is not None else (500.0 if rid == "jp" else veh.auxiliary_w)
    r = simulate(veh, tr, RunSettings(params=StepParams(slope, 0.0, a), keep_series=False))
    return r.range_km["80"]


def test_oat_varies_one_parameter_at_a_time(oat):
    _, _, st = oat
    t = st.table
    own = t.filter((pl.col("role") == "oat") & (pl.col("run") == "idc"))
    assert own.height == 2 + 3 + 2 + 2
    row = own.filter(pl.col("label") == "vehicle.mass_kg = 1140").row(0, named=True)
    assert row["drivetrain.gear_ratio"] == 8.59
    assert row["road.slope_pct"] == 0.0
    assert row["range_80_km"] == pytest.approx(
        _simulate("idc", {"vehicle.mass_kg": 1140.0}), rel=1e-9
    )
    slope = own.filter(pl.col("label") == "road.slope_pct = 2").row(0, named=True)
    assert slope["range_80_km"] == pytest.approx(_simulate("idc", {}, slope=2.0), rel=1e-9)


def test_elasticities_are_central_differences_around_the_base(oat):
    _, _, st = oat
    e = next(
        x
        for x in st.elasticities
        if x["run"] == "idc" and x["parameter"] == "drivetrain.gear_ratio"
    )
    r0 = _simulate("idc", {})
    rm = _simulate("idc", {"drivetrain.gear_ratio": 8.59 * 0.99})
    rp = _simulate("idc", {"drivetrain.gear_ratio": 8.59 * 1.01})
    assert e["elasticity_range_80"] == pytest.approx((rp - rm) / r0 / 0.02, rel=1e-6)
    # at a base of zero (the slope) there is no percent change: a sensitivity per unit instead
    s = next(x for x in st.elasticities if x["run"] == "idc" and x["parameter"] == "road.slope_pct")
    assert s["elasticity_range_80"] is None
    assert s["sensitivity_range_80_km_per_unit"] < 0


def test_tornado_ranks_by_swing(oat):
    _, _, st = oat
    bars = [b for b in st.tornado if b["run"] == "idc"]
    swings = [abs(b["swing_km"]) for b in bars]
    assert swings == sorted(swings, reverse=True)
    assert [b["rank"] for b in bars] == [1, 2, 3, 4]
    assert bars[0]["parameter"] == "road.slope_pct"


def test_a_run_level_auxiliary_load_overrides_the_vehicle_parameter(oat):
    _, _, st = oat
    jp = st.table.filter((pl.col("run") == "jp") & (pl.col("varied") == "auxiliary.power_w"))
    assert jp["range_80_km"].n_unique() == 1  # the run's loads.auxiliary_w = 500 W wins
    assert any("overrides auxiliary.power_w" in n for n in st.notes)
    idc = st.table.filter((pl.col("run") == "idc") & (pl.col("label") == "auxiliary.power_w = 700"))
    assert idc["range_80_km"][0] == pytest.approx(_simulate("idc", {}, aux=700.0), rel=1e-9)


def test_recorded_variants_keep_their_series_and_overlay(oat):
    _, _, st = oat
    frame = st.series_frame()
    assert set(frame["variant_label"]) == {"base", "drivetrain.gear_ratio = 10.5"}
    assert set(frame["run"]) == {"idc", "jp"}
    assert {"time_s", "soc", "motor_speed_rpm"} <= set(frame.columns)
    hi = frame.filter((pl.col("run") == "idc") & (pl.col("variant_label") != "base"))
    assert hi["soc"][-1] == pytest.approx(0.0, abs=1e-9)


def test_summary_is_json_and_outputs_are_written(oat, tmp_path):
    _, _sr, st = oat
    doc = st.summary()
    json.dumps(doc, allow_nan=False)
    assert doc["files"] == ["studies/oat.parquet", "studies/oat_series.parquet"]
    assert "seconds" not in json.dumps(doc)  # results.json stays deterministic

    class Stage:
        def path(self, name: str) -> Path:
            p = tmp_path / name
            p.parent.mkdir(parents=True, exist_ok=True)
            return p

    st.write(Stage())
    back = pl.read_parquet(tmp_path / "studies" / "oat.parquet")
    assert back.height == st.table.height
    assert (tmp_path / "studies" / "oat_series.parquet").stat().st_size > 0
    st.print_summary()


# --------------------------------------------------------------------------- grid, random


def test_grid_is_the_full_product_with_statistics(tmp_path):
    body = """
[[studies]]
name = "g"
kind = "grid"
runs = ["idc"]
[[studies.parameters]]
path = "vehicle.mass_kg"
range = { start = 900.0, stop = 1200.0, num = 4 }
[[studies.parameters]]
path = "regen.fraction"
values = [0.5, 1.0]
[[studies.parameters]]
path = "vehicle.rotating_mass_in_inertia"
values = [false, true]
"""
    sr = run_scenario(scenario(tmp_path, body))
    st = sr.studies[0]
    g = st.table.filter(pl.col("role") == "grid")
    assert g.height == 16
    assert (
        g.select("vehicle.mass_kg", "regen.fraction", "vehicle.rotating_mass_in_inertia").n_unique()
        == 16
    )
    stat = next(s for s in st.statistics if s["quantity"] == "range_80_km")
    assert stat["spearman"]["vehicle.mass_kg"] < 0 < stat["spearman"]["regen.fraction"]
    assert stat["p5"] <= stat["p50"] <= stat["p95"]


def test_random_studies_are_reproducible(tmp_path):
    body = """
[[studies]]
name = "r"
kind = "random"
runs = ["idc"]
samples = 50
seed = {seed}
[[studies.parameters]]
path = "loads.payload_kg"
distribution = "triangular"
low = 0.0
mode = 75.0
high = 300.0
[[studies.parameters]]
path = "tyres.rolling_f0"
distribution = "normal"
mean = 0.009
std = 0.001
low = 0.006
"""
    a = run_scenario(scenario(tmp_path, body.replace("{seed}", "3"), "a.toml")).studies[0].table
    b = run_scenario(scenario(tmp_path, body.replace("{seed}", "3"), "b.toml")).studies[0].table
    c = run_scenario(scenario(tmp_path, body.replace("{seed}", "4"), "c.toml")).studies[0].table
    cols = ["loads.payload_kg", "tyres.rolling_f0", "range_80_km"]
    assert a.select(cols).equals(b.select(cols))
    assert not a.select(cols).equals(c.select(cols))
    s = a.filter(pl.col("role") == "sample")
    assert s.height == 50
    assert s["tyres.rolling_f0"].min() >= 0.006
    # one sample against simulate
    row = s.row(7, named=True)
    cyc = load_bundled("idc")
    veh = load_vehicle("e2o", {"tyres.rolling_f0": row["tyres.rolling_f0"]})
    r = simulate(
        veh,
        Trace(cyc.time_s, cyc.speed_mps, None, "idc"),
        replace(
            RunSettings(params=StepParams(0.0, row["loads.payload_kg"], 350.0)), keep_series=False
        ),
    )
    assert row["range_80_km"] == pytest.approx(r.range_km["80"], rel=1e-9)


def test_results_json_names_no_study_file_it_does_not_write(oat):
    """Without "parquet" in outputs.artefacts the study's files are not written (the CLI writes
    them with the runs' series), so results.json names none (a probe found one named)."""
    from dataclasses import replace

    from evsim.runs.results import results_document

    _, sr, _ = oat
    assert results_document(sr)["studies"][0]["files"] == [
        "studies/oat.parquet",
        "studies/oat_series.parquet",
    ]
    without = replace(sr, scenario=replace(sr.scenario, artefacts=("results", "html")))
    assert results_document(without)["studies"][0]["files"] == []
    # nor does the report (a probe: its study section listed studies/g.parquet, absent)
    from evsim.output.report import _studies

    assert "oat.parquet" in repr(_studies(sr)[0]["blocks"])
    assert "parquet" not in repr(_studies(without)[0]["blocks"])
