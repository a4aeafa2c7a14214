"""bench/run.py's issue-15 summary: each target read against its bound, nothing invented.

The benchmark's figures are machine-dependent and never asserted here; what is
tested is the bookkeeping that turns them into "met" or "not met".
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def run():
    sys.path.insert(0, str(BENCH))
    try:
        import run as bench_run

        yield bench_run
    finally:
        sys.path.remove(str(BENCH))


def _by_figure(rows):
    return {r[0]: r for r in rows}


def test_every_target_has_a_row_and_missing_figures_are_not_measured(run):
    rows = run.summary_rows({})
    # issue 15: 3 first-run figures, end to end time and memory, batch at 2 sizes,
    # 3 cycles with the state battery, the i3's 20 trips
    assert len(rows) == 3 + 2 + 2 + 3 + 1
    assert all(r[2] == "not measured" and r[3] == "-" for r in rows)


def test_bounds_are_read_on_the_right_side(run):
    f = {
        "first_paper_s": 8.0,  # the bound itself meets "at most 8 s"
        "first_check_s": 3.01,  # just over "at most 3 s"
        "later_start_s": 0.25,
        "e2e_s": 4.1,
        "e2e_rss_mb": 1024.0,  # "under 1 GB": 1024 MB does not meet it
        "batch_cells_ratio_10000": 30.0,
        "batch_cells_ratio_100000": 17.2,
        "state_battery_ratio_nedc": 0.45,
        "state_battery_ratio_udds": 5.0,
        "state_battery_ratio_hwfet": 6.2,
        "i3_trips_s": 0.99,
    }
    met = [r[3] for r in run.summary_rows(f)]
    assert met == ["yes", "NO", "yes", "NO", "NO", "yes", "NO", "NO", "yes", "yes", "yes"]
    rows = _by_figure(run.summary_rows(f))
    first = next(k for k in rows if k.startswith("1 first `evsim paper_e2o`"))
    assert rows[first][1:] == ("<= 8 s", "8.00 s", "yes")


def test_the_end_to_end_row_shows_the_cpu_it_took_beside_the_wall(run):
    """The wall time against a 3 s target reads with the CPU seconds of all the run's
    processes: on two cores no schedule takes less than half of them."""
    rows = _by_figure(run.summary_rows({"e2e_s": 7.5, "e2e_cpu_s": 14.84, "cores": 2}))
    e2e = next(k for k in rows if k.startswith("2 paper scenario end to end"))
    assert rows[e2e][1:] == ("<= 3 s", "7.50 s (CPU 14.8 s over 2 cores)", "NO")
    rows = _by_figure(run.summary_rows({"e2e_s": 2.5}))
    assert rows[e2e][1:] == ("<= 3 s", "2.50 s", "yes")
