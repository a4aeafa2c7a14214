"""Hostile vehicle files through a real ``evsim validate`` (probe round).

Each case copies the bundled BMW i3 file (the one with every table), breaks it
in one place and asks ``evsim validate`` about it: exit 2 and one line naming
the file, the key, the value and what is valid.
"""

from __future__ import annotations

import os
from pathlib import Path

import evsim_process
import pytest

from evsim.resources import data_dir

I3 = (data_dir("vehicles") / "bmw_i3_60ah.toml").read_text(encoding="utf-8")
OCV = (
    "ocv_v = [328.95, 348.15, 355.83, 359.67, 365.41, 371.14, 376.87, 382.60, 388.31, 394.01, "
    "403.61]"
)


def _validate(root: Path, old: str, new: str) -> tuple[int, str, str]:
    assert old in I3
    (root / "car.toml").write_text(I3.replace(old, new, 1), encoding="utf-8")
    r = evsim_process.run_evsim(root, "validate", "car.toml", env=dict(os.environ), timeout=60)
    return r.returncode, r.stdout, r.stderr


def _run_car(root: Path, car: str, run: str) -> dict:
    """``car`` as car.toml, one run (``run``: its [[runs]] keys) through ``evsim``, its
    results.json run (the run must succeed)."""
    import json

    (root / "car.toml").write_text(car, encoding="utf-8")
    (root / "s.toml").write_text(
        '[vehicle]\npreset = "car.toml"\n[[runs]]\n' + run, encoding="utf-8"
    )
    args = ("s.toml", "--out", "out", "--no-rrd", "--no-pdf", "--no-html", "-q")
    r = evsim_process.run_evsim(root, *args, env=dict(os.environ), timeout=120)
    assert r.returncode == 0, r.stderr
    (only,) = json.loads((root / "out" / "results.json").read_text(encoding="utf-8"))["runs"]
    return only  # type: ignore[no-any-return]


#: (id, replacement of the i3's OCV list, the message's key, value and expected value)
FALLING_OCV = [
    (
        "reversed",
        "ocv_v = [403.61, 394.01, 388.31, 382.60, 376.87, 371.14, 365.41, 359.67, 355.83, "
        "348.15, 328.95]",
        "battery.ocv_table.ocv_v[1]",
        "394.01",
        "403.61",
    ),
    (
        "one_dip",
        "ocv_v = [328.95, 358.15, 355.83, 359.67, 365.41, 371.14, 376.87, 382.60, 388.31, "
        "394.01, 403.61]",
        "battery.ocv_table.ocv_v[2]",
        "355.83",
        "358.15",
    ),
]


@pytest.mark.parametrize(
    ("ocv", "key", "got", "before"), [c[1:] for c in FALLING_OCV], ids=[c[0] for c in FALLING_OCV]
)
def test_an_ocv_that_falls_as_the_pack_charges_is_an_input_error(
    tmp_path: Path, ocv: str, key: str, got: str, before: str
) -> None:
    """A falling OCV (a table typed in reverse) was accepted and priced as a pack."""
    code, out, err = _validate(tmp_path, OCV, ocv)

    assert code == 2, out + err
    assert out == ""
    assert err == (
        f"evsim: error: car.toml: {key}: the open-circuit voltage falls as the SOC rises; "
        f"got {got}; expected a value >= {before} V (the one before it): an open-circuit "
        "voltage never falls as the pack charges\n"
    )


def test_a_flat_ocv_stretch_is_valid(tmp_path: Path) -> None:
    """Equal neighbours (an LFP plateau) are a valid OCV."""
    flat = (
        "ocv_v = [328.95, 348.15, 355.83, 359.67, 359.67, 359.67, 376.87, 382.60, 388.31, "
        "394.01, 403.61]"
    )
    code, out, err = _validate(tmp_path, OCV, flat)

    assert code == 0, err
    assert out.startswith("car.toml: valid vehicle 'BMW i3 (60 Ah)'")


def test_a_misspelled_sources_path_is_an_input_error(tmp_path: Path) -> None:
    """A [sources] key that names no parameter was accepted and silently dropped from the report."""
    code, out, err = _validate(tmp_path, '"vehicle.mass_kg" = "TUM', '"vehicle.masss_kg" = "TUM')

    assert code == 2, out + err
    assert out == ""
    assert err == (
        "evsim: error: car.toml: sources.vehicle.masss_kg: unknown parameter path "
        "'vehicle.masss_kg' (did you mean \"vehicle.mass_kg\"?); expected a parameter path "
        "of the vehicle file or one of its tables (vehicle.mass_kg, battery.ocv_table, ...)\n"
    )


def test_the_battery_limit_warning_names_the_tables_that_set_the_pack(tmp_path: Path) -> None:
    """A pack whose resistance table is 100x too high: the warning sent the user to
    open_circuit_voltage_v and resistance_ohm, which the tables replace."""

    rows = "[0.6799, 0.3665, 0.2063, 0.1208, 0.0733, 0.0459]"
    big = "[67.99, 36.65, 20.63, 12.08, 7.33, 4.59]"
    run = _run_car(
        tmp_path, I3.replace(rows, big), 'id = "b05"\ncycle = "tum_i3/TripB05"\nrepeat = false\n'
    )
    (line,) = [w for w in run["warnings"] if "than the battery can deliver" in w]
    assert line.endswith(
        "the energy drawn is cut at that limit, so the energy per km and the range are not "
        "those of this drive; check the battery's ocv_table and resistance_table"
    ), line


@pytest.mark.parametrize("capacity", ["1e20", "1e300"])
def test_a_pack_too_large_for_its_soc_to_move_is_costed_not_run(
    tmp_path: Path, capacity: str
) -> None:
    """A 1e20 Ah pack: a lap's SOC change (3e-21) vanished in 0.9 - 3e-21 == 0.9, so the
    cost check found no SOC stop and the run stepped for minutes towards 50 million steps."""
    (tmp_path / "car.toml").write_text(
        I3.replace("capacity_ah = 61.79", f"capacity_ah = {capacity}"), encoding="utf-8"
    )
    (tmp_path / "s.toml").write_text(
        '[vehicle]\npreset = "car.toml"\n[[runs]]\nid = "a"\ncycle = "nedc"\n', encoding="utf-8"
    )
    r = evsim_process.run_evsim(
        tmp_path, "s.toml", "--out", "out", "-q", env=dict(os.environ), timeout=30
    )

    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.splitlines()
    assert line.startswith("evsim: error: ")
    assert "s.toml: runs[0] (a).stop.soc: this run needs about" in line
    assert "the engine's limit is 5e+07 steps a run" in line
    assert not (tmp_path / "out").exists()


def test_a_run_to_an_empty_pack_never_reports_a_negative_soc(tmp_path: Path) -> None:
    """The i3 with a lossless pack (its resistance table all 0) ended at SOC -4.4e-16 in
    results.json and the series: the threshold's round-off, below what a pack can hold."""

    import polars as pl

    rows = "[0.6799, 0.3665, 0.2063, 0.1208, 0.0733, 0.0459]"
    run = _run_car(
        tmp_path, I3.replace(rows, "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"), 'id = "a"\ncycle = "nedc"\n'
    )
    assert run["stop_reason"] == "lowest SOC threshold"
    assert run["final_soc"] == 0.0
    soc = pl.read_parquet(tmp_path / "out" / "timeseries" / "a.parquet")["soc"]
    assert soc.min() == 0.0
    assert soc[-1] == 0.0
