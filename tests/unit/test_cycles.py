"""Drive cycles: the bundled library against SOURCES.md, generators, and the strict reader."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

import evsim.inputs.cycles as cycles_module
from evsim.errors import CycleError, InputError
from evsim.inputs.cycles import (
    Cycle,
    bundled_cycle_names,
    constant_speed,
    cycle_table,
    load_bundled,
    read_cycle_csv,
    resample,
    resolve_cycle,
)
from evsim.resources import data_dir

CYCLES_DIR = data_dir("cycles")
KMH = 1.0 / 3.6  # 1 km/h in m/s, exact by definition


def _summary_table() -> dict[str, tuple[float, float, float]]:
    """``{name: (duration_s, distance_km, vmax_kmh)}``, the measured values of SOURCES.md."""
    text = (CYCLES_DIR / "SOURCES.md").read_text(encoding="utf-8")
    section = text.split("## Summary", 1)[1].split("\n## ", 1)[0]
    table = {}
    for line in section.splitlines():
        match = re.match(r"\| `(\w+)\.csv` \|", line)
        if match:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            measured = [float(cells[i].split("/")[0]) for i in (2, 3, 4)]
            table[match.group(1)] = (measured[0], measured[1], measured[2])
    return table


SUMMARY = _summary_table()
NAMES = bundled_cycle_names()


# --------------------------------------------------------------------------- bundled cycles


def test_summary_table_lists_every_bundled_cycle() -> None:
    assert len(NAMES) == 23
    assert set(SUMMARY) == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_bundled_cycle_matches_sources_md(name: str) -> None:
    duration_s, distance_km, vmax_kmh = SUMMARY[name]
    cycle = load_bundled(name)
    # Durations are whole seconds in both the files and the table: exact.
    assert cycle.duration_s == duration_s
    # The table rounds the measured distance to 4 decimals (<= 5e-5 km); allow 1e-4 km.
    assert cycle.distance_m / 1000.0 == pytest.approx(distance_km, abs=1e-4)
    # The table rounds vmax to at most 2 decimals (validate.py prints %.2f): allow 0.005 km/h.
    assert cycle.max_speed_mps / KMH == pytest.approx(vmax_kmh, abs=0.005)


@pytest.mark.parametrize("name", NAMES)
def test_bundled_cycle_invariants(name: str) -> None:
    cycle = load_bundled(name)
    path = CYCLES_DIR / f"{name}.csv"
    assert cycle.name == name
    assert cycle.source == f"bundled:{name}"
    assert cycle.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    first_line = path.read_text(encoding="utf-8").splitlines()[0]
    assert cycle.description == first_line.lstrip("#").strip()
    assert cycle.grade_pct is None
    # 1 Hz from 0, standstill at both ends
    np.testing.assert_array_equal(cycle.time_s, np.arange(cycle.n_samples, dtype=float))
    assert cycle.speed_mps[0] == 0.0
    assert cycle.speed_mps[-1] == 0.0
    assert cycle.mean_speed_mps == pytest.approx(cycle.distance_m / cycle.duration_s, rel=1e-15)
    # distance = integral of speed, written out
    v = cycle.speed_mps
    assert cycle.distance_m == pytest.approx(float(np.sum((v[1:] + v[:-1]) / 2)), rel=1e-12)


def test_nedc_is_four_ece15_and_eudc() -> None:
    ece, eudc, nedc = load_bundled("ece15"), load_bundled("eudc"), load_bundled("nedc")
    np.testing.assert_array_equal(
        nedc.speed_mps, np.concatenate([np.tile(ece.speed_mps[:-1], 4), eudc.speed_mps])
    )
    assert nedc.duration_s == 4 * ece.duration_s + eudc.duration_s
    # Same samples, so the distances add up to rounding (1e-12 relative).
    assert nedc.distance_m == pytest.approx(4 * ece.distance_m + eudc.distance_m, rel=1e-12)


def test_midc_is_four_ece15_and_low_power_eudc() -> None:
    ece, eudc_low, midc = load_bundled("ece15"), load_bundled("eudc_lowpower"), load_bundled("midc")
    np.testing.assert_array_equal(
        midc.speed_mps, np.concatenate([np.tile(ece.speed_mps[:-1], 4), eudc_low.speed_mps])
    )


def test_idc_is_six_idc_single() -> None:
    single, idc = load_bundled("idc_single"), load_bundled("idc")
    np.testing.assert_array_equal(
        idc.speed_mps, np.concatenate([np.tile(single.speed_mps[:-1], 6), single.speed_mps[-1:]])
    )
    assert idc.duration_s == 6 * single.duration_s
    assert idc.distance_m == pytest.approx(6 * single.distance_m, rel=1e-12)


def test_ftp75_is_udds_and_its_first_505_s() -> None:
    udds, ftp75 = load_bundled("udds"), load_bundled("ftp75")
    np.testing.assert_array_equal(
        ftp75.speed_mps, np.concatenate([udds.speed_mps, udds.speed_mps[1:506]])
    )


def test_load_bundled_unknown_name_suggests() -> None:
    with pytest.raises(CycleError) as err:
        load_bundled("nedcc")
    msg = str(err.value)
    assert 'did you mean "nedc"' in msg
    assert "'nedcc'" in msg
    assert "wltc_class3b" in msg  # lists the valid names
    assert isinstance(err.value, InputError)


def test_cycle_table() -> None:
    table = cycle_table()
    assert table.columns == [
        "name",
        "duration_s",
        "distance_km",
        "max_speed_kmh",
        "mean_speed_kmh",
        "idle_pct",
        "description",
    ]
    assert table["name"].to_list() == NAMES
    nedc = table.row(NAMES.index("nedc"), named=True)
    assert nedc["duration_s"] == 1180.0
    assert nedc["distance_km"] == pytest.approx(11.0132, abs=1e-4)
    assert nedc["max_speed_kmh"] == pytest.approx(120.0, abs=1e-9)
    assert nedc["mean_speed_kmh"] == pytest.approx(33.60, abs=0.005)
    # SOURCES.md: standstill 280 s of 1180 s = 23.7 %
    assert nedc["idle_pct"] == pytest.approx(100 * 280 / 1180, abs=1e-9)
    assert nedc["description"].startswith("NEDC")
    assert cycle_table(["ece15"])["name"].to_list() == ["ece15"]


# --------------------------------------------------------------------------- resolve_cycle


def test_resolve_cycle_bundled_and_paths(tmp_path: Path) -> None:
    assert resolve_cycle("nedc").source == "bundled:nedc"
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "trip.csv").write_text("time_s,speed_kmh\n0,0\n10,36\n")
    by_slash = resolve_cycle("sub/trip.csv", base_dir=tmp_path)
    assert by_slash.source == str((tmp_path / "sub" / "trip.csv").absolute())
    assert by_slash.name == "trip"
    by_suffix = resolve_cycle("trip.csv", base_dir=tmp_path / "sub")
    assert by_suffix.distance_m == pytest.approx(50.0, rel=1e-15)
    absolute = resolve_cycle(str(tmp_path / "sub" / "trip.csv"), base_dir=Path("/nowhere"))
    assert absolute.sha256 == by_slash.sha256


def test_resolve_cycle_errors(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match='did you mean "udds"'):
        resolve_cycle("uds")
    with pytest.raises(CycleError, match=r"missing\.csv: no such file"):
        resolve_cycle("missing.csv", base_dir=tmp_path)
    with pytest.raises(CycleError, match="empty cycle name"):
        resolve_cycle("")


# --------------------------------------------------------------------------- constant_speed


def test_constant_speed_by_duration() -> None:
    cycle = constant_speed(50.0, duration_s=3600.0)
    assert cycle.n_samples == 3601
    assert cycle.time_s[0] == 0.0
    assert cycle.time_s[-1] == 3600.0
    np.testing.assert_array_equal(np.diff(cycle.time_s), 1.0)
    # constant from t = 0: no ramps
    np.testing.assert_array_equal(cycle.speed_mps, 50.0 / 3.6)
    assert cycle.distance_m == pytest.approx(50_000.0, rel=1e-9)
    assert cycle.source == "constant:50kmh:3600s"
    assert cycle.sha256 == hashlib.sha256(b"constant:50kmh:3600s").hexdigest()
    assert cycle.grade_pct is None


def test_constant_speed_last_interval_shorter() -> None:
    cycle = constant_speed(36.0, duration_s=10.5, dt_s=2.0)
    np.testing.assert_array_equal(cycle.time_s, [0, 2, 4, 6, 8, 10, 10.5])
    assert cycle.distance_m == pytest.approx(105.0, rel=1e-9)
    assert cycle.source == "constant:36kmh:10.5s:dt2s"


def test_constant_speed_by_distance() -> None:
    cycle = constant_speed(37.0, distance_km=10.0, dt_s=0.1)
    end_s = 10_000.0 / (37.0 / 3.6)
    assert cycle.time_s[-1] == end_s  # last sample exactly at the end time
    assert cycle.distance_m == pytest.approx(10_000.0, rel=1e-9)
    assert np.all(np.diff(cycle.time_s) > 0.0)
    assert np.diff(cycle.time_s).max() == pytest.approx(0.1, rel=1e-9)
    assert cycle.source == "constant:37kmh:10km:dt0.1s"


def test_constant_speed_grid_without_sliver() -> None:
    # 10 * 0.1 s is 1 s only to rounding: no tiny extra interval at the end
    cycle = constant_speed(10.0, duration_s=1.0, dt_s=0.1)
    assert cycle.n_samples == 11
    assert cycle.time_s[-1] == 1.0
    assert np.diff(cycle.time_s).min() == pytest.approx(0.1, rel=1e-9)
    short = constant_speed(10.0, duration_s=0.25)  # shorter than one step
    np.testing.assert_array_equal(short.time_s, [0.0, 0.25])


def test_constant_speed_sources_differ() -> None:
    a = constant_speed(50, duration_s=60)
    assert a.source == constant_speed(50.0, duration_s=60.0).source
    assert a.sha256 != constant_speed(50, duration_s=61).sha256
    assert a.sha256 != constant_speed(50, duration_s=60, dt_s=0.5).sha256


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"speed_kmh": 50.0}, "exactly one of duration_s and distance_km"),
        ({"speed_kmh": 50.0, "duration_s": 10.0, "distance_km": 1.0}, "exactly one"),
        ({"speed_kmh": 0.0, "duration_s": 10.0}, "speed_kmh: got 0.0"),
        ({"speed_kmh": -5.0, "duration_s": 10.0}, "speed_kmh: got -5.0"),
        ({"speed_kmh": float("nan"), "duration_s": 10.0}, "speed_kmh: got nan"),
        ({"speed_kmh": float("inf"), "duration_s": 10.0}, "speed_kmh: got inf"),
        ({"speed_kmh": 50.0, "duration_s": 0.0}, "duration_s: got 0.0"),
        ({"speed_kmh": 50.0, "distance_km": -1.0}, "distance_km: got -1.0"),
        ({"speed_kmh": 50.0, "duration_s": 10.0, "dt_s": 0.0}, "dt_s: got 0.0"),
        ({"speed_kmh": 50.0, "duration_s": 1e9, "dt_s": 1.0}, "too many samples"),
        ({"speed_kmh": True, "duration_s": 10.0}, "speed_kmh: got True"),
    ],
)
def test_constant_speed_rejects(kwargs: dict[str, float], fragment: str) -> None:
    with pytest.raises(CycleError, match=re.escape(fragment)):
        constant_speed(**kwargs)


# --------------------------------------------------------------------------- resample


@pytest.mark.parametrize("dt_s", [0.5, 0.25])
def test_resample_keeps_distance_of_piecewise_linear_trace(dt_s: float) -> None:
    nedc = load_bundled("nedc")
    fine = resample(nedc, dt_s)
    assert fine.n_samples == round(nedc.duration_s / dt_s) + 1
    assert fine.time_s[-1] == nedc.duration_s
    # the new grid contains every old sample: the distance is exact to rounding
    assert fine.distance_m == pytest.approx(nedc.distance_m, rel=1e-12)
    assert fine.max_speed_mps == nedc.max_speed_mps
    np.testing.assert_array_equal(fine.speed_mps[:: round(1 / dt_s)], nedc.speed_mps)
    assert (fine.source, fine.sha256, fine.name) == (nedc.source, nedc.sha256, nedc.name)


def test_resample_non_uniform_trace_and_grade_hold() -> None:
    cycle = Cycle(
        name="hand",
        time_s=np.array([0.0, 2.0, 3.0, 6.0]),
        speed_mps=np.array([0.0, 4.0, 4.0, 1.0]),
        grade_pct=np.array([1.0, 2.0, 3.0, 4.0]),
        source="test",
        sha256="",
    )
    out = resample(cycle, 1.0)
    np.testing.assert_array_equal(out.time_s, [0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(out.speed_mps, [0, 2, 4, 4, 3, 2, 1], rtol=0, atol=1e-15)
    # previous-sample hold: the grade of the original sample at or before each new time
    np.testing.assert_array_equal(out.grade_pct, [1, 1, 2, 3, 3, 3, 4])
    # 4 + 4 + 7.5 m
    assert out.distance_m == pytest.approx(cycle.distance_m, rel=1e-15)
    assert cycle.distance_m == pytest.approx(15.5, rel=1e-15)


def test_resample_last_point_is_end_time() -> None:
    nedc = load_bundled("nedc")
    coarse = resample(nedc, 7.0)
    assert coarse.time_s[-1] == 1180.0
    assert coarse.time_s[-2] == 1176.0
    with pytest.raises(CycleError, match="dt_s: got 0"):
        resample(nedc, 0)


# --------------------------------------------------------------------------- Cycle


def test_cycle_arrays_are_read_only_copies() -> None:
    t = np.array([0.0, 1.0])
    cycle = Cycle("c", t, np.array([0.0, 1.0]), None, "test", "")
    t[1] = 5.0
    assert cycle.time_s[1] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        cycle.speed_mps[0] = 3.0


@pytest.mark.parametrize(
    ("time_s", "speed_mps", "grade_pct", "fragment"),
    [
        ([0.0], [0.0], None, "at least 2 samples"),
        ([0.0, 1.0], [0.0], None, "different shape"),
        ([1.0, 2.0], [0.0, 0.0], None, "time_s[0]: got 1.0"),
        ([0.0, 0.0], [0.0, 0.0], None, "time_s[1]: got 0.0"),
        ([0.0, 1.0], [0.0, -1.0], None, "speed_mps[1]: got -1.0"),
        ([0.0, 1.0], [0.0, np.nan], None, "speed_mps[1]: got nan"),
        ([0.0, 1.0], [0.0, 1.0], [0.0, 101.0], "grade_pct[1]: got 101.0"),
    ],
)
def test_cycle_validates(
    time_s: list[float], speed_mps: list[float], grade_pct: list[float] | None, fragment: str
) -> None:
    grade = None if grade_pct is None else np.array(grade_pct)
    with pytest.raises(CycleError, match=re.escape(fragment)):
        Cycle("c", np.array(time_s), np.array(speed_mps), grade, "src", "")


# --------------------------------------------------------------------------- reader: good files


def _write(tmp_path: Path, content: str | bytes, name: str = "trip.csv") -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_bytes(content.encode("utf-8"))
    return path


def test_read_minimal_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "# my trip\n# second comment\ntime_s,speed_kmh\n0,0\n10,36\n20,0\n")
    cycle = read_cycle_csv(path)
    assert cycle.name == "trip"
    assert cycle.description == "my trip"
    assert cycle.source == str(path.absolute())
    assert cycle.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    np.testing.assert_array_equal(cycle.time_s, [0, 10, 20])
    np.testing.assert_allclose(cycle.speed_mps, [0, 10, 0], rtol=1e-15)
    assert cycle.distance_m == pytest.approx(100.0, rel=1e-15)
    assert cycle.mean_speed_mps == pytest.approx(5.0, rel=1e-15)
    assert read_cycle_csv(str(path), name="other").name == "other"


def test_read_tolerates_bom_crlf_blank_lines_spaces_and_column_order(tmp_path: Path) -> None:
    text = "\ufeff\r\n# c\r\n\r\n grade_pct , speed_mps ,time_s\r\n1, 0 ,0\r\n\r\n,,\r\n-2,5,1.5\r\n  \r\n"
    cycle = read_cycle_csv(_write(tmp_path, text))
    np.testing.assert_array_equal(cycle.time_s, [0.0, 1.5])
    np.testing.assert_array_equal(cycle.speed_mps, [0.0, 5.0])
    assert cycle.grade_pct is not None
    np.testing.assert_array_equal(cycle.grade_pct, [1.0, -2.0])
    assert cycle.description == "c"


def test_fast_and_csv_module_paths_agree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(1)
    # steps of 3 s or more: 130 km/h in 3 s is 12 m/s^2, within the readers' 15 m/s^2 bound
    t = np.cumsum(rng.uniform(3.0, 20.0, 200))
    t[0] = 0.0
    v = rng.uniform(0, 130, 200)
    rows = [f"{float(a)!r},{float(b)!r}" for a, b in zip(t, v, strict=True)]
    plain_path = _write(tmp_path, "time_s,speed_kmh\n" + "\n".join(rows), "a.csv")
    with monkeypatch.context() as patch:  # a plain file must take the fast path
        patch.setattr(cycles_module, "_parse_slow", None)
        plain = read_cycle_csv(plain_path)
    # quotes and a lone CR line end send the file through the csv-module path
    quoted = "time_s,speed_kmh\r" + "\r".join('"' + r.replace(",", '","') + '"' for r in rows)
    slow = read_cycle_csv(_write(tmp_path, quoted, "b.csv"))
    np.testing.assert_array_equal(plain.time_s, t)
    np.testing.assert_array_equal(plain.speed_mps, v / 3.6)
    np.testing.assert_array_equal(slow.time_s, plain.time_s)
    np.testing.assert_array_equal(slow.speed_mps, plain.speed_mps)


def test_elevation_to_grade_hand_computed(tmp_path: Path) -> None:
    # t [s]      0    10    20     30     40
    # v [m/s]    0    10    10      0      0
    # h [m]    100   101   103  103.5  103.5
    # ds [m]      50   100     50      0       (trapezoid per interval)
    # dh [m]       1     2    0.5      0
    # grade [%]    2     2      1      0  (standstill, no climb) ; last sample copies: 0
    text = "time_s,speed_kmh,elevation_m\n0,0,100\n10,36,101\n20,36,103\n30,0,103.5\n40,0,103.5\n"
    cycle = read_cycle_csv(_write(tmp_path, text))
    assert cycle.grade_pct is not None
    np.testing.assert_allclose(cycle.grade_pct, [2.0, 2.0, 1.0, 0.0, 0.0], rtol=1e-12, atol=0)
    # without the standstill the last sample copies the last interval's grade
    short = read_cycle_csv(_write(tmp_path, "\n".join(text.splitlines()[:4]), "short.csv"))
    assert short.grade_pct is not None
    np.testing.assert_allclose(short.grade_pct, [2.0, 2.0, 2.0], rtol=1e-12, atol=0)


# --------------------------------------------------------------------------- reader: bad files


def _message(path: Path, max_bytes: int = 50_000_000) -> str:
    with pytest.raises(CycleError) as err:
        read_cycle_csv(path, max_bytes=max_bytes)
    msg = str(err.value)
    assert "\n" not in msg  # one line
    assert path.name in msg  # names the file
    return msg


H = "time_s,speed_kmh\n"

BAD_FILES = [
    # (id, content, fragments the message must contain: the row/column and the bad value)
    ("no_time_column", "speed_kmh\n0\n1\n", ["row 1 (header)", "missing column 'time_s'"]),
    ("no_speed_column", "time_s,grade_pct\n0,0\n1,0\n", ["row 1 (header)", "no speed column"]),
    (
        "two_speed_columns",
        "time_s,speed_kmh,speed_mps\n0,0,0\n1,1,1\n",
        ["row 1 (header)", "two speed columns", "'time_s,speed_kmh,speed_mps'"],
    ),
    (
        "grade_and_elevation",
        "time_s,speed_kmh,grade_pct,elevation_m\n0,0,0,0\n1,1,0,0\n",
        ["row 1 (header)", "both grade_pct and elevation_m"],
    ),
    (
        "unknown_column",
        "# c\ntime_s,sped_kmh\n0,0\n1,1\n",
        ["row 2 (header)", "'sped_kmh'", "column 2", 'did you mean "speed_kmh"', "elevation_m"],
    ),
    (
        "semicolons",
        "time_s;speed_kmh\n0;0\n1;1\n",
        ["row 1 (header)", "'time_s;speed_kmh'", "(columns must be separated by commas);"],
    ),
    ("trailing_comma_header", "time_s,speed_kmh,\n0,0,\n", ["row 1 (header)", "''", "column 3"]),
    (
        "duplicate_column",
        "time_s,speed_kmh,time_s\n0,0,0\n",
        ["row 1 (header)", "'time_s'", "twice"],
    ),
    ("too_many_fields", H + "0,0\n1,2,3\n", ["row 3", "3 fields", "'1,2,3'", "2 fields"]),
    ("too_few_fields", H + "0,0\n1\n", ["row 3", "got '1'", "2 fields"]),
    ("not_a_number", H + "0,0\n1,abc\n", ["row 3, column speed_kmh", "'abc'", "number"]),
    ("empty_value", H + "0,0\n1,\n", ["row 3, column speed_kmh", "got ''"]),
    ("digit_separator", H + "0,0\n1,1_000\n", ["row 3, column speed_kmh", "'1_000'"]),
    ("nan_speed", H + "0,0\n1,nan\n", ["row 3, column speed_kmh", "'nan'", "finite"]),
    ("nan_mixed_case", H + "0,0\n1,NaN\n", ["row 3, column speed_kmh", "'NaN'", "finite"]),
    ("inf_time", H + "0,0\ninf,1\n", ["row 3, column time_s", "'inf'", "finite"]),
    ("minus_infinity", H + "0,0\n1,-Infinity\n", ["row 3, column speed_kmh", "'-Infinity'"]),
    ("overflow", H + "0,0\n1,1e999\n", ["row 3, column speed_kmh", "'1e999'", "finite"]),
    ("negative_speed", H + "0,0\n1,-1.5\n2,0\n", ["row 3, column speed_kmh", "'-1.5'", ">= 0"]),
    ("time_not_from_zero", H + "1,0\n2,0\n", ["row 2, column time_s", "'1'", "expected 0"]),
    (
        "time_repeats",
        H + "0,0\n1,0\n1,5\n",
        ["row 4, column time_s", "got '1'", "a time > 1 (row 3)"],
    ),
    ("time_goes_back", H + "0,0\n2,0\n1.5,5\n", ["row 4, column time_s", "'1.5'", "row 3"]),
    ("one_row", H + "0,0\n", ["rows", "1 data row", "at least 2"]),
    ("header_only", H, ["rows", "0 data rows", "at least 2"]),
    (
        "grade_too_steep",
        "time_s,speed_kmh,grade_pct\n0,0,0\n1,1,150\n",
        ["row 3, column grade_pct", "'150'", "-100 and 100"],
    ),
    (
        "grade_nan",
        "time_s,speed_kmh,grade_pct\n0,0,0\n1,1,nan\n",
        ["row 3, column grade_pct", "'nan'"],
    ),
    (
        "elevation_change_at_standstill",
        "elevation_m,speed_kmh,time_s\n100,0,0\n101,0,1\n101,10,2\n",
        ["row 2, column elevation_m", "between row 2 and row 3", "stands still", "'100 -> 101 m'"],
    ),
    (
        "elevation_too_steep",
        "time_s,speed_kmh,elevation_m\n0,0,100\n1,3.6,100\n2,3.6,102\n",
        ["row 3, column elevation_m", "between row 3 and row 4", "'200 %'", "-100 and 100"],
    ),
    (
        "comment_after_header",
        H + "0,0\n# note\n1,1\n",
        ["row 3", "comment line after the header", "'# note'"],
    ),
    ("comment_with_commas", H + "0,0\n# a, b\n1,1\n", ["row 3", "comment line", "'# a, b'"]),
    ("unclosed_quote", H + '0,0\n1,"2\n', ["row 3", "malformed CSV"]),
    (
        "rows_count_file_lines",
        "# a\n\n# b\n\n" + H + "0,0\n\n1,-2\n",
        ["row 8, column speed_kmh", "'-2'"],
    ),
    ("crlf_rows", H.replace("\n", "\r\n") + "0,0\r\n1,x\r\n", ["row 3, column speed_kmh", "'x'"]),
    ("lone_cr_rows", "time_s,speed_kmh\r0,0\r1,x\r", ["row 3, column speed_kmh", "'x'"]),
    ("quoted_rows", H + '"0","0"\n"1","-1"\n', ["row 3, column speed_kmh", "'-1'"]),
    ("empty_file", "", ["empty file"]),
    ("only_comments", "# just a comment\n\n   \n", ["no header row"]),
    ("nul_byte", b"time_s,speed_kmh\n0,0\n1,\x001\n", ["row 3", "binary file", "NUL"]),
    ("utf16", "time_s,speed_kmh\n0,0\n".encode("utf-16"), ["binary file", "UTF-8"]),
    ("not_utf8", b"# caf\xe9\ntime_s,speed_kmh\n0,0\n", ["row 1", "not UTF-8", "0xe9"]),
]


@pytest.mark.parametrize(
    ("content", "fragments"), [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_reader_rejects(tmp_path: Path, content: str | bytes, fragments: list[str]) -> None:
    msg = _message(_write(tmp_path, content, "bad_cycle.csv"))
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"


def test_reader_rejects_large_file(tmp_path: Path) -> None:
    path = _write(tmp_path, H + "0,0\n1,1\n")
    msg = _message(path, max_bytes=10)
    assert f"got '{path.stat().st_size} bytes'" in msg
    assert "at most 10 bytes" in msg


def test_reader_rejects_missing_file_and_directory(tmp_path: Path) -> None:
    missing = tmp_path / "nothing_here.csv"
    assert "no such file" in _message(missing)
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    assert "is a directory" in _message(folder)


def test_error_message_format(tmp_path: Path) -> None:
    path = _write(tmp_path, H + "0,0\n1,-3.2\n")
    with pytest.raises(CycleError) as err:
        read_cycle_csv(path)
    assert str(err.value) == (
        f"{path.absolute()}: row 3, column speed_kmh: negative speed; got '-3.2'; "
        "expected a speed >= 0"
    )
    assert err.value.key == "row 3, column speed_kmh"
    assert err.value.value == "-3.2"
