"""The bad-input corpus (``tests/data/bad_inputs``), each case run end to end through the CLI.

Every case is a real ``evsim`` process (``python -m evsim``) started in a copy of
the corpus. Each must exit with status 2, print exactly one line on stderr
(``evsim: error: FILE: KEY: ...; got VALUE; expected WHAT``) that holds the
listed fragments (the file, the key or row, the value and what is valid), no
traceback, nothing on stdout, and leave the folder exactly as it was: no
output folder, no staging folder, no file touched.

The corpus files break a valid base (``scenarios/ok.toml``, ``vehicles/ok.toml``,
``vehicles/ok_map.toml``, ``maps/ok.csv``, ``cycles/ok.csv``) in one place each
and reference each other by relative paths; see ``tests/data/bad_inputs/README.md``.
Huge files are made at run time (sparse, so they cost no disk).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import evsim_process
import pytest

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_inputs"
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html")
HUGE_BYTES = 60 * 1024 * 1024  # 62914560: over every reader's limit (5, 20 and 50 MB)

Setup = Callable[[Path], None]


# --------------------------------------------------------------------------- helpers


def run_evsim(
    cwd: Path, *args: str, unprivileged: bool = False, timeout: float = 60.0
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m evsim ARGS`` in ``cwd``; ``unprivileged`` drops root's file-permission bypass.

    The process is forked from one that has imported evsim already (tests/evsim_process.py):
    the same process for every purpose here, without 1-3 s of imports per case.
    """
    return evsim_process.run_evsim(cwd, *args, unprivileged=unprivileged, timeout=timeout)


def snapshot(root: Path) -> dict[str, tuple[object, ...]]:
    """Every entry under ``root``: kind, size, mode, mtime and (small files) content hash."""
    out: dict[str, tuple[object, ...]] = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        digest = ""
        if stat.S_ISREG(st.st_mode) and st.st_size < 1_000_000:
            digest = hashlib.sha256(p.read_bytes()).hexdigest()
        out[str(p.relative_to(root))] = (
            stat.S_IFMT(st.st_mode),
            st.st_size,
            stat.S_IMODE(st.st_mode),
            st.st_mtime_ns,
            digest,
        )
    return out


def huge(rel: str) -> Setup:
    def make(root: Path) -> None:
        with (root / rel).open("wb") as f:
            f.truncate(HUGE_BYTES)

    return make


def a_file(rel: str) -> Setup:
    def make(root: Path) -> None:
        (root / rel).write_text("not a folder\n", encoding="utf-8")

    return make


def read_only_folder(rel: str, with_previous_outputs: bool = False) -> Setup:
    def make(root: Path) -> None:
        folder = root / rel
        folder.mkdir()
        if with_previous_outputs:  # an earlier run's: its manifest lists them
            (folder / "results.json").write_text('{"previous": true}\n', encoding="utf-8")
            (folder / ".evsim-manifest.json").write_text('["results.json"]\n', encoding="utf-8")
        folder.chmod(0o555)

    return make


def folder_in_the_way(root: Path) -> None:
    """Previous outputs where results.json is, oddly, a folder: the commit cannot replace it."""
    prev = root / "prev"
    (prev / "results.json").mkdir(parents=True)
    (prev / "results.json" / "keep.txt").write_text("mine\n", encoding="utf-8")
    (prev / "timeseries").mkdir()
    (prev / "timeseries" / "base.parquet").write_bytes(b"previous parquet bytes")
    # an earlier evsim run's outputs (its manifest lists them), not files of the user's own
    (prev / ".evsim-manifest.json").write_text(
        '["results.json", "timeseries/base.parquet"]\n', encoding="utf-8"
    )


def symlink_loop(rel: str) -> Setup:
    """``rel`` -> its ``_b`` twin -> ``rel``: a loop no path resolution can end."""

    def make(root: Path) -> None:
        a = root / rel
        b = a.with_name(a.name.replace("_a", "_b"))
        a.symlink_to(b.name)
        b.symlink_to(a.name)

    return make


def fifo(rel: str) -> Setup:
    """A named pipe at ``rel``: reading it would block until a writer comes."""

    def make(root: Path) -> None:
        os.mkfifo(root / rel)

    return make


def written(rel: str, text: str) -> Setup:
    """A file at ``rel`` holding ``text``: one too large to keep in the corpus."""

    def make(root: Path) -> None:
        (root / rel).write_text(text)

    return make


def run(name: str, *fragments: str, setup: Setup | None = None, args: tuple[str, ...] = ()):
    """A case that runs ``scenarios/NAME.toml --out out`` (or the given args)."""
    argv = args or (f"scenarios/{name}.toml", "--out", "out", *NO_EXTRAS)
    return pytest.param(argv, fragments, setup, False, id=name)


def as_user(name: str, *fragments: str, setup: Setup, args: tuple[str, ...]):
    """A case that needs file permissions to hold (root's bypass dropped)."""
    return pytest.param(args, fragments, setup, True, id=name)


OK = ("scenarios/ok.toml",)

# --------------------------------------------------------------------------- the table
# fragments: the file, the key / row / column, the value given, what is valid

