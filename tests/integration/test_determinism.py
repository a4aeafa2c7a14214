"""Identical inputs give identical outputs, bit for bit.

The same scenario is run twice by two ``evsim`` processes (with different hash
seeds, so nothing may depend on set or dict-of-set order) into two folders;
``results.json`` and every Parquet file must be byte-identical, and the two
folders must hold the same files. ``results.json`` carries no wall-clock times
and no temporary paths; the Parquet writer writes no statistics and one row
group, so nothing in the bytes depends on when or where the run happened.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html")

HILLS = """\
# 2 km of hills, as an elevation profile (converted to a grade per sample)
time_s,speed_kmh,elevation_m
0,0,100
20,40,103
60,50,112
100,50,105
140,30,101
160,0,101
"""

# Every feature that has its own code path: follow with trace misses, events at a time,
# a distance and a lap, a graded cycle, payload, a distance stop, a variation.
FEATURES = """\
[scenario]
name = "features"

[vehicle]
preset = "e2o"

[simulation]
trace_miss = "follow"

[stop]
soc = [0.6]

[loads]
payload_kg = 80.0

[[runs]]
id = "us06_follow"
cycle = "us06"

[[runs]]
id = "hills"
cycle = "hills.csv"
stop = { distance_km = 12.0 }

[[runs]]
id = "events"
constant = { speed_kmh = 60.0, duration_s = 900.0 }
trace_miss = "ignore"
events = [
  { at_time_s = 300.0, set = { slope_pct = 3.0 } },
  { at_distance_km = 10.0, set = { payload_kg = 200.0 } },
  { at_lap = 3, set = { auxiliary_w = 1000.0 } },
]

[[variations]]
parameter = "vehicle.mass_kg"
to = 1200.0
runs = ["events"]
"""


def _run_twice(cwd: Path, scenario: Path) -> tuple[Path, Path]:
    outs = []
    for seed, name in (("0", "a"), ("4242", "b")):
        env = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"}
        env["PYTHONHASHSEED"] = seed
        r = subprocess.run(
            [sys.executable, "-m", "evsim", str(scenario), "--out", name, "-q", *NO_EXTRAS],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        outs.append(cwd / name)
    return outs[0], outs[1]


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("which", ["paper_e2o", "features"])
def test_identical_inputs_give_identical_results_json_and_parquet(
    tmp_path: Path, which: str
) -> None:
    if which == "paper_e2o":
        scenario = REPO / "scenarios" / "paper_e2o.toml"
    else:
        (tmp_path / "hills.csv").write_text(HILLS, encoding="utf-8")
        scenario = tmp_path / "features.toml"
        scenario.write_text(FEATURES, encoding="utf-8")
    a, b = _run_twice(tmp_path, scenario)
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    assert "results.json" in fa
    parquet = [name for name in fa if name.endswith(".parquet")]
    assert parquet, "no time series written"
    differ = [name for name in fa if fa[name] != fb[name]]
    assert differ == [], f"not bit-identical: {differ}"
