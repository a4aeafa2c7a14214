"""Hostile logged trips through a real ``evsim`` process (probe round).

Each case copies the bundled TripA03 (the shortest TUM trip, 671 rows), breaks
it in one place and runs it on the BMW i3 preset with ``repeat = false``, as a
user's own log would be run. A value no logger can have measured (a pack
current of 1e308 A, an ambient of 1000 °C, a GPS elevation of 1e300 m) is an
input error naming the file, the row, the column, the value and the range:
exit 2, one line, nothing written. Before, such values ran: the measured pack
energy overflowed to ``"inf"`` in results.json (a deviation of -100 %), and an
ambient of -250 °C or 1000 °C was priced through the air density and the
rolling resistance's temperature law (an energy of 3x or 0.5x the log's).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import evsim_process
import pytest

from evsim.resources import data_dir

TRIP = data_dir("cycles") / "measured" / "tum_i3" / "trips" / "TripA03.csv"
QUICK = ("--no-rrd", "--no-pdf", "--no-html", "-q")


def _scenario(root: Path, csv_name: str) -> Path:
    path = root / "trip.toml"
    path.write_text(
        "[scenario]\n"
        'name = "probe_trip"\n'
        "[vehicle]\n"
        'preset = "bmw_i3_60ah"\n'
        "[simulation]\n"
        'trace_miss = "ignore"\n'
        "[[runs]]\n"
        'id = "trip"\n'
        f'cycle = "{csv_name}"\n'
        "repeat = false\n"
        'loads = { hvac = "measured" }\n',
        encoding="utf-8",
    )
    return path


def _mutated(root: Path, column: str, value: str, rows: range | tuple[int, ...]) -> Path:
    """TripA03 with ``column`` set to ``value`` in the data rows ``rows`` (0-based)."""
    lines = TRIP.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    c = header.index(column)
    out = [lines[0]]
    for k, line in enumerate(lines[1:]):
        cells = line.split(",")
        if k in rows:
            cells[c] = value
        out.append(",".join(cells))
    path = root / "trip.csv"
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def _run(root: Path) -> tuple[int, str, str]:
    r = evsim_process.run_evsim(
        root, "trip.toml", "--out", "out", *QUICK, env=dict(os.environ), timeout=180
    )
    return r.returncode, r.stdout, r.stderr


ALL = range(10**6)

#: (id, column, value, rows, fragments of the message). Data row k is file line k + 2.
IMPOSSIBLE = [
    (
        "current_1e308",
        "battery_current_a",
        "1e308",
        (5,),
        ("row 7, column battery_current_a", "got '1e308'", "between -10000 and 10000 A"),
    ),
    (
        "voltage_1e308",
        "battery_voltage_v",
        "1e308",
        (5,),
        ("row 7, column battery_voltage_v", "got '1e308'", "between 0 and 2000 V"),
    ),
    (
        "mean_power_1e12",
        "battery_power_mean_w",
        "1e12",
        (9,),
        ("row 11, column battery_power_mean_w", "got '1e12'", "between -1e+07 and 1e+07 W"),
    ),
    (
        "ambient_minus_250",
        "ambient_temperature_c",
        "-250",
        ALL,
        ("row 2, column ambient_temperature_c", "got '-250'", "between -60 and 60 °C"),
    ),
    (
        "ambient_1000",
        "ambient_temperature_c",
        "1000",
        (100,),
        ("row 102, column ambient_temperature_c", "got '1000'", "between -60 and 60 °C"),
    ),
    (
        "pack_5000",
        "battery_temperature_c",
        "5000",
        (3,),
        ("row 5, column battery_temperature_c", "got '5000'", "between -60 and 100 °C"),
    ),
    (
        "heater_1e30",
        "heating_power_w",
        "1e30",
        (50,),
        ("row 52, column heating_power_w", "got '1e30'", "between -100000 and 100000 W"),
    ),
    (
        "aircon_minus_1e9",
        "aircon_power_w",
        "-1e9",
        (50,),
        ("row 52, column aircon_power_w", "got '-1e9'", "between -100000 and 100000 W"),
    ),
    (
        "elevation_1e300",
        "elevation_m",
        "1e300",
        (300,),
        ("row 302, column elevation_m", "got '1e300'", "between -500 and 9000 m"),
    ),
    (
        # +-1.7e308 alternating: the step filter's differences overflowed to a NaN
        # grade ("grade_pct[0]: got nan") after a numpy RuntimeWarning on stderr
        "elevation_1.7e308",
        "elevation_m",
        "-1.7e308",
        range(0, 10**6, 2),
        ("row 2, column elevation_m", "got '-1.7e308'", "between -500 and 9000 m"),
    ),
]


@pytest.mark.parametrize(
    ("column", "value", "rows", "fragments"),
    [c[1:] for c in IMPOSSIBLE],
    ids=[c[0] for c in IMPOSSIBLE],
)
def test_an_impossible_measured_value_exits_2_naming_row_column_and_range(
    tmp_path: Path,
    column: str,
    value: str,
    rows: range | tuple[int, ...],
    fragments: tuple[str, ...],
) -> None:
    _mutated(tmp_path, column, value, rows)
    _scenario(tmp_path, "trip.csv")

    code, out, err = _run(tmp_path)

    assert code == 2, f"exit {code}\n{err}"
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("evsim: error: "), lines[0]
    assert f"{tmp_path / 'trip.csv'}: " in lines[0]
    missing = [f for f in fragments if f not in lines[0]]
    assert not missing, f"{missing} not in {lines[0]}"
    assert out == ""
    assert not (tmp_path / "out").exists()


def test_a_small_negative_aircon_power_as_logged_still_runs(tmp_path: Path) -> None:
    """The ranges are wide: TripB* log -170 W of A/C power (read as 0), which must still run."""
    _mutated(tmp_path, "aircon_power_w", "-170", (5,))
    _scenario(tmp_path, "trip.csv")

    code, _, err = _run(tmp_path)

    assert code == 0, err
    res = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))
    (run,) = res["runs"]
    assert run["measured"]["energy_wh"] == pytest.approx(1963.22, abs=0.01)
    assert run["simulated"]["energy_wh"] == pytest.approx(1973.5, rel=0.01)


STUDY_ON_A_TRIP = """
[vehicle]
preset = "bmw_i3_60ah"
[[runs]]
id = "b05"
cycle = "tum_i3/TripB05"
repeat = false
loads = {{ hvac = "{hvac}" }}
[[studies]]
name = "oat"
kind = "oat"
runs = ["b05"]
[[studies.parameters]]
path = "vehicle.mass_kg"
values = [1443.3, 1600.0]
"""


@pytest.mark.parametrize("hvac", ["measured", "model", "none"])
def test_a_studys_base_variant_of_a_trip_is_the_run(tmp_path: Path, hvac: str) -> None:
    """A study of a trip run dropped the log's HVAC power and temperatures: its base
    variant (the run's own values) gave 135.9 Wh/km and SOC 0.631 for the run's
    192.1 Wh/km and 0.592 on the winter trip B05, and every elasticity with it."""
    import polars as pl

    (tmp_path / "trip.toml").write_text(STUDY_ON_A_TRIP.format(hvac=hvac), encoding="utf-8")

    code, _, err = _run(tmp_path)

    assert code == 0, err
    (run,) = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))["runs"]
    table = pl.read_parquet(tmp_path / "out" / "studies" / "oat.parquet")
    base = table.filter(pl.col("role") == "base").row(0, named=True)
    assert base["vehicle.mass_kg"] == 1443.3
    assert base["energy_wh_per_km"] == pytest.approx(run["energy_wh_per_km"], rel=1e-9)
    assert base["final_soc"] == pytest.approx(run["final_soc"], rel=1e-9)
    assert base["distance_km"] == pytest.approx(run["distance_km"], rel=1e-12)
    if hvac == "measured":  # the winter trip's logged heater, about 60 Wh/km of the total
        assert run["energy_wh_per_km"] == pytest.approx(192.13, abs=0.01)


def test_a_log_whose_first_soc_sample_is_late_says_the_run_starts_with_it(tmp_path: Path) -> None:
    """soc_pct empty for the first 300 rows: the run silently started at t = 0 with the
    SOC logged at t = 300 s, 300 s of driving early."""
    _mutated(tmp_path, "soc_pct", "", range(300))
    _scenario(tmp_path, "trip.csv")

    code, _, err = _run(tmp_path)

    assert code == 0, err
    (run,) = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))["runs"]
    assert run["simulated"]["soc_start"] == pytest.approx(0.8, abs=0.05)
    assert run["simulated"]["soc_start_from"] == "log"
    (line,) = [w for w in run["warnings"] if "soc_pct" in w]
    soc = 100.0 * run["simulated"]["soc_start"]
    assert line == (
        f"the log's first soc_pct sample is at t = 300 s ({soc:g} %): the run starts at "
        "t = 0 with it, so its first 300 s are driven from a SOC the log does not give there; "
        "initial_soc sets the SOC at t = 0"
    )


def test_a_log_with_its_soc_from_the_start_gives_no_such_warning(tmp_path: Path) -> None:
    _mutated(tmp_path, "soc_pct", "", (5, 6))
    _scenario(tmp_path, "trip.csv")

    code, _, err = _run(tmp_path)

    assert code == 0, err
    (run,) = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))["runs"]
    assert not [w for w in run["warnings"] if "soc_pct" in w]