CASES = [
    # --- TOML syntax
    run(
        "syntax_unclosed_table",
        "scenarios/syntax_unclosed_table.toml",
        "line 2, column 10",
        "TOML syntax error",
        "got '[scenario'",
        "expected valid TOML",
    ),
    run(
        "syntax_bad_value",
        "scenarios/syntax_bad_value.toml",
        "line 6",
        "got 'distance_km = 1,000'",
        "expected valid TOML",
    ),
    run(
        "syntax_duplicate_key",
        "scenarios/syntax_duplicate_key.toml",
        "line 4",
        "Cannot overwrite a value",
        "got 'name = \"again\"'",
    ),
    run(
        "vehicle_syntax_error",
        "vehicles/syntax_error.toml",
        "line 11",
        "TOML syntax error",
        "got 'size = \"155/70 R13'",
        "expected valid TOML",
    ),
    run("not_utf8", "scenarios/not_utf8.toml", "line 1", "not UTF-8", "0xe9", "saved as UTF-8"),
    # --- unknown and misspelled keys
    run(
        "misspelled_table",
        "scenarios/misspelled_table.toml",
        "simulaton",
        'did you mean "simulation"?',
        "expected one of: scenario, vehicle",
    ),
    run(
        "misspelled_run_key",
        "scenarios/misspelled_run_key.toml",
        "runs[0].cylce",
        'did you mean "cycle"?',
        "expected one of: id, name, cycle",
    ),
    run(
        "misspelled_stop_key",
        "scenarios/misspelled_stop_key.toml",
        "stop.socc",
        'did you mean "soc"?',
        "soc, distance_km, time_s, laps",
    ),
    run(
        "unknown_key",
        "scenarios/unknown_key.toml",
        "colour",
        "unknown key 'colour'",
        "expected one of: scenario",
    ),
    run(
        "vehicle_misspelled_key",
        "vehicles/misspelled_key.toml",
        "vehicle.mass_kgg",
        'did you mean "mass_kg"?',
        "expected one of: mass_kg",
    ),
    run(
        "misspelled_override",
        "scenarios/misspelled_override.toml",
        "vehicle.overrides.vehicle.mas_kg",
        'did you mean "vehicle.mass_kg"?',
        "a vehicle parameter path",
    ),
    run(
        "unknown_bundled_vehicle",
        "scenarios/unknown_bundled_vehicle.toml",
        "vehicle.preset",
        "got 'e20'",
        'did you mean "e2o"?',
        "a path to a .toml file",
    ),
    run(
        "unknown_bundled_cycle",
        "scenarios/unknown_bundled_cycle.toml",
        "runs[0] (base).cycle",
        "got 'nedcc'",
        'did you mean "nedc"?',
        "or a path to a CSV file",
    ),
    run(
        "misspelled_choice",
        "scenarios/misspelled_choice.toml",
        "simulation.trace_miss",
        "got 'folow'",
        'did you mean "follow"?',
        "one of ignore, follow",
    ),
    run(
        "misspelled_variation_parameter",
        "scenarios/misspelled_variation_parameter.toml",
        "variations[0].parameter",
        "got 'vehicle.mass_kgs'",
        'did you mean "vehicle.mass_kg"?',
    ),
    # --- wrong types
    run(
        "vehicle_mass_string",
        "vehicles/mass_string.toml",
        "vehicle.mass_kg",
        "got '1000'",
        "expected a number [kg] > 0",
    ),
    run(
        "soc_not_list",
        "scenarios/soc_not_list.toml",
        "stop.soc",
        "got 0.2",
        "expected a list of numbers >= 0 and <= 1",
    ),
    run(
        "repeat_string",
        "scenarios/repeat_string.toml",
        "runs[0].repeat",
        "got 'yes'",
        "true or false",
    ),
    run(
        "speed_bool",
        "scenarios/speed_bool.toml",
        "runs[0].constant.speed_kmh",
        "got True",
        "a number [km/h] > 0",
    ),
    run(
        "runs_table",
        "scenarios/runs_table.toml",
        "runs: got {'id': 'base', 'cycle': 'nedc'}",
        "an array of tables ([[runs]] sections)",
    ),
    # --- impossible values
    run(
        "vehicle_mass_zero",
        "vehicles/mass_zero.toml",
        "vehicle.mass_kg",
        "got 0.0",
        "a number [kg] > 0",
    ),
    run(
        "vehicle_mass_negative",
        "vehicles/mass_negative.toml",
        "vehicle.mass_kg",
        "got -1000.0",
        "> 0",
    ),
    run(
        "vehicle_gearbox_efficiency_above_1",
        "vehicles/gearbox_efficiency_above_1.toml",
        "drivetrain.gearbox_efficiency",
        "got 1.2",
        "> 0 and <= 1",
    ),
    run(
        "vehicle_gearbox_efficiency_zero",
        "vehicles/gearbox_efficiency_zero.toml",
        "drivetrain.gearbox_efficiency",
        "got 0.0",
        "> 0 and <= 1",
    ),
    run(
        "vehicle_motor_efficiency_above_1",
        "vehicles/motor_efficiency_above_1.toml",
        "motor.constant_efficiency",
        "got 1.5",
        "> 0 and <= 1",
    ),
    run(
        "vehicle_gear_ratio_zero",
        "vehicles/gear_ratio_zero.toml",
        "drivetrain.gear_ratio",
        "got 0.0",
        "a number > 0",
    ),
    run(
        "vehicle_gear_ratio_negative",
        "vehicles/gear_ratio_negative.toml",
        "drivetrain.gear_ratio",
        "got -8.59",
        "a number > 0",
    ),
    run(
        "run_vehicle_override_invalid",
        "scenarios/run_vehicle_override_invalid.toml",
        "runs[0].overrides.drivetrain.gear_ratio",
        "got -3.0",
        "a number > 0",
    ),
    run(
        "vehicle_auxiliary_negative",
        "vehicles/auxiliary_negative.toml",
        "auxiliary.power_w",
        "got -350.0",
        "[W] >= 0",
    ),
    run(
        "loads_auxiliary_negative",
        "scenarios/loads_auxiliary_negative.toml",
        "loads.auxiliary_w",
        "got -100.0",
        "[W] >= 0",
    ),
    run("soc_above_1", "scenarios/soc_above_1.toml", "stop.soc[0]", "got 1.2", ">= 0 and <= 1"),
    run("soc_negative", "scenarios/soc_negative.toml", "stop.soc[1]", "got -0.1", ">= 0 and <= 1"),
    run(
        "soc_unordered",
        "scenarios/soc_unordered.toml",
        "stop.soc",
        "descending",
        "got [0.0, 0.2]",
        "e.g. [0.2, 0.0]",
    ),
    run("stop_missing", "scenarios/stop_missing.toml", "stop.soc", "got []", "at least 1 item"),
    run(
        "slope_out_of_range",
        "scenarios/slope_out_of_range.toml",
        "road.slope_pct",
        "got 150.0",
        ">= -100 and <= 100",
    ),
    run(
        "slope_unclimbable_follow",
        "scenarios/slope_unclimbable_follow.toml",
        "runs[0] (base).road.slope_pct",
        "got 30.0",
        "cannot move on this slope",
        "gradeability",
        "trace_miss = 'ignore'",
    ),
    run(
        "variation_value_invalid",
        "scenarios/variation_value_invalid.toml",
        "variations[0].to",
        "got 0.0",
        "[kg] > 0",
    ),
    run(
        "event_two_triggers",
        "scenarios/event_two_triggers.toml",
        "runs[0].events[0]",
        "exactly one of at_time_s, at_distance_km, at_lap",
    ),
    run(
        "duplicate_run_id",
        "scenarios/duplicate_run_id.toml",
        "runs[1].id",
        "got 'base'",
        "unique ids",
    ),
    run(
        "constant_duration_and_distance",
        "scenarios/constant_duration_and_distance.toml",
        "runs[0].constant",
        "not both",
    ),
    # --- work and memory costed before the run (evsim.runs.cost)
    run(
        "cost_range_tiny_step",
        "scenarios/cost_range_tiny_step.toml",
        "studies[0].parameters[0].range.step",
        "2e+11 values",
        "at most 1000000 values",
    ),
    run(
        "cost_battery_huge_capacity",
        "scenarios/cost_battery_huge_capacity.toml",
        "runs[0] (base).stop.soc",
        # from the lap's charge, Q / Q_N = 1.66e-13 (1 - SOC after the lap rounds it 0.5 % up)
        "about 1.44e+13 steps",
        "the engine's limit is 5e+07 steps",
    ),
    run(
        "cost_stop_time_idle_huge",
        "scenarios/cost_stop_time_idle_huge.toml",
        "runs[0] (base).stop.time_s",
        "about 1.67e+12 steps",
        "got 1000000000000000.0",
        "a nearer stop",
    ),
    run(
        "cost_oat_too_many",
        "scenarios/cost_oat_too_many.toml",
        "studies[0].parameters",
        "2000000 variants per run",
        "at most 1000000",
    ),
    run(
        "cost_grid_over_cap",
        "scenarios/cost_grid_over_cap.toml",
        "studies[0].parameters",
        "10000000 variants per run",
        "at most 1000000",
    ),
    run(
        "cost_grid_over_budget",
        "scenarios/cost_grid_over_budget.toml",
        "studies[0]: this scenario needs about 8.2 GB (the most, 8.19 GB, for 1e+06 variants",
        "the budget is 1 GB",
        "EVSIM_MEMORY_BUDGET_GB",
    ),
    run(
        "study_threshold_unknown",
        "scenarios/study_threshold_unknown.toml",
        "studies[0].threshold",
        "run 'base' reports no range at this label",
        "got '37'",
        "expected one of '80'",
    ),
    run(
        "calibration_target_label_unknown",
        "scenarios/calibration_target_label_unknown.toml",
        "studies[0].targets[0].range_km",
        "run 'base' reports no range at this label",
        "got '90'",
        "expected one of '80'",
    ),
    run(
        "validate_calibration_target_label_unknown",
        "scenarios/calibration_target_label_unknown.toml",
        "studies[0].targets[0].range_km",
        "got '90'",
        args=("validate", "scenarios/calibration_target_label_unknown.toml"),
    ),
    run(
        "reference_label_unknown",
        "scenarios/reference_label_unknown.toml",
        "runs[0] (base).reference.range_km.85",
        "the run reports no range at this label",
        "expected one of '80', '100'",
    ),
    run(
        "study_key_of_another_kind",
        "scenarios/study_key_of_another_kind.toml",
        "studies[0].samples: samples does not apply to an oat study",
        "got 10",
        "expected samples in a study of kind 'random', or no samples",
    ),
    run(
        "study_parameter_key_of_another_kind",
        "scenarios/study_parameter_key_of_another_kind.toml",
        "studies[0].parameters[0].values: values does not apply to a parameter of a random study",
        "expected for kind = 'random': distribution, mean, std, median, sigma, mode, low, high",
    ),
    run(
        "no_runs",
        "scenarios/no_runs.toml",
        "runs: a scenario needs at least one run",
        "a [[runs]] table",
    ),
    run(
        "cost_study_steps",
        "scenarios/cost_study_steps.toml",
        "studies[0]: this study needs about 7.2e+10 engine steps",
        "100009 variants x base: 720000 steps",
        "the limit is 1e+10 steps a study",
        "EVSIM_STUDY_MAX_STEPS",
    ),
    run(
        "dt_too_many_samples",
        "scenarios/dt_too_many_samples.toml",
        "runs[0] (base).dt_s",
        "got 0.001",
        "at most 10000000 samples",
    ),
    # --- hostile-but-fair inputs of issue 16's second round (each one value broken)
    run(
        "constant_duration_negative",
        "scenarios/constant_duration_negative.toml",
        "runs[0].constant.duration_s",
        "got -100.0",
        "expected a number [s] >",
    ),
    run(
        "constant_speed_zero",
        "scenarios/constant_speed_zero.toml",
        "runs[0].constant.speed_kmh",
        "got 0.0",
        "expected a number [km/h] >",
    ),
    run(
        "cost_speed_subnormal_big_pack",
        "scenarios/cost_speed_subnormal_big_pack.toml",
        "runs[0] (base)",
        "stop",
        "about 1.1e+11 steps",
        "the limit is 50000000 steps",
        "expected a nearer stop (laps,",
    ),
    run(
        "cycle_dt_tiny",
        "scenarios/cycle_dt_tiny.toml",
        "runs[0] (base)",
        "input",
        "got 'dt_tiny'",
        "expected samples at least a",
    ),
    run(
        "cycle_dup_header",
        "scenarios/cycle_dup_header.toml",
        "runs[0] (base).cycle",
        "cycles/dup_header.csv",
        "expected each column once",
    ),
    run(
        "cycle_grade_nan",
        "scenarios/cycle_grade_nan.toml",
        "runs[0] (base).cycle",
        "cycles/grade_nan.csv",
        "got 'nan'",
        "expected a finite number (nan",
    ),
    run(
        "cycle_nul_byte",
        "scenarios/cycle_nul_byte.toml",
        "runs[0] (base).cycle",
        "cycles/nul_byte.csv",
        "expected a UTF-8 text CSV",
    ),
    run(
        "cycle_time_huge",
        "scenarios/cycle_time_huge.toml",
        "runs[0] (base).cycle",
        "cycles/time_huge.csv",
        "got '1e15'",
        "expected a step of at",
    ),
    run(
        "dt_nan",
        "scenarios/dt_nan.toml",
        "runs[0].dt_s",
        "got nan",
        "expected a number [s] >=",
    ),
    run(
        "dt_zero",
        "scenarios/dt_zero.toml",
        "runs[0].dt_s",
        "got 0.0",
        "expected a number [s] >=",
    ),
    run(
        "event_set_empty",
        "scenarios/event_set_empty.toml",
        "runs[0].events[0].set",
        "expected slope_pct, payload_kg or auxiliary_w",
    ),
    run(
        "event_time_inf",
        "scenarios/event_time_inf.toml",
        "runs[0].events[0].at_time_s",
        "got inf",
        "expected a number [s] >=",
    ),
    run(
        "event_time_negative",
        "scenarios/event_time_negative.toml",
        "runs[0].events[0].at_time_s",
        "got -5.0",
        "expected a number [s] >=",
    ),
    run(
        "map_extra_column",
        "vehicles/map_extra_column.toml",
        "motor.map",
        "maps/extra_column.csv",
        "got 'speed_rpm,torque_nm,efficiency,note'",
        "expected speed_rpm,torque_nm,efficiency",
    ),
    run(
        "map_header_only",
        "vehicles/map_header_only.toml",
        "motor.map",
        "maps/header_only.csv",
        "expected at least a 2",
    ),
    run(
        "map_inf",
        "vehicles/map_inf.toml",
        "motor.map",
        "maps/inf.csv",
        "got 'inf'",
        "expected a finite number (nan",
    ),
    run(
        "map_one_torque",
        "vehicles/map_one_torque.toml",
        "motor.map",
        "maps/one_torque.csv",
        "expected at least 2 speeds",
    ),
    run(
        "name_nul",
        "scenarios/name_nul.toml",
        "scenario.name",
        "got 'a\\x00b'",
        "expected e.g. paper_e2o",
    ),
    run(
        "override_unknown_path",
        "scenarios/override_unknown_path.toml",
        "runs[0].overrides.vehicle.nope",
        "expected a vehicle parameter path",
    ),
    run(
        "payload_negative_huge",
        "scenarios/payload_negative_huge.toml",
        "loads.payload_kg",
        "got -1e+300",
        "expected a number [kg] >=",
    ),
    run(
        "slope_nan",
        "scenarios/slope_nan.toml",
        "road.slope_pct",
        "got nan",
        "expected a number [%] >=",
    ),
    run(
        "soc_empty",
        "scenarios/soc_empty.toml",
        "stop.soc",
        "got []",
        "expected a list of at",
    ),
    run(
        "stop_distance_inf",
        "scenarios/stop_distance_inf.toml",
        "stop.distance_km",
        "got inf",
        "expected a number [km] >",
    ),
    run(
        "stop_distance_nan",
        "scenarios/stop_distance_nan.toml",
        "stop.distance_km",
        "got nan",
        "expected a number [km] >",
    ),
    run(
        "stop_distance_negative",
        "scenarios/stop_distance_negative.toml",
        "stop.distance_km",
        "got -1.0",
        "expected a number [km] >",
    ),
    run(
        "stop_laps_zero",
        "scenarios/stop_laps_zero.toml",
        "stop.laps",
        "got 0",
        "expected an integer >= 1",
    ),
    run(
        "study_calibration_no_targets",
        "scenarios/study_calibration_no_targets.toml",
        "studies[0].targets",
        "expected references on the runs,",
    ),
    run(
        "study_oat_mass_zero",
        "scenarios/study_oat_mass_zero.toml",
        "studies[0].parameters[0].values",
        "got 0.0",
        "expected a number [kg] >",
    ),
    run(
        "study_path_twice",
        "scenarios/study_path_twice.toml",
        "studies[0].parameters[1].path",
        "got 'vehicle.mass_kg'",
        "expected each path once",
    ),
    run(
        "study_random_bounds_reversed",
        "scenarios/study_random_bounds_reversed.toml",
        "studies[0].parameters[0]",
        "got (1100.0, 900.0)",
        "expected low < high",
    ),
    run(
        "study_random_zero_samples",
        "scenarios/study_random_zero_samples.toml",
        "studies[0].samples",
        "got 0",
        "expected an integer >= 1",
    ),
    run(
        "study_record_out_of_range",
        "scenarios/study_record_out_of_range.toml",
        "studies[0].record",
        "got 99",
        "expected 0 .. 4",
    ),
    run(
        "variation_unknown_run",
        "scenarios/variation_unknown_run.toml",
        "variations[0].runs[0]",
        "got 'nope'",
        "expected one of base",
    ),
    run(
        "vehicle_air_density_negative",
        "vehicles/air_density_negative.toml",
        "environment.air_density_kgpm3",
        "got -1.2",
        "expected a number [kg/m^3] >",
    ),
    run(
        "vehicle_auxiliary_huge",
        "vehicles/auxiliary_huge.toml",
        "auxiliary.power_w",
        "got 1e+300",
        "expected a number [W] >=",
    ),
    run(
        "vehicle_bearing_huge",
        "vehicles/bearing_huge.toml",
        "tyres.bearing_k_b",
        "got 1e+300",
        "expected a number >= 0",
    ),
    run(
        "vehicle_capacity_zero",
        "vehicles/capacity_zero.toml",
        "battery.capacity_ah",
        "got 0.0",
        "expected a number [Ah] >",
    ),
    run(
        "vehicle_drag_negative",
        "vehicles/drag_negative.toml",
        "vehicle.drag_coefficient",
        "got -0.3",
        "expected a number > 0",
    ),
    run(
        "vehicle_gravity_zero",
        "vehicles/gravity_zero.toml",
        "environment.gravity_mps2",
        "got 0.0",
        "expected a number [m/s^2] >",
    ),
    run(
        "vehicle_initial_soc_above_1",
        "vehicles/initial_soc_above_1.toml",
        "battery.initial_soc",
        "got 1.5",
        "expected a number > 0",
    ),
    run(
        "vehicle_mass_bool",
        "vehicles/mass_bool.toml",
        "vehicle.mass_kg",
        "got True",
        "expected a number [kg] >",
    ),
    run(
        "vehicle_mass_inf",
        "vehicles/mass_inf.toml",
        "vehicle.mass_kg",
        "got inf",
        "expected a number [kg] >",
    ),
    run(
        "vehicle_mass_nan",
        "vehicles/mass_nan.toml",
        "vehicle.mass_kg",
        "got nan",
        "expected a number [kg] >",
    ),
    run(
        "vehicle_ocv_one_point",
        "vehicles/ocv_one_point.toml",
        "battery.ocv_table.soc",
        "got [0.5]",
        "expected a list of at",
    ),
    run(
        "vehicle_ocv_unsorted",
        "vehicles/ocv_unsorted.toml",
        "battery.ocv_table.soc[2]",
        "got 0.5",
        "expected a value > 1",
    ),
    run(
        "vehicle_regen_fraction_2",
        "vehicles/regen_fraction_2.toml",
        "regen.fraction",
        "got 2.0",
        "expected a number >= 0",
    ),
    run(
        "vehicle_resistance_negative",
        "vehicles/resistance_negative.toml",
        "battery.resistance_ohm",
        "got -0.008",
        "expected a number [ohm] >=",
    ),
    run(
        "vehicle_rolling_negative",
        "vehicles/rolling_negative.toml",
        "tyres.rolling_f0",
        "got -0.5",
        "expected a number >= 0",
    ),
    run(
        "vehicle_rotating_factor_half",
        "vehicles/rotating_factor_half.toml",
        "vehicle.rotating_mass_factor",
        "got 0.5",
        "expected a number >= 1",
    ),
    run(
        "vehicle_speed_max_inf",
        "vehicles/speed_max_inf.toml",
        "motor.speed_max_rpm",
        "got inf",
        "expected a number [rpm] >",
    ),
    run(
        "vehicle_torque_zero",
        "vehicles/torque_zero.toml",
        "motor.torque_max_nm",
        "got 0.0",
        "expected a number [N m]",
    ),
    run(
        "vehicle_tyre_size_rim_zero",
        "vehicles/tyre_size_rim_zero.toml",
        "tyres.size",
        "got '999/99 R0'",
        "expected e.g. '155/70 R13'",
    ),
    run(
        "vehicle_voltage_zero",
        "vehicles/voltage_zero.toml",
        "battery.open_circuit_voltage_v",
        "got 0.0",
        "expected a number [V] >",
    ),
    run(
        "vehicle_wind_huge",
        "vehicles/wind_huge.toml",
        "environment.wind_mps",
        "got 1000000.0",
        "expected a number [m/s] >=",
    ),
    run(
        "follow_power_tiny",
        "scenarios/follow_power_tiny.toml",
        "runs[0] (base): vehicle",
        "cannot move from rest even on a slope of 0 %",
        "got 'corpus base vehicle'",
        "check mass_kg, frontal_area_m2",
    ),
    # --- missing, empty, binary, huge files
    run("scenario_missing", "missing.toml", "scenario file not found", args=("missing.toml",)),
    run("scenario_is_folder", "scenarios", "is a folder", args=("scenarios", *NO_EXTRAS)),
    run("vehicle_missing", "vehicles/missing.toml", "not found", "an existing TOML file"),
    run("vehicle_empty", "vehicles/empty.toml", "empty", "TOML"),
    run("vehicle_binary", "vehicles/binary.toml", "binary", "a TOML text file"),
    run(
        "vehicle_huge",
        "vehicles/huge.toml",
        f"{HUGE_BYTES} bytes",
        "under 5 MB",
        setup=huge("vehicles/huge.toml"),
    ),
    run("map_missing", "maps/missing.csv", "not found", "an existing CSV file"),
    run("map_empty", "maps/empty.csv", "empty", "speed_rpm,torque_nm,efficiency"),
    run("map_binary", "maps/binary.csv", "binary", "a text CSV"),
    run(
        "map_huge",
        "maps/huge.csv",
        f"{HUGE_BYTES} bytes",
        "under 20000000 bytes",
        setup=huge("maps/huge.csv"),
    ),
    run("cycle_missing", "cycles/missing.csv", "no such file", "an existing CSV file"),
    run("cycle_empty", "cycles/empty.csv", "empty file", "at least 2 data rows"),
    run("cycle_binary", "cycles/binary.csv", "binary file", "a UTF-8 text CSV file"),
    run(
        "cycle_huge",
        "cycles/huge.csv",
        "file too large",
        f"got '{HUGE_BYTES} bytes'",
        "at most 50000000 bytes",
        setup=huge("cycles/huge.csv"),
    ),
    # --- cycle contents
    run(
        "cycle_nan_speed",
        "cycles/nan_speed.csv",
        "row 5, column speed_kmh",
        "got 'nan'",
        "a finite number",
    ),
    run(
        "cycle_inf_time",
        "cycles/inf_time.csv",
        "row 5, column time_s",
        "got 'inf'",
        "a finite number",
    ),
    run(
        "cycle_time_not_increasing",
        "cycles/time_not_increasing.csv",
        "row 6, column time_s",
        "got '12'",
        "a time > 15 (row 5)",
    ),
    run(
        "cycle_time_repeated",
        "cycles/time_repeated.csv",
        "row 5, column time_s",
        "got '5'",
        "a time > 5 (row 4)",
    ),
    run(
        "cycle_negative_speed",
        "cycles/negative_speed.csv",
        "row 5, column speed_kmh",
        "got '-3.5'",
        "a speed >= 0",
    ),
    run(
        "cycle_wrong_header",
        "cycles/wrong_header.csv",
        "row 2 (header)",
        "'speed_mph'",
        'did you mean "speed_mps"?',
        "valid columns: time_s",
    ),
    run(
        "cycle_no_header",
        "cycles/no_header.csv",
        "row 1 (header)",
        "unknown column '0'",
        "a header row with time_s",
    ),
    run(
        "cycle_single_row",
        "cycles/single_row.csv",
        "rows",
        "1 data row",
        "at least 2 data rows",
    ),
    run(
        "cycle_not_a_number",
        "cycles/not_a_number.csv",
        "row 4, column speed_kmh",
        "got 'fast'",
        "a decimal number",
    ),
    run(
        "cycle_ragged_row",
        "cycles/ragged_row.csv",
        "row 4",
        "got '5,20,3'",
        "2 fields, as in the header",
    ),
    run(
        "cycle_time_not_from_zero",
        "cycles/time_not_from_zero.csv",
        "row 3, column time_s",
        "got '1'",
        "expected 0",
    ),
    run(
        "cycle_grade_too_steep",
        "cycles/grade_too_steep.csv",
        "row 4, column grade_pct",
        "got '250'",
        "between -100 and 100 %",
    ),
    run(
        "second_run_bad_cycle",
        "cycles/nan_speed.csv",
        "row 5, column speed_kmh",
        "got 'nan'",
    ),
    # --- malformed maps
    run(
        "map_not_a_grid",
        "maps/not_a_grid.csv",
        "not a rectangular grid",
        "no row for speed_rpm = 3500, torque_nm = 60",
        "every speed with every torque",
    ),
    run(
        "map_nan",
        "maps/nan.csv",
        "row 4, column efficiency",
        "got 'nan'",
        "a finite number",
    ),
    run(
        "map_efficiency_above_1",
        "maps/efficiency_above_1.csv",
        "row 5, column efficiency",
        "got '1.2'",
        "0 <= eta <= 1",
    ),
    run(
        "map_percent",
        "maps/percent.csv",
        "row 2, column efficiency",
        "got '70'",
        "not 92 %",
    ),
    run(
        "map_wrong_header",
        "maps/wrong_header.csv",
        "row 1",
        "got 'rpm,nm,eta'",
        "expected speed_rpm,torque_nm,efficiency",
    ),
    run("map_one_speed", "maps/one_speed.csv", "1 speed(s) x 3 torque(s)", "at least 2 speeds"),
    run(
        "map_duplicate_point",
        "maps/duplicate_point.csv",
        "row 5",
        "duplicate grid point",
        "got (3500.0, 0.0)",
    ),
    run(
        "map_negative_speed",
        "maps/negative_speed.csv",
        "row 2, column speed_rpm",
        "got '-100'",
        ">= 0",
    ),
    run(
        "map_not_a_number",
        "maps/not_a_number.csv",
        "row 3, column efficiency",
        "got 'high'",
        "a decimal number",
    ),
    # --- physics that cannot happen (issue 16, item 4)
    run(
        "cycle_step_too_long",
        "cycles/step_too_long.csv",
        "row 5, column time_s",
        "got '1e300'",
        "a step of at most 3600 s",
    ),
    run(
        "cycle_acceleration_too_high",
        "cycles/acceleration_too_high.csv",
        "row 4, column speed_kmh",
        "an acceleration of 1.38889e+10 m/s^2",
        "got '50'",
        "|acceleration| <= 15 m/s^2",
    ),
    run(
        "cycle_speed_too_high",
        "cycles/speed_too_high.csv",
        "row 4, column speed_kmh",
        "got '54000'",
        "a speed <= 500 km/h",
    ),
    run(
        "map_zero_efficiency",
        "maps/zero_efficiency.csv",
        "row 7, column efficiency",
        "efficiency 0 at speed_rpm = 3500, torque_nm = 30",
        "an efficiency >= 0.001 wherever the motor delivers power",
    ),
    run(
        "vehicle_motor_efficiency_tiny",
        "vehicles/motor_efficiency_tiny.toml",
        "motor.constant_efficiency",
        "losses are not finite",
        "got 1e-320",
        "an efficiency >= 0.001 and <= 1",
    ),
    # --- internal errors that are input errors (issue 16, item 5)
    run(
        "map_regen_not_mirrored",
        "maps/regen_not_mirrored.csv",
        "do not mirror the positive grid (2 speeds x |torques| 0, 20, 40, 60 N m against "
        "2 x 0, 60 N m)",
        "the same speeds and |torques| as the motoring rows (the 0 N m row, if any, serves both)",
    ),
    run(
        "cycle_symlink_loop",
        "cycles/loop_a.csv",
        "runs[0] (base).cycle",
        "a symbolic link loop",
        "an existing CSV file",
        setup=symlink_loop("cycles/loop_a.csv"),
    ),
    run(
        "vehicle_symlink_loop",
        "vehicles/loop_a.toml",
        "vehicle.preset",
        "a symbolic link loop",
        "an existing vehicle TOML file",
        setup=symlink_loop("vehicles/loop_a.toml"),
    ),
    run(
        "map_symlink_loop",
        "vehicles/map_symlink_loop.toml",
        "motor.map",
        "maps/loop_a.csv",
        "a symbolic link loop",
        setup=symlink_loop("maps/loop_a.csv"),
    ),
    run(
        "vehicle_fifo",
        "vehicles/fifo.toml",
        "not a regular file (a pipe or a device)",
        "a TOML vehicle file",
        setup=fifo("vehicles/fifo.toml"),
    ),
    run(
        "map_fifo",
        "maps/fifo.csv",
        "not a regular file (a pipe or a device)",
        "a CSV file",
        setup=fifo("maps/fifo.csv"),
    ),
    run(
        "cycle_fifo",
        "cycles/fifo.csv",
        "not a regular file",
        "a CSV file",
        setup=fifo("cycles/fifo.csv"),
    ),
    run(
        "nested_too_deep",
        "scenarios/nested_too_deep.toml",
        "nested more than 32 deep",
        "a scenario file of evsim's format",
    ),
    run(
        "overrides_nested_too_deep",
        "scenarios/overrides_nested_too_deep.toml",
        "nested more than 32 deep",
    ),
    # a table header of 200,000 parts: tomllib took 88 s over it before the nesting check
    run(
        "dotted_header_too_deep",
        "scenarios/dotted_header_too_deep.toml",
        "line 3",
        "a dotted key of more than 31 parts (tables nested more than 32 deep)",
        "a scenario file of evsim's format",
        setup=written(
            "scenarios/dotted_header_too_deep.toml",
            '[scenario]\nname = "d"\n[' + ".".join(["a"] * 200_000) + "]\nx = 1\n",
        ),
    ),
    run(
        "validate_nested_too_deep",
        "vehicles/nested_too_deep.toml",
        "nested more than 32 deep",
        args=("validate", "vehicles/nested_too_deep.toml"),
    ),
    # --- names and messages (issue 16, item 6)
    run(
        "cycle_arabic_digits",
        "cycles/arabic_digits.csv",
        "row 4, column speed_kmh",
        "got '\u0662\u0660'",
        "a decimal number (ASCII digits)",
    ),
    run(
        "map_fullwidth_digits",
        "maps/fullwidth_digits.csv",
        "row 7, column efficiency",
        "got '\uff10.80'",
        "a decimal number (ASCII digits)",
    ),
    run(
        "map_not_csv",
        "maps/not_csv.txt",
        "row 1",
        "not a motor map CSV header",
        "expected speed_rpm,torque_nm,efficiency",
    ),
    run(
        "cycle_not_csv",
        "cycles/not_csv.txt",
        "row 1 (header)",
        "not a cycle CSV header",
        "a header row with time_s",
    ),
    run(
        "vehicle_not_toml",
        "vehicles/not_toml.txt",
        "line 1, column 5",
        "(not a .toml file)",
        "a TOML file (.toml)",
    ),
    run(
        "variation_repeated",
        "scenarios/variation_repeated.toml",
        "variations[1].to",
        "base@drivetrain.gear_ratio=10.5",
        "the same run as variations[0].to",
    ),
    # --- stops that can never be reached (must end at once, not loop)
    run(
        "stop_unreachable_idle",
        "scenarios/stop_unreachable_idle.toml",
        "runs[0] (base)",
        "stop.soc",
        "never be reached",
        "no net charge",
        "got [0.2, 0.0]",
        "an auxiliary load",
    ),
    run(
        "stop_unreachable_distance_idle",
        "scenarios/stop_unreachable_distance_idle.toml",
        "runs[0] (base)",
        "stop.distance_km",
        "never be reached",
        "10 km (the lap covers no distance)",
        "'distance_km': 10.0",
    ),
    # --- output folders
    run(
        "out_is_file",
        "report.txt",
        "is a file, not a folder",
        "expected a folder",
        setup=a_file("report.txt"),
        args=(*OK, "--out", "report.txt", *NO_EXTRAS),
    ),
    run(
        "out_under_file",
        "report.txt/run1",
        "lies under a file",
        setup=a_file("report.txt"),
        args=(*OK, "--out", "report.txt/run1", *NO_EXTRAS),
    ),
    run(
        "outputs_dir_is_file",
        "scenarios/ok.toml",
        "is a file, not a folder",
        args=("scenarios/outputs_dir_is_file.toml", *NO_EXTRAS),
    ),
    run(
        "out_folder_in_the_way",
        "prev/results.json",
        "a folder is in the way of output file results.json",
        "nothing was written",
        setup=folder_in_the_way,
        # found when the outputs are moved into place, after the run
        args=(*OK, "--out", "prev", *NO_EXTRAS),
    ),
    run(
        "out_empty",
        "argument --out",
        "got an empty path",
        "expected an output folder",
        args=(*OK, "--out", "", *NO_EXTRAS),
    ),
    run(
        "outputs_dir_empty",
        "scenarios/outputs_dir_empty.toml",
        "outputs.dir",
        "got ''",
        "a folder path",
        args=("scenarios/outputs_dir_empty.toml", *NO_EXTRAS),
    ),
    run(
        "name_dotdot",
        "scenarios/name_dotdot.toml",
        "scenario.name",
        "got '..'",
        "reports/<name>",
        args=("scenarios/name_dotdot.toml", *NO_EXTRAS),
    ),
    run("run_id_dots", "runs[0].id", "not start with '.'", "got '..'"),
    run(
        "artefacts_all_turned_off",
        "outputs.artefacts",
        "nothing to write: --no-rrd --no-pdf --no-html turn off every artefact",
        "got ['html']",
    ),
    run(
        "artefacts_empty",
        "scenarios/artefacts_empty.toml",
        "outputs.artefacts",
        "got []",
        "at least 1 item",
    ),
    as_user(
        "out_parent_unwritable",
        "locked",
        "cannot be written (permission denied)",
        "a writable folder",
        setup=read_only_folder("locked"),
        args=(*OK, "--out", "locked/out", *NO_EXTRAS),
    ),
    as_user(
        "out_existing_unwritable",
        "prev",
        "cannot be written (permission denied)",
        setup=read_only_folder("prev", with_previous_outputs=True),
        args=(*OK, "--out", "prev", *NO_EXTRAS),
    ),
    # --- usage and the other commands
    run(
        "unknown_option",
        "unrecognized arguments: --bogus",
        "--help",
        args=(*OK, "--bogus"),
    ),
    run(
        "workers_zero",
        "--workers",
        "got 0",
        "an integer >= 1",
        args=(*OK, "--out", "out", "--workers", "0", *NO_EXTRAS),
    ),
    run(
        "validate_vehicle_with_bad_map",
        "maps/nan.csv",
        "row 4, column efficiency",
        "got 'nan'",
        args=("validate", "vehicles/map_nan.toml"),
    ),
    run(
        "validate_bad_cycle",
        "cycles/negative_speed.csv",
        "row 5, column speed_kmh",
        args=("validate", "scenarios/cycle_negative_speed.toml"),
    ),
    run(
        "check_bad_vehicle",
        "vehicles/mass_zero.toml",
        "vehicle.mass_kg",
        "got 0.0",
        args=("check", "--vehicle", "vehicles/mass_zero.toml"),
    ),
]


