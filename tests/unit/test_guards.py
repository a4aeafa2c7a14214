"""Guards that warn instead of staying silent (issue 14, items 4 and 5).

Each guard is exercised in-process: an implausible vehicle value, a gap in an
input, a speed beyond the vehicle's envelope, a range missed because the input
ended, and ``evsim validate`` rejecting what the run's first lap rejects.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import evsim.runs.runner as runner
from evsim import cli
from evsim.analysis.check import check_warnings
from evsim.analysis.plausibility import BOUNDS, implausible_values
from evsim.inputs.cycles import MAX_CYCLE_GAP_S, read_cycle_csv, resample
from evsim.inputs.scenario import load_scenario
from evsim.inputs.trips import MAX_GAP_S, Gap
from evsim.inputs.vehicle import load_vehicle
from evsim.pipeline import run_scenario
from evsim.resources import data_dir
from evsim.runs.results import MAX_GAP_LINES, gap_warnings, results_document
from evsim.runs.runner import first_laps, preflight, run_one


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- plausibility


def test_bundled_vehicles_are_plausible():
    for name in ("e2o", "e2o_calibrated", "bmw_i3_60ah"):
        assert implausible_values(load_vehicle(name)) == [], name


@pytest.mark.parametrize(
    ("path", "value", "shown"),
    [
        ("vehicle.mass_kg", 1.2, "vehicle.mass_kg = 1.2 kg"),  # tonnes typed for kg
        ("vehicle.mass_kg", 61_000.0, "vehicle.mass_kg = 6.1e+04 kg"),
        ("vehicle.frontal_area_m2", 23.6, "vehicle.frontal_area_m2 = 23.6 m^2"),
        ("vehicle.drag_coefficient", 30.0, "vehicle.drag_coefficient = 30 is"),  # per cent
        ("drivetrain.gearbox_efficiency", 0.5, "drivetrain.gearbox_efficiency = 0.5 is"),
        ("battery.open_circuit_voltage_v", 5.36, "battery.open_circuit_voltage_v = 5.36 V"),
        ("battery.capacity_ah", 200_000.0, "battery.capacity_ah = 2e+05 Ah"),  # mAh
    ],
)
def test_an_implausible_value_is_named_with_its_range(path, value, shown):
    lines = implausible_values(load_vehicle("e2o", {path: value}))
    b = BOUNDS[path]
    assert any(shown in w for w in lines), lines
    assert any(f"{b.low:g}" in w and "road vehicles" in w for w in lines)


def test_an_ocv_table_is_checked_where_it_replaces_the_constant():
    """A cell's OCV typed for the pack's (3.29-4.04 V for 96 cells' 329-404 V) gave no word:
    the check read open_circuit_voltage_v, which the table replaces."""
    i3 = load_vehicle("bmw_i3_60ah")
    cell = [round(u / 96.0, 4) for u in i3.battery.ocv_table.y]
    lines = implausible_values(load_vehicle("bmw_i3_60ah", {"battery.ocv_table.ocv_v": cell}))
    assert lines[0] == (
        "battery.ocv_table.ocv_v = 3.427 V is outside what road vehicles have (24-1500 V): "
        "a decimal slip? The run goes on with it."
    )
    # mean OCV over SOC 0..1 of the table (trapezoid, 0.1 spacing) x 61.79 Ah
    u = i3.battery.ocv_table.y / 96.0
    mean = float(np.sum(u[1:] + u[:-1]) / 2.0 * 0.1)
    assert 3.85 < mean < 3.9
    assert lines[1] == (
        f"the pack energy (capacity_ah x the OCV table's mean over SOC) = "
        f"{mean * 61.79 / 1000.0:.4g} kWh is outside what road vehicles have (0.3-2000 kWh): "
        "a slip in the voltage or the capacity? The run goes on with it."
    )
    assert len(lines) == 2


def test_a_coastdown_vehicle_is_not_warned_of_the_drag_it_does_not_use():
    """With [vehicle.coastdown] the road load is A + B v + C v^2: c_w and A are not used,
    so a placeholder in them (the keys are required) is no implausible value of the run."""
    coast = {
        "vehicle.coastdown.a_n": 150.0,
        "vehicle.coastdown.b_n_per_mps": 1.0,
        "vehicle.coastdown.c_n_per_mps2": 0.4,
    }
    placeholders = {"vehicle.drag_coefficient": 1e-3, "vehicle.frontal_area_m2": 1e-3}
    assert implausible_values(load_vehicle("e2o", {**coast, **placeholders})) == []
    # without the coast-down they are the drag, and warned of
    lines = implausible_values(load_vehicle("e2o", placeholders))
    assert [w.split(" =")[0] for w in lines] == [
        "vehicle.frontal_area_m2",
        "vehicle.drag_coefficient",
    ]


def test_the_rolling_coefficient_is_checked_at_50_kmh():
    # eq. (3): f_r = f0 + f1 (v/100 km/h) + f4 (v/100 km/h)^4 = 0.098 + 0 + 0 at f0 = 0.098
    lines = implausible_values(load_vehicle("e2o", {"tyres.rolling_f0": 0.098}))
    (line,) = [w for w in lines if "rolling coefficient" in w]
    # 0.098 + 0.0015 * 0.5 + 0.0012 * 0.5^4 = 0.098825, shown to 4 digits
    assert "= 0.09882" in line or "= 0.09883" in line


def test_a_bound_itself_is_plausible():
    lo = BOUNDS["vehicle.mass_kg"].low
    assert implausible_values(load_vehicle("e2o", {"vehicle.mass_kg": lo})) == []
    assert implausible_values(load_vehicle("e2o", {"vehicle.mass_kg": lo * 0.999}))


# --------------------------------------------------------------------------- analytic check


def test_check_beyond_the_motor_speed_limit_warns(e2o):
    # n_m = v / (pi D) * 60 * i = (200 / 3.6) / (pi * 0.5472...) * 60 * 8.59 rpm
    n_m = 200 / 3.6 / (math.pi * e2o.tyres.diameter_m) * 60.0 * e2o.gearbox.ratio
    assert n_m == pytest.approx(16_656, abs=1)  # the figure
    line, power, empty = check_warnings(e2o, 200.0)  # and the pack's two limits
    assert "more than the pack can deliver" in power
    assert empty.startswith("the pack is empty after about 4 min")
    assert f"{n_m:,.0f} rpm" in line
    assert "6,746 rpm" in line
    assert "81.0 km/h" in line
    assert check_warnings(e2o, 81.0) == []  # top speed 81.0029 km/h


def test_cli_check_prints_the_warning_once(capsys):
    assert cli.main(["check", "--speed-kmh", "200"]) == 0
    out = capsys.readouterr().out
    assert out.count("16,656 rpm") == 1
    assert cli.main(["check", "--speed-kmh", "200", "--json"]) == 0
    cap = capsys.readouterr()
    json.loads(cap.out)  # stdout stays JSON
    assert "evsim: warning: at 200 km/h the motor would turn at 16,656 rpm" in cap.err
    assert cli.main(["check"]) == 0
    assert "!" not in capsys.readouterr().out  # the paper's 50 km/h: nothing to say


# --------------------------------------------------------------------------- gaps


def test_a_hole_in_a_cycle_is_a_gap_with_its_row(tmp_path):
    p = _write(
        tmp_path / "hole.csv",
        "# comment\ntime_s,speed_kmh\n0,0\n1,10\n2,20\n302,40\n303,0\n",
    )
    c = read_cycle_csv(p)
    assert c.gaps == (Gap(2.0, 300.0, row=6),)  # row 6 of the file is "302,40"
    assert resample(c, 0.5).gaps == c.gaps  # the file's gap, whatever the grid
    (line,) = gap_warnings(c)
    assert line.startswith(f"{p}: no samples for 300 s from t = 2 s, row 6 (longer than")
    assert gap_warnings(c, until_s=2.0) == []  # a run that stopped before it


def test_a_step_at_the_limit_is_not_a_gap(tmp_path):
    p = _write(tmp_path / "c.csv", f"time_s,speed_kmh\n0,0\n{MAX_CYCLE_GAP_S:g},30\n11,30\n")
    assert read_cycle_csv(p).gaps == ()
    assert read_cycle_csv(data_dir("cycles") / "nedc.csv").gaps == ()


def test_many_gaps_are_one_line(tmp_path):
    n = MAX_GAP_LINES + 2
    rows = "".join(f"{20 * k},10\n" for k in range(n + 1))
    c = read_cycle_csv(_write(tmp_path / "sparse.csv", "time_s,speed_kmh\n" + rows))
    assert len(c.gaps) == n
    (line,) = gap_warnings(c)
    assert f"{n} gaps" in line
    assert "longest 20 s" in line


def test_a_trip_gap_is_a_warning_and_an_event(tmp_path):
    rows = "".join(f"{t},20,350,0\n" for t in [0, 1, 2, 3, 12, 13])  # 9 s hole: over 5 s
    p = _write(
        tmp_path / "trip.csv", "time_s,speed_kmh,battery_voltage_v,battery_current_a\n" + rows
    )
    c = read_cycle_csv(p)
    assert c.gap_limit_s == MAX_GAP_S
    assert c.gaps == c.measured.gaps == (Gap(3.0, 9.0, row=6),)
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "t"\n[vehicle]\npreset = "e2o"\n'
        f'[[runs]]\nid = "trip"\ncycle = "{p.name}"\nrepeat = false\n',
    )
    doc = results_document(run_scenario(load_scenario(sc_file)))
    (run,) = doc["runs"]
    assert [w for w in run["warnings"] if "no samples for 9 s" in w]
    assert [e for e in run["events"] if e["kind"] == "data_gap"]


# --------------------------------------------------------------------------- speeds and ranges


def test_paper_runs_warn_of_their_speeds_only(paper_result):
    doc = results_document(paper_result)
    assert "warnings" not in doc  # the paper's vehicle and check are plausible
    speed = {
        r["id"]: [w for w in r["warnings"] if "beyond the vehicle's top speed" in w]
        for r in doc["runs"]
    }
    assert speed["nedc"] == [
        "the input asks for 120.0 km/h, beyond the vehicle's top speed of 81.0 km/h "
        "(the motor's speed_max_rpm, 6746 rpm); policy 'ignore'"
    ]
    assert [k for k, v in speed.items() if v] == ["nedc", "japanese"]  # 120 and 81.6 km/h
    for r in doc["runs"]:
        assert not [w for w in r["warnings"] if "input ended" in w or "no samples" in w]


def test_a_range_missed_because_the_input_ended(tmp_path):
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n[stop]\nsoc = [0.2, 0.0]\n'
        '[[runs]]\nid = "once"\ncycle = "nedc"\nrepeat = false\n'
        '[[runs]]\nid = "far"\ncycle = "nedc"\nrepeat = false\nstop = { distance_km = 50 }\n',
    )
    sc = load_scenario(sc_file)
    vehicles = preflight(sc)
    once = run_one(sc, sc.run("once"), vehicles)
    assert once.result.range_km == {"80": None, "100": None}
    km = once.result.distance_m / 1000.0
    assert km == pytest.approx(11.0, abs=0.1)  # one NEDC lap (11.01 km)
    (line,) = [w for w in once.warnings() if "input ended" in w]
    assert f"after {km:.2f} km (1180 s, repeat = false) before " in line
    assert "SOC 0.2 (range 80 %) and SOC 0 (range 100 %) were reached" in line
    far = run_one(sc, sc.run("far"), vehicles)
    (line,) = [w for w in far.warnings() if "input ended" in w]
    assert "(range 100 %) and stop.distance_km = 50 were reached" in line


def test_scenario_warnings_name_the_runs_that_give_them(tmp_path):
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n'
        'overrides = { "vehicle.mass_kg" = 1.2 }\n'
        "[analytic_check]\nspeed_kmh = 100.0\n"
        '[[runs]]\nid = "a"\nconstant = { speed_kmh = 30, duration_s = 60 }\nrepeat = false\n'
        '[[runs]]\nid = "b"\nconstant = { speed_kmh = 30, duration_s = 60 }\nrepeat = false\n'
        'overrides = { "battery.open_circuit_voltage_v" = 5.36 }\n',
    )
    sr = run_scenario(load_scenario(sc_file))
    doc = results_document(sr)
    mass, volt, check, empty = doc["warnings"]
    assert mass.startswith("vehicle 'Mahindra e2o (Bhatt 2016)': vehicle.mass_kg = 1.2 kg")
    assert volt.startswith("run b (overrides): battery.open_circuit_voltage_v = 5.36 V")
    assert check.startswith("analytic_check.speed_kmh: at 100 km/h the motor would turn")
    assert empty.startswith("analytic_check.speed_kmh: the pack is empty after about 57 min")
    assert [w for w in sr.all_warnings() if w[0] is None] == [(None, w) for w in doc["warnings"]]


# --------------------------------------------------------------------------- validate


def test_validate_rejects_what_the_first_lap_rejects(tmp_path, capsys):
    _write(tmp_path / "still.csv", "time_s,speed_kmh\n0,0\n1,0\n2,0\n")
    sc_file = _write(
        tmp_path / "never.toml",
        '[scenario]\nname = "never"\n[vehicle]\npreset = "e2o"\n'
        '[[runs]]\nid = "still"\ncycle = "still.csv"\nloads = { auxiliary_w = 0.0 }\n',
    )
    preflight(load_scenario(sc_file))  # the static checks pass it: only the lap can tell
    assert cli.main(["validate", str(sc_file)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "the stop can never be reached" in err
    assert "runs[0] (still)" in err


def test_validate_prints_the_warnings_and_what_it_leaves(tmp_path, capsys):
    _write(tmp_path / "hole.csv", "time_s,speed_kmh\n0,0\n1,10\n2,20\n302,40\n303,0\n")
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n'
        'overrides = { "vehicle.mass_kg" = 1.2 }\n[stop]\nsoc = [0.2]\n'
        '[[runs]]\nid = "once"\ncycle = "hole.csv"\nrepeat = false\n'
        '[[runs]]\nid = "loop"\ncycle = "nedc"\n',
    )
    assert cli.main(["validate", str(sc_file)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "valid scenario 's' with 2 run(s)" in out[0]
    assert sum("vehicle.mass_kg = 1.2 kg" in ln for ln in out) == 1
    assert sum("run once:" in ln and "no samples for 300 s" in ln for ln in out) == 1
    assert sum("run once:" in ln and "input ended" in ln for ln in out) == 1
    assert sum("run loop:" in ln and "120.0 km/h" in ln for ln in out) == 1
    assert out[-1].startswith("  checked only by the full run: the torque and battery warnings")
    assert "runs loop " in out[-1]


def test_first_laps_stop_after_two_laps():
    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_e2o.toml")
    vehicles = preflight(sc)
    fl = first_laps(sc, sc.run("nedc"), vehicles)
    assert (fl.outcome, fl.laps_run, fl.skipped) == (None, 2, "")  # the range needs ~6 laps


def test_all_warnings_lists_a_variant_only_for_what_its_base_does_not_say(paper_result):
    listed = paper_result.all_warnings()
    # the paper's 10 variant runs repeat their base runs' torque and speed warnings with
    # other counts: a report lists the base runs' 4 lines only, and the one line no base run
    # has: the gear ratio 10.5 turns the motor past the map's 10,000 rpm on NEDC's 120 km/h
    assert sum(len(o.warnings()) for o in paper_result.variation_runs) == 11
    assert [rid for rid, _ in listed] == [
        "nedc",
        "nedc",
        "japanese",
        "japanese",
        "nedc@drivetrain.gear_ratio=10.5",
    ]
    assert "run outside the motor map" in listed[-1][1]


def test_validate_prepares_the_variation_runs(tmp_path, capsys):
    """A Table III slope beyond the gradeability under 'follow' is refused by validate, as by the run."""
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n[simulation]\ntrace_miss = "follow"\n'
        '[[runs]]\nid = "c"\nconstant = { speed_kmh = 30, duration_s = 60 }\nrepeat = false\n'
        '[[variations]]\nparameter = "road.slope_pct"\nfrom = 0.0\nto = 60.0\nruns = ["c"]\n',
    )
    assert cli.main(["validate", str(sc_file)]) == 2
    err = capsys.readouterr().err
    assert "road.slope_pct" in err
    assert "cannot move on this slope" in err


def test_first_laps_leave_a_long_lap_to_the_run(monkeypatch):
    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_e2o.toml")
    vehicles = preflight(sc)
    monkeypatch.setattr(runner, "VALIDATE_MAX_STEPS", 2 * 1180 - 1)  # NEDC: 1180 steps a lap
    fl = first_laps(sc, sc.run("nedc"), vehicles)
    assert (fl.outcome, fl.laps_run) == (None, 0)
    assert fl.skipped == "not run: 2 lap(s) of 1180 steps are over validate's 2,359 steps"
    assert any("120.0 km/h" in w for w in fl.warnings)  # what the input says without running


def test_a_run_prints_each_warning_once(tmp_path, capsys):
    sc_file = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n'
        'overrides = { "vehicle.mass_kg" = 1.2 }\n[stop]\nsoc = [0.2]\n'
        '[[runs]]\nid = "once"\ncycle = "nedc"\nrepeat = false\n',
    )
    out_dir = tmp_path / "out"
    argv = [str(sc_file), "--out", str(out_dir), "--no-rrd", "--no-pdf", "--no-html", "-q"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("vehicle.mass_kg = 1.2 kg") == 1
    assert out.count("120.0 km/h") == 1  # the speed beyond the top speed, once
    assert "cannot reach this input" not in out  # the old second line for the same thing
    assert out.count("the input ended after") == 1
    doc = json.loads((out_dir / "results.json").read_text(encoding="utf-8"))
    assert len(doc["warnings"]) == 1
    assert len([w for w in doc["runs"][0]["warnings"] if "120.0 km/h" in w]) == 1


# --------------------------------------------------------------------------- probes of 2026-12-17


def test_a_map_short_of_the_motor_is_named():
    """A map ending below speed_max_rpm (or torque_max_nm) is a vehicle warning; rad/s is guessed."""
    assert any(
        "covers speeds up to 10000 rpm, short of speed_max_rpm = 20000" in w
        for w in implausible_values(load_vehicle("e2o", {"motor.speed_max_rpm": 20000.0}))
    )
    assert any(
        "torques up to 80 N m, short of torque_max_nm = 100" in w
        for w in implausible_values(load_vehicle("e2o", {"motor.torque_max_nm": 100.0}))
    )
    veh = load_vehicle("e2o")
    m = veh.motor.efficiency_map
    assert m is not None
    radps = replace(m, speed_rpm=m.speed_rpm * math.pi / 30.0)  # the axis written in rad/s
    lines = implausible_values(veh.with_(motor=replace(veh.motor, efficiency_map=radps)))
    assert any("(speeds in rad/s? 1047.2 rad/s is 10000 rpm)" in w for w in lines), lines


def test_a_map_far_below_any_drive_is_named():
    """Efficiencies divided by 100 twice (0.0092 for 92 %) are read as given; the best
    point below 0.5 is a vehicle warning. Every bundled vehicle's map reaches 0.85+."""
    veh = load_vehicle("e2o")
    m = veh.motor.efficiency_map
    assert m is not None
    assert not [w for w in implausible_values(veh) if "at best" in w]
    slipped = replace(m, efficiency=m.efficiency / 100.0)
    lines = implausible_values(veh.with_(motor=replace(veh.motor, efficiency_map=slipped)))
    best = float(m.efficiency.max()) / 100.0
    (line,) = [w for w in lines if "at best" in w]
    assert f"reaches an efficiency of {best:.3g} at best" in line
    assert "divided by 100 twice" in line
    for name in ("e2o", "bmw_i3_60ah"):
        v = load_vehicle(name)
        if v.motor.efficiency_map is not None:
            assert float(v.motor.efficiency_map.efficiency.max()) >= 0.85, name


def test_a_run_that_starts_below_a_threshold_says_its_range_is_no_range(tmp_path):
    """initial_soc 0.1 under thresholds 0.2 and 0: 'range 80 % = 0.00 km' was printed
    without a word (a probe); the 0 threshold is still a range."""
    f = _write(
        tmp_path / "s.toml",
        '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n[stop]\nsoc = [0.2, 0.0]\n'
        '[[runs]]\nid = "c"\ninitial_soc = 0.1\nconstant = { speed_kmh = 50, duration_s = 600 }\n',
    )
    (o,) = run_scenario(load_scenario(f)).runs
    assert o.result.range_km["80"] == 0.0
    assert o.result.range_km["100"] > 0.0
    (line,) = [w for w in o.warnings() if "starts at SOC" in w]
    assert line.startswith("the run starts at SOC 0.1, at or below SOC 0.2 (range 80 %): it is")
    assert "range 100 %" not in line


_RUN = '[scenario]\nname = "s"\n[vehicle]\npreset = "e2o"\n'


def test_follow_behind_the_input_is_a_warning(tmp_path):
    """Under follow, a car slower than its input says by how much (a probe: it said nothing)."""
    f = _write(
        tmp_path / "s.toml",
        _RUN + '[[runs]]\nid = "c"\nconstant = { speed_kmh = 100, duration_s = 600 }\n'
        'repeat = false\ntrace_miss = "follow"\n',
    )
    sr = run_scenario(load_scenario(f))
    o = sr.runs[0]
    v_top_kmh = o.vehicle.top_speed_from_motor_mps * 3.6
    np.testing.assert_array_equal(o.result.series["speed_mps"], v_top_kmh / 3.6)  # holds it
    (line,) = [w for w in o.warnings() if "fell behind" in w]
    assert f"up to {100 - v_top_kmh:.1f} km/h slower, 600 s beyond the tolerance" in line
    assert f"{(100 - v_top_kmh) / 3.6 * 600 / 1000:.2f} km short" in line


def test_a_full_pack_turning_recuperation_away_is_a_warning(tmp_path):
    """Downhill from a full pack: the energy the brakes took instead, against a pack with room.

    At 50 km/h on -6 % both runs drive the same steps; the one from SOC 0.9 stores all its
    recuperation (no step is curtailed), so its brakes take less by exactly the energy the
    full pack turned away.
    """
    f = _write(
        tmp_path / "s.toml",
        _RUN + '[[runs]]\nid = "full"\nconstant = { speed_kmh = 50, duration_s = 600 }\n'
        "repeat = false\nroad = { slope_pct = -6.0 }\n"
        '[[runs]]\nid = "room"\nconstant = { speed_kmh = 50, duration_s = 600 }\n'
        "repeat = false\nroad = { slope_pct = -6.0 }\ninitial_soc = 0.9\n",
    )
    sr = run_scenario(load_scenario(f))
    full, room = sr.runs
    assert room.result.flags["full_pack_steps"] == 0
    assert not any("full pack" in w for w in room.warnings())
    n = full.result.flags["full_pack_steps"]
    assert n == full.result.n_steps  # a constant speed from SOC 1: every step
    (line,) = [w for w in full.warnings() if "full pack" in w]
    lost_wh = (full.result.totals_j["brake"] - room.result.totals_j["brake"]) / 3600.0
    assert lost_wh > 100.0
    assert f"curtailed on {n} of {n} steps by a full pack" in line
    assert f": {lost_wh:.4g} Wh went to the friction brakes" in line


def test_the_torque_warning_names_a_slope_set_by_events(tmp_path):
    f = _write(
        tmp_path / "s.toml",
        _RUN + '[[runs]]\nid = "c"\nconstant = { speed_kmh = 50, duration_s = 600 }\n'
        "repeat = false\n"
        "[[runs.events]]\nat_time_s = 60\nset = { slope_pct = 25.0 }\n",
    )
    (o,) = run_scenario(load_scenario(f)).runs
    (line,) = [w for w in o.warnings() if "more torque" in w]
    assert "(slope 0 %, changed by its events)" in line


def test_a_payload_change_while_moving_is_a_warning_with_its_kinetic_energy(tmp_path):
    """A probe: +300 kg at 5 km into NEDC made 62 kJ of kinetic energy from nothing.

    Over NEDC, from rest to rest, the kinetic term telescopes: sum of lambda m (v1^2 - v0^2)/2
    is -lambda dm v_e^2 / 2 for a mass that grew by dm at speed v_e, the energy the warning
    names (with the opposite sign: the pack never paid it).
    """
    f = _write(
        tmp_path / "s.toml",
        _RUN + '[[runs]]\nid = "c"\ncycle = "nedc"\nrepeat = false\n'
        "[[runs.events]]\nat_distance_km = 5.0\nset = { payload_kg = 300.0 }\n",
    )
    (o,) = run_scenario(load_scenario(f)).runs
    (line,) = [w for w in o.warnings() if "kinetic energy" in w]
    kj = float(line.split("kinetic energy (")[1].split(" kJ")[0])
    assert kj == pytest.approx(-o.result.totals_j["kinetic"] / 1000.0, abs=0.05)
    assert kj > 50.0
    assert line.startswith("event at ")
    assert "schedule a payload change where the car stands" in line
