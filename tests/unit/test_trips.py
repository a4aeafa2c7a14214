"""Logged trips: the reader, the GPS elevation filter, gaps, the initial SOC, the measured totals.

Hand calculations are exact in binary floating point up to rounding, so they
are held to 1e-12 relative; the filter's tolerances are stated where they are
used; the bundled trips are checked against the dataset's own overview
(``trips.csv``, integrated from the 10 Hz originals).
"""

from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from evsim.errors import CycleError, InputError, ScenarioError
from evsim.inputs.cycles import (
    bundled_cycle_names,
    bundled_trip_names,
    load_bundled,
    read_cycle_csv,
    resample,
    resolve_cycle,
)
from evsim.inputs.scenario import load_scenario, scenario_spec
from evsim.inputs.trips import (
    MAX_GAP_S,
    MAX_ROAD_GRADE_PCT,
    Gap,
    find_gaps,
    grade_from_gps_elevation,
    measured_totals,
)
from evsim.resources import data_dir
from evsim.runs.runner import preflight, run_one

TUM = data_dir("cycles") / "measured" / "tum_i3"
HEADER = (
    "time_s,speed_kmh,elevation_m,battery_voltage_v,battery_current_a,"
    "battery_power_mean_w,soc_pct,battery_temperature_c,ambient_temperature_c\n"
)