# --------------------------------------------------------------------------- tests


@pytest.fixture
def corpus(tmp_path: Path) -> Iterator[Path]:
    """A private copy of the corpus: the working folder of the evsim process."""
    for sub in ("scenarios", "vehicles", "maps", "cycles"):
        shutil.copytree(CORPUS / sub, tmp_path / sub)
    yield tmp_path
    for p in [tmp_path, *tmp_path.rglob("*")]:  # let pytest clean up read-only folders
        if p.is_dir() and not p.is_symlink():
            p.chmod(0o755)


def test_corpus_is_large_enough() -> None:
    assert len(CASES) >= 40


@pytest.mark.parametrize(("args", "fragments", "setup", "unprivileged"), CASES)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    corpus: Path,
    args: tuple[str, ...],
    fragments: tuple[str, ...],
    setup: Setup | None,
    unprivileged: bool,
) -> None:
    if setup is not None:
        setup(corpus)
    if unprivileged:
        _skip_unless_permissions_hold(corpus)
    before = snapshot(corpus)

    r = run_evsim(corpus, *args, unprivileged=unprivileged)

    assert r.returncode == 2, f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    assert "Traceback" not in r.stderr + r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1, f"stderr must be one line, got {len(lines)}:\n{r.stderr}"
    line = lines[0]
    assert line.startswith("evsim: error: "), line
    missing = [f for f in fragments if f not in line]
    assert not missing, f"message lacks {missing}:\n{line}"
    assert r.stdout == ""
    assert snapshot(corpus) == before, "the failed run wrote or changed files"


