"""Output folder life cycle and CLI conveniences, end to end through real processes."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import evsim_process
import numpy as np
import pytest

from evsim.inputs.vehicle import load_vehicle
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = """
[scenario]
name = "two"
[stop]
soc = [0.2]
[[runs]]
id = "a"
constant = {{ speed_kmh = 50.0 }}
{extra}
"""


def _evsim(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m evsim ARGS`` in ``cwd``, forked from a warm process (tests/evsim_process.py)."""
    return evsim_process.run_evsim(cwd, *args, env=dict(os.environ), timeout=120)


def test_a_rerun_removes_what_it_no_longer_writes_and_keeps_foreign_files(tmp_path: Path) -> None:
    second = '[[runs]]\nid = "b"\nconstant = { speed_kmh = 30.0 }'
    (tmp_path / "s.toml").write_text(SCENARIO.format(extra=second))
    r = _evsim("s.toml", "--out", "out", "--no-rrd", "--no-pdf", "--no-html", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    assert (out / "timeseries" / "b.parquet").is_file()
    (out / "notes.txt").write_text("mine")  # not evsim's: must survive
    (tmp_path / "s.toml").write_text(SCENARIO.format(extra=""))  # run b removed
    r = _evsim("s.toml", "--out", "out", "--no-rrd", "--no-pdf", "--no-html", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert not (out / "timeseries" / "b.parquet").exists()
    assert (out / "timeseries" / "a.parquet").is_file()
    assert (out / "notes.txt").read_text() == "mine"
    listed = json.loads((out / ".evsim-manifest.json").read_text())
    assert sorted(listed) == ["results.json", "timeseries/a.parquet"]


def test_options_may_come_before_the_scenario_and_a_bundled_scenario_runs_by_name(
    tmp_path: Path,
) -> None:
    (tmp_path / "s.toml").write_text(SCENARIO.format(extra=""))
    r = _evsim("--no-rrd", "-q", "--no-pdf", "--no-html", "s.toml", "--out", "o1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o1" / "results.json").is_file()
    r = _evsim("paper_e2oo", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1
    assert 'did you mean "paper_e2o"' in r.stderr


def test_validate_reads_cycle_and_map_csv_files(tmp_path: Path) -> None:
    r = _evsim("validate", str(ROOT / "cycles" / "nedc.csv"), cwd=tmp_path)
    assert r.returncode == 0
    assert "valid cycle, 1180 s, 11.0132 km" in r.stdout
    r = _evsim("validate", str(ROOT / "evsim" / "data" / "motors" / "e2o_asm.csv"), cwd=tmp_path)
    assert r.returncode == 0
    assert "valid motor map, 101 speeds x 161 torques" in r.stdout
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_kmh\n0,0\n1,nan\n")
    r = _evsim("validate", str(bad), cwd=tmp_path)
    assert r.returncode == 2
    assert "bad.csv" in r.stderr
    assert "nan" in r.stderr
    # a map with its columns in another order is read as a map (a probe: it was read as a
    # cycle and offered cycle columns); a trip log's motor_torque_nm beside time_s stays a cycle
    swapped = tmp_path / "swapped.csv"
    swapped.write_text("torque_nm,speed_rpm,efficiency\n0,0,0.5\n")
    r = _evsim("validate", str(swapped), cwd=tmp_path)
    assert r.returncode == 2
    assert "wrong header; got 'torque_nm,speed_rpm,efficiency'" in r.stderr
    assert "expected speed_rpm,torque_nm,efficiency" in r.stderr
    # an empty CSV is neither: both formats are named (a probe: a map's folder, a cycle's
    # message); a spreadsheet's semicolons, quotes and 'Speed [rpm]' headers in a map
    empty = tmp_path / "empty.csv"
    empty.write_text("# nothing yet\n\n")
    r = _evsim("validate", str(empty), cwd=tmp_path)
    assert r.returncode == 2
    assert "no header row" in r.stderr
    assert "a drive cycle's header" in r.stderr
    assert "or a motor map's (speed_rpm,torque_nm,efficiency)" in r.stderr
    grid = "0,0,0.5\n0,10,0.5\n10,0,0.5\n10,10,0.5\n"
    for header, fragment in (
        ("speed_rpm;torque_nm;efficiency", "row 1: columns separated by semicolons"),
        ("Speed [rpm],Torque [Nm],Efficiency [%]", "wrong header; got 'Speed [rpm],Torque"),
    ):
        bad_map = tmp_path / "m.csv"
        bad_map.write_text(header + "\n" + grid)
        r = _evsim("validate", str(bad_map), cwd=tmp_path)
        assert r.returncode == 2
        assert fragment in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1
    quoted = tmp_path / "q.csv"
    quoted.write_text('"speed_rpm","torque_nm","efficiency"\n' + grid.replace("0.5", '"0.5"'))
    r = _evsim("validate", str(quoted), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "valid motor map, 2 speeds x 2 torques" in r.stdout
    log = tmp_path / "log.csv"
    log.write_text("time_s,speed_kmh,motor_torque_nm\n0,0,0\n1,3.6,10\n")
    r = _evsim("validate", str(log), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "valid cycle, 1 s" in r.stdout


def test_an_empty_pack_ends_a_run_whose_stop_lies_beyond_it() -> None:
    """Distance stop past the battery: the run ends at SOC 0 exactly (closed form: Q_N / I)."""
    veh = load_vehicle("e2o")
    t = np.arange(0.0, 3601.0)
    tr = Trace(t, np.full(t.size, 50 / 3.6), None, "c50")
    r = simulate(
        veh,
        tr,
        RunSettings(params=StepParams(auxiliary_w=350.0), soc_thresholds=(), max_distance_m=500e3),
    )
    assert r.stop_reason == "battery empty (SOC 0)"
    assert r.final_soc == pytest.approx(0.0, abs=1e-12)
    i = float(r.series["battery_current_a"][0])  # constant at constant speed
    assert r.duration_s == pytest.approx(veh.battery.capacity_c / i, rel=1e-9)
    assert r.series["soc"].min() >= -1e-12