def _write(tmp_path: Path, text: str, name: str = "trip.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _overview() -> dict[str, dict[str, str]]:
    with (TUM / "trips.csv").open(encoding="utf-8", newline="") as fh:
        return {row["trip"]: row for row in csv.DictReader(fh)}


# --------------------------------------------------------------------------- reader


def test_reader_keeps_measured_columns_and_counts_empty_cells(tmp_path: Path) -> None:
    text = HEADER + (
        "0,0,500,400,10,4100,,20,5\n"  # the first SOC cell is empty
        "1,36,500,400,20,7000,80,20,5\n"
        "2,36,500,380,,-1000,79.5,,5\n"  # current and battery temperature missing
        "3,0,500,390,0,5,79.5,21,5\n"
    )
    cyc = read_cycle_csv(_write(tmp_path, text))
    m = cyc.measured
    assert m is not None
    assert set(m.columns) == {
        "elevation_m",
        "battery_voltage_v",
        "battery_current_a",
        "battery_power_mean_w",
        "soc_pct",
        "battery_temperature_c",
        "ambient_temperature_c",
    }
    assert dict(m.missing) == {
        "elevation_m": 0,
        "battery_voltage_v": 0,
        "battery_current_a": 1,
        "battery_power_mean_w": 0,
        "soc_pct": 1,
        "battery_temperature_c": 1,
        "ambient_temperature_c": 0,
    }
    assert math.isnan(m.columns["battery_current_a"][2])
    assert math.isnan(m.columns["soc_pct"][0])
    assert m.first_valid("soc_pct") == (1.0, 80.0)
    # an empty cell reads from its neighbours: (20 + 0) / 2 at t = 2 s
    assert float(m.at("battery_current_a", 2.0)) == 10.0
    # temperatures are inputs over time, linear between samples
    assert float(m.at("battery_temperature_c", 2.5)) == pytest.approx(20.75, rel=1e-12)
    assert m.gaps == ()
    # the grade is the filtered one: a flat log stays flat
    assert cyc.grade_pct is not None
    np.testing.assert_array_equal(cyc.grade_pct, np.zeros(4))
    # resampling keeps the log on its own time axis
    fine = resample(cyc, 0.5)
    assert fine.n_samples == 7
    assert fine.measured is m


def test_a_plain_cycle_has_no_log_and_keeps_its_exact_elevation(tmp_path: Path) -> None:
    # without measured columns elevation_m is an exact profile: 1 m over 50 m = 2 %
    cyc = read_cycle_csv(_write(tmp_path, "time_s,speed_kmh,elevation_m\n0,0,100\n10,36,101\n"))
    assert cyc.measured is None
    assert cyc.grade_pct is not None
    np.testing.assert_allclose(cyc.grade_pct, [2.0, 2.0], rtol=1e-12)


BAD_TRIPS = [
    # (id, content, fragments of the one-line message)
    (
        "misspelled_measured_column",
        "time_s,speed_kmh,batery_voltage_v\n0,0,400\n1,1,400\n",
        ["row 1 (header)", "'batery_voltage_v'", 'did you mean "battery_voltage_v"', "soc_pct"],
    ),
    (
        "unknown_column",
        "time_s,speed_kmh,soc_pct,odometer_km\n0,0,80,0\n1,1,80,0\n",
        ["row 1 (header)", "unknown column 'odometer_km' (column 4)", "valid columns: time_s"],
    ),
    (
        "empty_speed_in_a_trip",
        "time_s,speed_kmh,soc_pct\n0,0,80\n1,,80\n",
        ["row 3, column speed_kmh", "got ''", "a decimal number"],
    ),
    (
        "empty_time_in_a_trip",
        "time_s,speed_kmh,soc_pct\n0,0,80\n,1,80\n",
        ["row 3, column time_s", "got ''"],
    ),
    (
        "written_nan_in_a_measured_column",
        "time_s,speed_kmh,battery_current_a\n0,0,1\n1,1,nan\n",
        ["row 3, column battery_current_a", "'nan'", "finite"],
    ),
    (
        "soc_above_100",
        "time_s,speed_kmh,soc_pct\n0,0,80\n1,1,120\n",
        ["row 3, column soc_pct", "value out of range", "got '120'", "between 0 and 100 %"],
    ),
    (
        "negative_voltage",
        "time_s,speed_kmh,battery_voltage_v\n0,0,400\n1,1,-1\n",
        ["row 3, column battery_voltage_v", "got '-1'", "between 0 and 2000 V"],
    ),
    (
        "not_a_number",
        "time_s,speed_kmh,soc_pct\n0,0,80\n1,1,high\n",
        ["row 3, column soc_pct", "got 'high'", "a decimal number"],
    ),
    (
        # 30 hour-long steps at 400 km/h: 12,000 km, a 5 m grid of 2.4 M points (101 such
        # rows took 1.6 GB, even under validate)
        "elevation_over_too_long_a_drive",
        "time_s,speed_kmh,elevation_m,soc_pct\n"
        + "".join(f"{3600 * i},400,{100 + i % 7},50\n" for i in range(31)),
        ["column elevation_m", "spans 12,000 km of driving", "at most 2,000,000 points"],
    ),
]


@pytest.mark.parametrize(
    ("content", "fragments"), [b[1:] for b in BAD_TRIPS], ids=[b[0] for b in BAD_TRIPS]
)
def test_bad_trips_get_one_line(tmp_path: Path, content: str, fragments: list[str]) -> None:
    path = _write(tmp_path, content, "bad_trip.csv")
    with pytest.raises(CycleError) as err:
        read_cycle_csv(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"


# --------------------------------------------------------------------------- bundled trips


def test_bundled_trips_are_named_by_set_and_trip() -> None:
    names = bundled_trip_names()
    assert len(names) == 20
    assert names[0] == "tum_i3/TripA03"
    assert "tum_i3/TripB37" in names
    # the standard cycles (evsim cycles) are unchanged
    assert len(bundled_cycle_names()) == 23
    cyc = resolve_cycle("tum_i3/TripA03")
    assert cyc.name == "TripA03"
    assert cyc.source == "bundled:tum_i3/TripA03"
    path = TUM / "trips" / "TripA03.csv"
    assert cyc.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    # a path to the same file reads the same data
    same = resolve_cycle(str(path))
    np.testing.assert_array_equal(same.speed_mps, cyc.speed_mps)
    assert same.source == str(path)


def test_unknown_bundled_trip_has_a_hint() -> None:
    with pytest.raises(CycleError) as err:
        load_bundled("tum_i3/TripB37x")
    msg = str(err.value)
    assert "unknown bundled trip" in msg
    assert 'did you mean "tum_i3/TripB37"' in msg
    # resolve_cycle sends a name of a bundled set to the bundled trips
    with pytest.raises(CycleError, match="unknown bundled trip"):
        resolve_cycle("tum_i3/TripZ99")


@pytest.mark.parametrize("trip", ["TripA03", "TripB37", "TripB34"])
def test_bundled_trip_totals_against_the_overview(trip: str) -> None:
    row = _overview()[trip]
    cyc = load_bundled(f"tum_i3/{trip}")
    assert cyc.measured is not None
    totals = measured_totals(cyc.measured)
    e_10hz = float(row["energy_wh_measured"])
    # The 1 Hz trapezoid misses the current's sub-second peaks; on the 20 trips it is
    # within -0.90 % .. +0.77 % of the 10 Hz figure: 1 % bounds it.
    assert totals["energy_wh"] == pytest.approx(e_10hz, rel=0.01)
    # The per-second mean power integrates the 10 Hz samples (all 20 trips within 0.1 %).
    assert totals["energy_mean_power_wh"] == pytest.approx(e_10hz, rel=0.001)
    assert totals["charge_ah"] == pytest.approx(float(row["charge_ah_measured"]), rel=0.01)
    # distance: the 1 Hz and the 10 Hz integrals of the speed agree to 0.15 % (TripB34 0.12 %)
    assert totals["distance_km"] == pytest.approx(float(row["distance_km"]), rel=0.0015)


def test_trip_b34s_end_soc_is_compared_where_its_log_ends(tmp_path: Path) -> None:
    """TripB34's soc_pct ends at 293 s of 733 s (440 empty samples): its end SOC was the
    simulated one at 733 s against the log's at 293 s, a -4.6 % deviation presented as
    the model's (a probe). Both are now at 293 s, and a warning says so."""
    from evsim.inputs.scenario import load_scenario
    from evsim.pipeline import run_scenario

    p = tmp_path / "b34.toml"
    p.write_text(
        '[scenario]\nname = "b34"\n[vehicle]\npreset = "bmw_i3_60ah"\n'
        '[[runs]]\nid = "b34"\ncycle = "tum_i3/TripB34"\nrepeat = false\n'
    )
    (o,) = run_scenario(load_scenario(p)).runs
    doc = o.summary()
    meas, sim = doc["measured"], doc["simulated"]
    assert meas["soc_end_time_s"] == 293.0
    s = o.result.series
    t = np.concatenate(([0.0], s["time_s"]))
    y = np.concatenate(([o.vehicle.battery.initial_soc], s["soc"]))
    assert sim["soc_end"] == pytest.approx(float(np.interp(293.0, t, y)), abs=1e-15)
    assert sim["soc_end"] != o.result.final_soc
    assert abs(sim["soc_end"] - meas["soc_end"]) < 0.005  # within half a SOC point there
    assert doc["deviation_pct"]["soc_end"] == pytest.approx(
        100.0 * (sim["soc_end"] / meas["soc_end"] - 1.0), rel=1e-12
    )
    (line,) = [w for w in o.warnings() if "last soc_pct sample" in w]
    assert "t = 293 s, 440 s before the end (733 s)" in line


def test_an_end_soc_from_another_start_or_a_repeated_log_is_not_rated(tmp_path: Path) -> None:
    """A run of TripA16 started at SOC 0.3 (the log: 0.63) ends 34 points below the log,
    which the validation summary averaged as the model's error; so did a run that repeated
    its log. Their end SOC deviation is None, and the report's difference a dash."""
    from evsim.inputs.scenario import load_scenario
    from evsim.output.figures import validation_rows
    from evsim.pipeline import run_scenario

    p = tmp_path / "a16.toml"
    p.write_text(
        '[scenario]\nname = "a16"\n[vehicle]\npreset = "bmw_i3_60ah"\n'
        '[[runs]]\nid = "log"\ncycle = "tum_i3/TripA16"\nrepeat = false\n'
        '[[runs]]\nid = "set"\ncycle = "tum_i3/TripA16"\nrepeat = false\ninitial_soc = 0.3\n'
        '[[runs]]\nid = "same"\ncycle = "tum_i3/TripA16"\nrepeat = false\ninitial_soc = 0.63\n'
        '[[runs]]\nid = "rep"\ncycle = "tum_i3/TripA16"\nstop = { laps = 2 }\n'
    )
    sr = run_scenario(load_scenario(p))
    dev = {o.id: o.summary()["deviation_pct"]["soc_end"] for o in sr.runs}
    assert dev["log"] is not None
    assert dev["set"] is None  # 0.3 is not the log's start
    assert dev["same"] is not None  # within half a point of it
    assert dev["rep"] is None
    diffs = {r.run: r.soc_end_diff_pts for r in validation_rows(sr)}
    assert diffs["set"] is None
    assert diffs["rep"] is None
    assert diffs["log"] is not None


def test_trip_b02_step_is_removed() -> None:
    # TripB02 jumps 27.55 m within 5 m of driving at t = 199 s (a GPS level step)
    cyc = load_bundled("tum_i3/TripB02")
    assert cyc.measured is not None
    assert cyc.measured.elevation is not None
    assert cyc.measured.elevation.steps == (199,)
    assert cyc.grade_pct is not None
    assert np.abs(cyc.grade_pct).max() < 5.0


# --------------------------------------------------------------------------- GPS elevation filter


def _road(
    noise_m: float = 0.0, step_m: float = 0.0, seed: int = 13
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 3 km road at 1 Hz, 10 m/s: flat 1 km, 4 % climb over 1 km (40 m), flat 1 km.

    A 60 s stop at 500 m (where the GPS wanders and, with ``step_m``, jumps),
    GPS noise of ``noise_m`` (normal, seeded). Returns t, v, h, s.
    """
    v = np.full(301, 10.0)
    v[50:110] = 0.0  # stands still from t = 50 s to 109 s, at s = 495 m
    v = np.concatenate((v, np.full(60, 10.0)))
    t = np.arange(v.size, dtype=float)
    ds = 0.5 * (v[1:] + v[:-1])
    s = np.concatenate(([0.0], np.cumsum(ds)))
    h = 500.0 + np.interp(s, [0.0, 1000.0, 2000.0, 3000.0], [0.0, 0.0, 40.0, 40.0])
    rng = np.random.default_rng(seed)
    h = h + noise_m * rng.standard_normal(h.size)
    if step_m:
        h[80:] += step_m  # the receiver jumps while the car stands still
    return t, v, h, s


def test_filter_takes_its_longest_log_in_chunks_without_changing_a_bit() -> None:
    """8,991 km at 5 m: 1,798,201 points, within the limit; the running filters
    reduce their windows in chunks, and each window's value is that of one reduction."""
    from numpy.lib.stride_tricks import sliding_window_view

    from evsim.inputs import trips

    t = np.arange(0.0, 9.0 * 3600 * 1.11 + 1, 3600 * 1.11)  # 9 steps of 999 km
    v = np.full(t.size, 250.0)  # m/s
    h = 100.0 + 20.0 * np.sin(np.arange(t.size))
    out = grade_from_gps_elevation(t, v, h)
    assert np.isfinite(out.grade_pct).all()
    x = np.random.default_rng(1).normal(size=3 * trips._RUNNING_CHUNK + 17)
    for k, f in ((21, np.median), (41, np.mean)):
        padded = np.pad(x, k // 2, mode="reflect", reflect_type="odd")
        whole = f(sliding_window_view(padded, k), axis=1)
        assert np.array_equal(trips._running(x, k, f), whole)


def test_filter_keeps_a_linear_profile_exactly() -> None:
    # a constant 3 % grade without noise: every window and the mirrored ends keep it
    v = np.full(200, 15.0)
    t = np.arange(200, dtype=float)
    s = 15.0 * t
    out = grade_from_gps_elevation(t, v, 100.0 + 0.03 * s)
    np.testing.assert_allclose(out.grade_pct, 3.0, rtol=1e-9)
    assert out.steps == ()
    assert out.clipped == 0


def test_filter_recovers_the_grade_from_noise_and_a_step() -> None:
    t, v, h, s = _road(noise_m=0.5, step_m=12.0)
    out = grade_from_gps_elevation(t, v, h)
    assert out.steps == (79,)  # the increment into sample 80 is the step
    g = out.grade_pct
    climb = (s > 1300.0) & (s < 1700.0)  # > 200 m (the windows' span) from the corners
    flat = ((s > 100.0) & (s < 400.0)) | ((s > 2300.0) & (s < 2900.0))
    # 0.5 m of white noise on samples 10 m apart: the 100 m median (about 10 samples) leaves
    # about 0.2 m, the slope of the 200 m mean then sqrt(2) 0.2 m / 200 m = 0.14 % (one
    # sigma); 0.6 % is four sigma
    np.testing.assert_allclose(g[climb], 4.0, atol=0.6)
    np.testing.assert_allclose(g[flat], 0.0, atol=0.6)
    # the net rise is the road's 40 m (the step is gone; the ends are mirrored about the end
    # samples, so each end keeps its sample's noise: sqrt(2) 0.5 m = 0.7 m one sigma, 2.5 m
    # is 3.5 sigma)
    rise_m = float(np.sum(g[:-1] / 100.0 * np.diff(s)))
    assert rise_m == pytest.approx(40.0, abs=2.5)
    # the raw differences of the same log are not a grade
    raw = 100.0 * np.diff(h)[np.diff(s) > 0] / np.diff(s)[np.diff(s) > 0]
    assert np.abs(raw).max() > 10.0
    assert np.abs(g).max() < 6.0


def test_filter_standstill_wander_gives_no_grade_spike() -> None:
    # the elevation drifts 3 m while the car stands still (ds = 0): one point of the profile
    t, v, h, s = _road()
    h[50:110] += np.linspace(0.0, 3.0, 60)
    h[110:] += 3.0
    out = grade_from_gps_elevation(t, v, h)
    assert out.steps == ()  # 0.05 m per second is not a step
    # the stop's median is the mid-drift 1.5 m, a jump of 1.5 m on each side of one point,
    # spread by the 200 m mean: at most 1.5 m / 200 m = 0.75 % per side, 1.5 % together
    near = s < 900.0  # the flat part around the stop at 495 m
    assert np.abs(out.grade_pct[near]).max() <= 1.5 + 1e-9
    # the raw differences at standstill would be infinite; the net rise keeps the 3 m
    rise_m = float(np.sum(out.grade_pct[:-1] / 100.0 * np.diff(s)))
    assert rise_m == pytest.approx(43.0, abs=0.5)


def test_filter_clips_to_a_road_maximum() -> None:
    # a 30 % ramp of 300 m (3 m per 10 m sample: below the step test's 2 m + 30 % of 10 m)
    v = np.full(120, 10.0)
    t = np.arange(120, dtype=float)
    s = 10.0 * t
    h = np.interp(s, [0.0, 400.0, 700.0, 1190.0], [0.0, 0.0, 90.0, 90.0])
    out = grade_from_gps_elevation(t, v, h)
    assert out.steps == ()
    assert out.clipped > 0
    assert np.abs(out.grade_pct).max() == MAX_ROAD_GRADE_PCT


def test_filter_keeps_the_net_rise_of_a_noisy_phone_log() -> None:
    """3 m of white noise at 1 Hz is not a train of level steps (a probe's phone log).

    32 km at 10 m/s climbing 320 m: the two-sample step test alone passed the noise on one
    interval in nine, and each removal shifted the rest of the log (net rise read as
    264 m). Only steps whose medians persist are removed now; a real 25 m fix jump still is.
    """
    rng = np.random.default_rng(20261217)
    t = np.arange(3201, dtype=float)
    v = np.full(t.size, 10.0)
    s = 10.0 * t
    road = 0.01 * s
    h = road + rng.normal(0.0, 3.0, t.size)
    out = grade_from_gps_elevation(t, v, h)
    rise_m = float(np.sum(out.grade_pct[:-1] / 100.0 * np.diff(s)))
    # the ends keep their samples' noise (mirrored ends): sqrt(2) 3 m one sigma; 10 m is 3.3
    assert rise_m == pytest.approx(320.0, abs=10.0)
    assert out.steps == ()  # 4 sigma of the local scatter: noise is never a step
    jumped = h + np.where(t > 1600.0, 25.0, 0.0)  # the receiver's fix jumps 25 m, for good
    out = grade_from_gps_elevation(t, v, jumped)
    assert 1600 in out.steps
    rise_m = float(np.sum(out.grade_pct[:-1] / 100.0 * np.diff(s)))
    assert rise_m == pytest.approx(320.0, abs=10.0)


def test_filter_without_motion_or_elevation_is_flat() -> None:
    t = np.arange(5, dtype=float)
    out = grade_from_gps_elevation(t, np.zeros(5), np.array([1.0, 2.0, 3.0, 2.0, 1.0]))
    np.testing.assert_array_equal(out.grade_pct, np.zeros(5))
    out = grade_from_gps_elevation(t, np.full(5, 5.0), np.full(5, math.nan))
    np.testing.assert_array_equal(out.grade_pct, np.zeros(5))


# --------------------------------------------------------------------------- gaps


def test_gaps_longer_than_the_limit() -> None:
    assert MAX_GAP_S == 5.0
    t = np.array([0.0, 1.0, 6.0, 7.0, 19.0, 20.0])  # 5 s is within the limit, 12 s is not
    assert find_gaps(t) == (Gap(7.0, 12.0),)
    assert find_gaps(t, limit_s=4.0) == (Gap(1.0, 5.0), Gap(7.0, 12.0))


# --------------------------------------------------------------------------- measured totals by hand


def test_measured_totals_by_hand(tmp_path: Path) -> None:
    text = HEADER + (
        "0,0,500,400,10,4100,,20,5\n"
        "1,36,500,400,20,7000,80,20,5\n"
        "2,36,500,380,-5,-1000,79.5,20,5\n"
        "3,0,500,390,0,5,79,20,5\n"
    )
    log = read_cycle_csv(_write(tmp_path, text)).measured
    assert log is not None
    tot = measured_totals(log)
    # U I = 4000, 8000, -1900, 0 W; trapezoid: 6000 + 3050 - 950 = 8100 J = 2.25 Wh
    assert tot["energy_wh"] == pytest.approx(2.25, rel=1e-12)
    # mean power held over each second: 4100 + 7000 - 1000 = 10100 J
    assert tot["energy_mean_power_wh"] == pytest.approx(10100.0 / 3600.0, rel=1e-12)
    # I: 15 + 7.5 - 2.5 = 20 A s
    assert tot["charge_ah"] == pytest.approx(20.0 / 3600.0, rel=1e-12)
    # first valid SOC sample (the first cell is empty), the last sample
    assert tot["soc_start"] == pytest.approx(0.80, rel=1e-12)
    assert tot["soc_end"] == pytest.approx(0.79, rel=1e-12)
    # v = 0, 10, 10, 0 m/s: 5 + 10 + 5 = 20 m
    assert tot["distance_km"] == pytest.approx(0.020, rel=1e-12)
    # over [0, 1.5 s]: U I at 1.5 s is (8000 - 1900) / 2 = 3050 W: 6000 + (8000 + 3050) / 4 J
    part = measured_totals(log, 1.5)
    assert part["energy_wh"] == pytest.approx((6000.0 + 11050.0 / 4.0) / 3600.0, rel=1e-12)
    assert part["energy_mean_power_wh"] == pytest.approx((4100.0 + 3500.0) / 3600.0, rel=1e-12)
    assert part["soc_end"] == pytest.approx(0.7975, rel=1e-12)
    assert part["duration_s"] == 1.5


def test_missing_current_is_bridged(tmp_path: Path) -> None:
    text = HEADER + (
        "0,0,500,400,10,0,80,20,5\n1,36,500,400,,0,80,20,5\n2,36,500,400,30,0,80,20,5\n"
    )
    log = read_cycle_csv(_write(tmp_path, text)).measured
    assert log is not None
    # I = 10, (20), 30 A: 15 + 25 = 40 A s, U I = 400 x that
    tot = measured_totals(log)
    assert tot["charge_ah"] == pytest.approx(40.0 / 3600.0, rel=1e-12)
    assert tot["energy_wh"] == pytest.approx(400.0 * 40.0 / 3600.0, rel=1e-12)


def test_totals_without_battery_columns_are_none(tmp_path: Path) -> None:
    log = read_cycle_csv(
        _write(tmp_path, "time_s,speed_kmh,ambient_temperature_c\n0,0,5\n1,3.6,5\n")
    ).measured
    assert log is not None
    tot = measured_totals(log)
    assert tot["energy_wh"] is None
    assert tot["charge_ah"] is None
    assert tot["soc_start"] is None
    assert tot["distance_km"] == pytest.approx(0.0005, rel=1e-12)


# --------------------------------------------------------------------------- scenario runs


def _scenario(tmp_path: Path, cycle: str, extra: str = "", run_extra: str = "") -> Path:
    text = (
        f'[vehicle]\npreset = "e2o"\n{extra}\n'
        f'[[runs]]\nid = "trip"\ncycle = "{cycle}"\nrepeat = false\n{run_extra}\n'
    )
    return _write(tmp_path, text, "trip.toml")


def _run(path: Path) -> dict:
    sc = load_scenario(path)
    vehicles = preflight(sc)
    return run_one(sc, sc.runs[0], vehicles).summary()


def test_a_logged_trip_run_has_measured_simulated_and_deviations(tmp_path: Path) -> None:
    trip = TUM / "trips" / "TripA24.csv"
    out = _run(_scenario(tmp_path, str(trip)))
    meas, sim, dev = out["measured"], out["simulated"], out["deviation_pct"]
    row = _overview()["TripA24"]
    assert meas["energy_wh"] == pytest.approx(float(row["energy_wh_measured"]), rel=0.01)
    # the run ends with its input: the log's whole duration, one pass
    assert out["stop_reason"] == "end of input"
    assert sim["duration_s"] == meas["duration_s"] == 532.0
    # simulated = the run's own figures
    assert sim["energy_wh"] == out["energy_terminal_wh"]
    assert sim["charge_ah"] == pytest.approx(out["charge_drawn_c"] / 3600.0, rel=1e-15)
    assert sim["soc_end"] == out["final_soc"]
    # the initial SOC is the log's first sample
    first_soc = float(trip.read_text().splitlines()[1].split(",")[6]) / 100.0
    assert sim["soc_start"] == meas["soc_start"] == pytest.approx(first_soc, rel=1e-12)
    assert sim["soc_start_from"] == "log"
    for key in ("energy_wh", "charge_ah", "soc_end", "distance_km"):
        assert dev[key] == pytest.approx((sim[key] / meas[key] - 1.0) * 100.0, rel=1e-12)
    # under trace_miss = "ignore" the distance is the log's
    assert dev["distance_km"] == pytest.approx(0.0, abs=1e-9)
    assert meas["missing_samples"]["soc_pct"] == 0
    assert meas["gaps"] == 0


def test_initial_soc_from_the_scenario(tmp_path: Path) -> None:
    trip = str(TUM / "trips" / "TripA24.csv")
    out = _run(_scenario(tmp_path, trip, run_extra="initial_soc = 0.9"))
    assert out["simulated"]["soc_start"] == 0.9
    assert out["simulated"]["soc_start_from"] == "scenario"
    over = _run(_scenario(tmp_path, trip, extra='overrides = { "battery.initial_soc" = 0.7 }'))
    assert over["simulated"]["soc_start"] == 0.7
    assert over["simulated"]["soc_start_from"] == "scenario"
    # the key is in the schema
    run = scenario_spec().json_schema()["properties"]["runs"]["items"]["properties"]
    assert run["initial_soc"]["exclusiveMinimum"] == 0.0
    assert run["initial_soc"]["maximum"] == 1.0


def test_initial_soc_twice_is_an_error(tmp_path: Path) -> None:
    path = _scenario(
        tmp_path,
        "nedc",
        run_extra='initial_soc = 0.9\noverrides = { "battery.initial_soc" = 0.8 }',
    )
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: runs[0].initial_soc: ")
    assert "initial_soc and overrides.battery.initial_soc both set" in msg


def test_a_gap_is_an_event_of_the_run(tmp_path: Path) -> None:
    rows = [f"{t},36,500,400,10,4000,80,20,5" for t in range(11)]
    rows += [f"{t},36,500,400,10,4000,79,20,5" for t in range(22, 30)]  # 12 s without samples
    trip = _write(tmp_path, HEADER + "\n".join(rows) + "\n", "gappy.csv")
    out = _run(_scenario(tmp_path, str(trip)))
    gaps = [e for e in out["events"] if e["kind"] == "data_gap"]
    assert len(gaps) == 1
    assert gaps[0]["time_s"] == 10.0
    assert gaps[0]["duration_s"] == 12.0
    assert gaps[0]["distance_km"] == pytest.approx(0.1, rel=1e-12)  # 10 s at 10 m/s
    assert "12 s" in gaps[0]["message"]
    assert out["measured"]["gaps"] == 1
    times = [e["time_s"] for e in out["events"]]
    assert times == sorted(times)


def test_a_run_without_a_log_has_no_measured_keys(tmp_path: Path) -> None:
    out = _run(_scenario(tmp_path, "nedc"))
    for key in ("measured", "simulated", "deviation_pct"):
        assert key not in out
    assert all(e["kind"] != "data_gap" for e in out["events"])


def test_a_zero_first_soc_cannot_start_a_run(tmp_path: Path) -> None:
    trip = _write(tmp_path, "time_s,speed_kmh,soc_pct\n0,0,0\n1,3.6,0\n", "empty_pack.csv")
    with pytest.raises(InputError) as err:
        preflight(load_scenario(_scenario(tmp_path, str(trip))))
    msg = str(err.value)
    assert "\n" not in msg
    assert "empty_pack.csv" in msg
    assert "column soc_pct" in msg
    assert "initial_soc" in msg


def test_a_relative_path_is_not_taken_for_a_bundled_trip(tmp_path: Path) -> None:
    # "<folder>/<file>" without .csv stays a path unless <folder> is a bundled set
    (tmp_path / "logs").mkdir()
    _write(tmp_path / "logs", "time_s,speed_kmh\n0,0\n1,3.6\n", "mine")
    cyc = resolve_cycle("logs/mine", base_dir=tmp_path)
    assert cyc.source == str(tmp_path / "logs" / "mine")
    with pytest.raises(CycleError, match="no such file"):
        resolve_cycle("../TripA03", base_dir=tmp_path)