#: cases that set an environment variable: (scenario, variables, fragments)
ENV_CASES = [
    (
        "env_study_steps_abc",
        {"EVSIM_STUDY_MAX_STEPS": "abc"},
        ("EVSIM_STUDY_MAX_STEPS", "not a positive number of steps", "got 'abc'", "expected e.g."),
    ),
    (
        "env_memory_budget_tiny",
        {"EVSIM_MEMORY_BUDGET_GB": "1e-300"},
        (
            "scenarios/env_memory_budget_tiny.toml",
            "the budget is 1e-300 GB",
            "EVSIM_MEMORY_BUDGET_GB=1e-300",
        ),
    ),
]


@pytest.mark.parametrize(("name", "env", "fragments"), ENV_CASES, ids=[c[0] for c in ENV_CASES])
def test_a_bad_environment_variable_exits_2_with_one_line_and_writes_nothing(
    corpus: Path, name: str, env: dict[str, str], fragments: tuple[str, ...]
) -> None:
    before = snapshot(corpus)
    whole = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"} | env
    r = evsim_process.run_evsim(
        corpus, f"scenarios/{name}.toml", "--out", "out", *NO_EXTRAS, env=whole
    )
    assert r.returncode == 2, f"exit {r.returncode}\n{r.stderr}"
    assert "Traceback" not in r.stderr + r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    missing = [f for f in fragments if f not in lines[0]]
    assert not missing, f"message lacks {missing}:\n{lines[0]}"
    assert snapshot(corpus) == before


