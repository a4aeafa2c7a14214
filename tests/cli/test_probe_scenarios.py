"""Hostile scenarios through a real ``evsim`` process (probe round).

Each case writes one small scenario on a bundled vehicle and cycle and runs it
as a user would; it asserts the exit status, the one line on stderr or the
numbers and warnings in ``results.json``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import evsim_process
import numpy as np
import pytest

from evsim.resources import data_dir

CAR = (data_dir("vehicles") / "e2o.toml").read_text(encoding="utf-8")
QUICK = ("--no-rrd", "--no-pdf", "--no-html", "-q")


def _run(root: Path, text: str, *args: str) -> tuple[int, str, str]:
    (root / "s.toml").write_text(text, encoding="utf-8")
    r = evsim_process.run_evsim(
        root, "s.toml", "--out", "out", *QUICK, *args, env=dict(os.environ), timeout=180
    )
    return r.returncode, r.stdout, r.stderr


def _results(root: Path) -> dict[str, Any]:
    return json.loads((root / "out" / "results.json").read_text(encoding="utf-8"))


# NEDC once: 1180 s, 11.01 km
NEDC_ONCE_WITH_EVENTS = """
[vehicle]
preset = "e2o"
[[runs]]
id = "once"
cycle = "nedc"
repeat = false
[[runs.events]]
at_time_s = 100
set = { auxiliary_w = 500 }
label = "lights"
[[runs.events]]
at_time_s = 5000
set = { auxiliary_w = 900 }
label = "late"
[[runs.events]]
at_distance_km = 50
set = { payload_kg = 100 }
[[runs.events]]
at_lap = 2
set = { slope_pct = 1 }
label = "second lap"
"""


def test_scheduled_events_the_run_never_reaches_are_a_warning(tmp_path: Path) -> None:
    """An event beyond a one-pass input (or beyond the stop) was silently never applied."""
    code, _, err = _run(tmp_path, NEDC_ONCE_WITH_EVENTS)

    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    assert run["duration_s"] == 1180.0
    fired = [e["message"] for e in run["events"] if e["kind"] == "scheduled"]
    assert fired == ["lights: auxiliary_w = 500"]
    missed = [w for w in run["warnings"] if "never applied" in w]
    assert missed == [
        "3 of 4 scheduled events were never applied: the run ended at 1180 s, 11.01 km "
        "after 1 lap (end of input) before 'late' (at_time_s = 5000), "
        "'scheduled event' (at_distance_km = 50) and 'second lap' (at_lap = 2)"
    ]


def test_thousands_of_events_never_applied_are_one_short_warning(tmp_path: Path) -> None:
    """5,000 events beyond the run were named one by one in one warning line: the PDF took
    14 s to lay it out. Four are named, then how many more."""
    events = "".join(
        f"[[runs.events]]\nat_time_s = {5000 + i}\nset = {{ auxiliary_w = {i} }}\n"
        for i in range(5000)
    )
    text = NEDC_ONCE_WITH_EVENTS.split("[[runs.events]]")[0] + events
    code, _, err = _run(tmp_path, text)
    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    (missed,) = [w for w in run["warnings"] if "never applied" in w]
    assert missed.startswith("5000 of 5000 scheduled events were never applied")
    assert missed.endswith(
        "before 'scheduled event' (at_time_s = 5000), 'scheduled event' (at_time_s = 5001), "
        "'scheduled event' (at_time_s = 5002), 'scheduled event' (at_time_s = 5003) "
        "and 4996 more"
    )


def test_events_the_run_reaches_give_no_warning(tmp_path: Path) -> None:
    text = NEDC_ONCE_WITH_EVENTS.split("[[runs.events]]\nat_time_s = 5000")[0]

    code, _, err = _run(tmp_path, text)

    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    assert [e["kind"] for e in run["events"]].count("scheduled") == 1
    assert not [w for w in run["warnings"] if "scheduled event" in w]


# --------------------------------------------------------------------------- a NUL in a path

#: (id, scenario text with a NUL (TOML's \u0000) in a path, key the message names).
#: Every one of these exited 1 ("internal error: ValueError: embedded null byte").
NUL_PATHS = [
    ("cycle_path", 'preset = "e2o"', 'cycle = "a\\u0000.csv"', "runs[0].cycle"),
    ("bundled_trip", 'preset = "e2o"', 'cycle = "tum_i3/Trip\\u0000A03"', "runs[0].cycle"),
    ("vehicle_preset", 'preset = "e2o\\u0000.toml"', 'cycle = "nedc"', "vehicle.preset"),
    (
        "map_override",
        'preset = "e2o"\noverrides = { "motor.map" = "m\\u0000.csv" }',
        'cycle = "nedc"',
        "vehicle.overrides.motor.map",
    ),
    (
        "run_map_override",
        'preset = "e2o"',
        'cycle = "nedc"\noverrides = { "motor.map" = "m\\u0000.csv" }',
        "motor.map",
    ),
    (
        "outputs_dir",
        'preset = "e2o"\n[outputs]\ndir = "o\\u0000ut"',
        'cycle = "nedc"',
        "outputs.dir",
    ),
]


@pytest.mark.parametrize(
    ("vehicle", "run", "key"), [c[1:] for c in NUL_PATHS], ids=[c[0] for c in NUL_PATHS]
)
def test_a_nul_character_in_a_path_is_an_input_error(
    tmp_path: Path, vehicle: str, run: str, key: str
) -> None:
    text = f'[vehicle]\n{vehicle}\n[[runs]]\nid = "a"\n{run}\n'
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    # no --out: outputs.dir is the scenario's
    r = evsim_process.run_evsim(tmp_path, "s.toml", *QUICK, env=dict(os.environ), timeout=60)

    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.splitlines()
    assert line.startswith("evsim: error: s.toml: "), line
    assert f"{key}: a path cannot hold a NUL character; got '" in line
    assert "\\x00" in line  # escaped, never printed raw
    assert "\x00" not in line
    assert line.endswith("expected a file name or path without NUL characters")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_a_nul_character_in_a_vehicle_files_map_is_an_input_error(tmp_path: Path) -> None:
    (tmp_path / "car.toml").write_text(
        CAR.replace('map = "e2o_asm"', 'map = "e2o\\u0000.csv"'), encoding="utf-8"
    )
    r = evsim_process.run_evsim(tmp_path, "validate", "car.toml", env=dict(os.environ))

    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        "evsim: error: car.toml: motor.map: a path cannot hold a NUL character; "
        "got 'e2o\\x00.csv'; expected a file name or path without NUL characters\n"
    )


# --------------------------------------------------------------------------- names that name files

LONG = "a" * 300

#: (id, scenario text, key). A run id, scenario name or study name names an output
#: file or folder; one longer than a file name may be (255 bytes) ran the whole
#: scenario and then failed writing it ("File name too long ... expected free space").
LONG_NAMES = [
    ("run_id", f'[[runs]]\nid = "{LONG}"\ncycle = "nedc"\nstop = {{ laps = 1 }}\n', "runs[0].id"),
    (
        "scenario_name",
        f'[scenario]\nname = "{LONG}"\n[[runs]]\nid = "a"\ncycle = "nedc"\nstop = {{ laps = 1 }}\n',
        "scenario.name",
    ),
    (
        "study_name",
        '[[runs]]\nid = "a"\ncycle = "nedc"\nstop = { laps = 1 }\n'
        f'[[studies]]\nname = "{LONG}"\nkind = "oat"\nruns = ["a"]\n'
        '[[studies.parameters]]\npath = "vehicle.mass_kg"\nvalues = [1000.0, 1100.0]\n',
        "studies[0].name",
    ),
]


@pytest.mark.parametrize(
    ("text", "key"), [c[1:] for c in LONG_NAMES], ids=[c[0] for c in LONG_NAMES]
)
def test_a_name_longer_than_a_file_name_is_refused_before_the_run(
    tmp_path: Path, text: str, key: str
) -> None:
    code, out, err = _run(tmp_path, text)

    assert code == 2, err
    assert out == ""
    (line,) = err.splitlines()
    assert line.startswith(
        f"evsim: error: s.toml: {key}: 300 characters, 300 bytes of UTF-8; got 'aaaa"
    ), line
    assert line.endswith(
        "...; expected at most 100 bytes of UTF-8, 100 ASCII characters (it names output files)"
    ), line
    assert len(line) < 300
    assert not (tmp_path / "out").exists()


def test_a_name_is_measured_in_the_bytes_of_its_file_name(tmp_path: Path) -> None:
    """90 CJK characters are 270 bytes: more than a file name holds."""
    code, _, err = _run(tmp_path, f'[[runs]]\nid = "{"漢" * 90}"\ncycle = "nedc"\n')

    assert code == 2, err
    assert "runs[0].id: 90 characters, 270 bytes of UTF-8; got '漢漢" in err


def test_a_name_of_100_characters_runs(tmp_path: Path) -> None:
    code, _, err = _run(
        tmp_path, f'[[runs]]\nid = "{"b" * 100}"\ncycle = "nedc"\nstop = {{ laps = 1 }}\n'
    )

    assert code == 0, err
    assert (tmp_path / "out" / "timeseries" / f"{'b' * 100}.parquet").is_file()


# --------------------------------------------------------------------------- dt_s coarser than the input


def test_a_dt_s_that_changes_the_inputs_distance_is_a_warning(tmp_path: Path) -> None:
    """dt_s = 60 on the 1 s NEDC drove another input than the cycle (another distance, its
    accelerations smoothed away: 96 against 116 Wh/km), without a word."""
    from evsim.inputs.cycles import load_bundled, resample

    nedc = load_bundled("nedc")
    coarse = resample(nedc, 60.0)
    change = 100.0 * (coarse.distance_m / nedc.distance_m - 1.0)
    assert change == pytest.approx(-0.444, abs=0.001)

    code, _, err = _run(tmp_path, '[[runs]]\nid = "a"\ncycle = "nedc"\nrepeat = false\ndt_s = 60\n')

    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    assert run["distance_km"] == pytest.approx(coarse.distance_m / 1000.0, rel=1e-9)
    assert [w for w in run["warnings"] if w.startswith("dt_s")] == [
        "dt_s = 60 s resamples the input, 1180 of whose intervals are shorter (its samples "
        "are 1 s apart in the median, 1 s at the least): the resampled speeds "
        f"cover {coarse.distance_m / 1000.0:.3f} km where the input's cover "
        f"{nedc.distance_m / 1000.0:.3f} km ({change:+.2f} %), and the speed changes inside "
        "the new intervals are left out, the accelerations (and their energy) with them; a "
        "dt_s of 1 s or less keeps them"
    ]


def test_a_dt_s_at_the_median_spacing_of_an_uneven_log_is_a_warning(tmp_path: Path) -> None:
    """A log with some intervals under 1 s, resampled at 1 s (a probe: its energy changed by
    2 % without a word, as the median spacing was 1 s)."""
    t = np.cumsum(np.r_[0.0, np.where(np.arange(300) % 3 == 0, 0.4, 1.0)])
    v = 30.0 + 20.0 * np.sin(t / 7.0)
    (tmp_path / "log.csv").write_text(
        "time_s,speed_kmh\n" + "".join(f"{a:.3f},{b:.4f}\n" for a, b in zip(t, v, strict=True))
    )
    code, _, err = _run(
        tmp_path, '[[runs]]\nid = "a"\ncycle = "log.csv"\nrepeat = false\ndt_s = 1.0\n'
    )
    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    (line,) = [w for w in run["warnings"] if w.startswith("dt_s")]
    assert line.startswith(
        "dt_s = 1 s resamples the input, 100 of whose intervals are shorter (its samples are "
        "1 s apart in the median, 0.4 s at the least)"
    )


def test_a_dt_s_finer_than_the_input_gives_no_warning(tmp_path: Path) -> None:
    code, _, err = _run(
        tmp_path, '[[runs]]\nid = "a"\ncycle = "nedc"\nrepeat = false\ndt_s = 0.5\n'
    )

    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    assert not [w for w in run["warnings"] if w.startswith("dt_s")]
    assert run["distance_km"] == pytest.approx(11.0132, abs=1e-4)


# --------------------------------------------------------------------------- a stop at once


@pytest.mark.parametrize(
    ("override", "soc0", "capacity_c"),
    [
        # one ulp above the threshold: the pack reaches it within 1e-12 s
        ('"battery.initial_soc" = 0.20000000000000004', 0.20000000000000004, 200.0 * 3600.0),
        # a 1e-15 Ah pack (3.6e-12 C) is at SOC 0.2 after about 4e-13 s
        ('"battery.capacity_ah" = 1e-15', 1.0, 1e-15 * 3600.0),
    ],
    ids=["soc_one_ulp_above", "pack_of_1e-15_ah"],
)
def test_a_threshold_reached_within_the_engines_resolution_is_reached_at_the_start(
    tmp_path: Path, override: str, soc0: float, capacity_c: float
) -> None:
    """Both exited 1: 'RuntimeError: threshold cut at t = 0.0 s but SOC ... did not reach it'
    (the cut fell inside the engine's 1e-9 s resolution and left no step)."""
    code, _, err = _run(
        tmp_path,
        f'[vehicle]\npreset = "e2o"\noverrides = {{ {override} }}\n[stop]\nsoc = [0.2]\n'
        '[[runs]]\nid = "a"\ncycle = "nedc"\n',
    )

    assert code == 0, err
    (run,) = _results(tmp_path)["runs"]
    assert run["stop_reason"] == "lowest SOC threshold"
    (thr,) = run["thresholds"]
    assert thr["soc"] == 0.2
    assert thr["time_s"] == pytest.approx(0.0, abs=1e-9)
    assert thr["distance_km"] == pytest.approx(0.0, abs=1e-12)
    assert run["range_km"] == {"80": pytest.approx(0.0, abs=1e-12)}
    assert run["final_soc"] == 0.2  # at the threshold, not the untouched initial SOC
    assert run["charge_drawn_c"] == pytest.approx((soc0 - 0.2) * capacity_c, rel=1e-9)
    assert any(e["kind"] == "soc_threshold" for e in run["events"])
