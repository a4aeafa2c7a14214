"""Long inputs: a 24-hour input at 10 Hz (864,000 steps) runs with bounded memory.

Each measurement runs in a fresh child process (this file run as a script), so
its peak resident set size (``resource.getrusage``) is that run's alone. The
child runs the full command (``evsim SCENARIO --out DIR``, Parquet included)
and checks the energy balance and the step count of ``results.json``.

Bounded memory means: without a kept series (``record = false``) the peak does
not grow with the length of the input (the engine evaluates long inputs in
blocks); with one, it grows only by the series itself.

The benchmark prints the numbers::

    python tests/integration/test_long_input.py          # 24 h at 10 Hz, with and without series
"""

from __future__ import annotations

import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

BALANCE = 1e-9  # the engine's energy-balance tolerance, relative to the energy turned over
HZ = 10.0

SCENARIO = """\
[scenario]
name = "long_input"

[vehicle]
preset = "e2o"
overrides = {{ "battery.capacity_ah" = 10000.0 }}  # a pack that lasts the whole day

[[runs]]
id = "day"
constant = {{ speed_kmh = 50.0, duration_s = {duration_s} }}
dt_s = {dt_s}
repeat = false
record = {record}
"""


def child(hours: float, record: bool) -> dict[str, object]:
    """Run the scenario in this process; return time, peak RSS and what results.json says."""
    from evsim import cli

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scenario = folder / "long.toml"
        scenario.write_text(
            SCENARIO.format(duration_s=hours * 3600.0, dt_s=1.0 / HZ, record=str(record).lower()),
            encoding="utf-8",
        )
        rss_before = _peak_rss_mb()
        t0 = time.perf_counter()
        code = cli.main(
            [str(scenario), "--out", str(folder / "out"), "-q", "--no-rrd", "--no-pdf", "--no-html"]
        )
        wall_s = time.perf_counter() - t0
        peak = _peak_rss_mb()
        run = json.loads((folder / "out" / "results.json").read_text("utf-8"))["runs"][0]
        rows = None
        parquet = folder / "out" / "timeseries" / "day.parquet"
        if parquet.exists():
            import pyarrow.parquet as pq

            rows = pq.ParquetFile(parquet).metadata.num_rows
    kinds = run["energy_by_kind_wh"]
    return {
        "hours": hours,
        "record": record,
        "exit": code,
        "steps": run["steps"],
        "duration_s": run["duration_s"],
        "distance_km": run["distance_km"],
        "energy_cell_wh": run["energy_cell_wh"],
        "energy_by_kind_sum_wh": math.fsum(kinds.values()),
        "energy_turnover_wh": math.fsum(abs(v) for v in kinds.values()),
        "parquet_rows": rows,
        "wall_s": wall_s,
        "rss_after_import_mb": rss_before,
        "peak_rss_mb": peak,
    }


def _peak_rss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2**20  # macOS reports bytes


def measure(hours: float, record: bool) -> dict[str, object]:
    """Run :func:`child` in a fresh interpreter."""
    r = subprocess.run(
        [sys.executable, __file__, "--child", str(hours), str(record)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def _check(m: dict[str, object], hours: float) -> None:
    steps = round(hours * 3600.0 * HZ)
    assert m["exit"] == 0
    assert m["steps"] == steps
    assert math.isclose(m["duration_s"], hours * 3600.0, rel_tol=1e-12)
    assert math.isclose(m["distance_km"], 50.0 * hours, rel_tol=1e-9)
    cell, kinds = float(m["energy_cell_wh"]), float(m["energy_by_kind_sum_wh"])
    assert abs(cell - kinds) <= BALANCE * float(m["energy_turnover_wh"])


@pytest.mark.slow
def test_a_24_hour_input_at_10_hz_runs_and_its_energy_balance_closes() -> None:
    m = measure(24.0, record=True)
    _check(m, 24.0)
    assert m["parquet_rows"] == 864_000
    # the series alone is about 370 MB (62 columns x 864,000 steps); the whole command
    # must stay well within twice that
    assert m["peak_rss_mb"] < 1200, m


@pytest.mark.slow
def test_without_a_series_memory_does_not_grow_with_the_input() -> None:
    short = measure(2.4, record=False)
    day = measure(24.0, record=False)
    _check(short, 2.4)
    _check(day, 24.0)
    # ten times the input, the same working memory (blocks of at most 65,536 steps)
    assert day["peak_rss_mb"] - short["peak_rss_mb"] < 64, (short, day)


def main() -> None:
    print(f"{'input':<18}{'series':>8}{'steps':>10}{'time s':>9}{'peak RSS MB':>13}")
    for hours, record in ((24.0, True), (24.0, False), (2.4, False)):
        m = measure(hours, record)
        _check(m, hours)
        print(
            f"{hours:g} h at {HZ:g} Hz{'':<6}{'kept' if record else 'none':>8}{m['steps']:>10}"
            f"{m['wall_s']:>9.2f}{m['peak_rss_mb']:>13.0f}"
        )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        print(json.dumps(child(float(sys.argv[2]), sys.argv[3] == "True")))
    else:
        main()