@pytest.mark.parametrize("name", ["map_not_csv", "cycle_not_csv", "vehicle_not_toml"])
def test_a_file_not_of_our_formats_is_not_quoted(corpus: Path, name: str) -> None:
    """A scenario may name any file (``/etc/shadow``): its error locates, never echoes, it."""
    r = run_evsim(corpus, f"scenarios/{name}.toml", "--out", "out", *NO_EXTRAS)
    assert r.returncode == 2, r.stderr
    for secret in ("root:", "ZZZsecretZZZ", "$6$", "daemon"):
        assert secret not in r.stderr, r.stderr


def _skip_unless_permissions_hold(root: Path) -> None:
    """Skip where even the unprivileged child could write into a 0o555 folder."""
    probe = root / ".probe"
    probe.mkdir()
    probe.chmod(0o555)
    code = f"import pathlib; pathlib.Path({str(probe / 'x')!r}).write_text('x')"
    try:
        r = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            preexec_fn=evsim_process._drop_dac_override if os.geteuid() == 0 else None,
        )
    except (OSError, subprocess.SubprocessError) as e:
        pytest.skip(f"cannot run a child without permission bypass: {e}")
    finally:
        probe.chmod(0o755)
        shutil.rmtree(probe)
    if r.returncode == 0:
        pytest.skip("this user can write into read-only folders (no way to drop the bypass)")


def test_the_base_files_are_valid(corpus: Path) -> None:
    """The control case: the files every bad case breaks in one place run cleanly."""
    r = run_evsim(corpus, *OK, "--out", "out", "-q", *NO_EXTRAS)
    assert r.returncode == 0, r.stderr
    assert (corpus / "out" / "results.json").is_file()
    for vehicle in ("vehicles/ok.toml", "vehicles/ok_map.toml"):
        assert run_evsim(corpus, "validate", vehicle).returncode == 0


def test_every_corpus_file_is_used_by_a_case() -> None:
    """No orphans: every scenario is run by a case, every other file is named by one."""
    argv = {a for param in CASES for a in param.values[0]}
    ids = {param.id for param in CASES} | {name for name, _, _ in ENV_CASES}
    scenarios = sorted((CORPUS / "scenarios").glob("*.toml"))
    unused = [p.name for p in scenarios if p.stem not in ids and f"scenarios/{p.name}" not in argv]
    assert unused == [], "scenarios no case runs"
    texts = [p.read_text("utf-8", "replace") for p in CORPUS.rglob("*.toml")]
    orphans = [
        f"{p.parent.name}/{p.name}"
        for p in CORPUS.rglob("*")
        if p.is_file()
        and p.parent.name in ("vehicles", "maps", "cycles")
        and f"{p.parent.name}/{p.name}" not in argv
        and not any(f"../{p.parent.name}/{p.name}" in t for t in texts)
    ]
    assert orphans == [], "corpus files no case uses"
