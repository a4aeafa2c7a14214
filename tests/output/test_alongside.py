"""Work in a forked child (evsim.output.alongside): results, errors, kills, and the report's
figures drawn that way being the figures drawn inline, byte for byte."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from evsim.cli import main
from evsim.output.alongside import alongside, can_fork

pytestmark = pytest.mark.skipif(not can_fork(), reason="os.fork: POSIX only")


def test_a_large_result_comes_back_from_the_child():
    big = "x" * (3 * 1024 * 1024)  # far beyond a pipe's buffer: read before the child is reaped
    with alongside(lambda: (os.getpid(), big + "y"), "test") as job:
        pid, text = job.result()
    assert pid != os.getpid()
    assert text == big + "y"
    assert job.waited_s >= 0.0


def test_an_exception_in_the_child_is_raised_as_itself():
    def work() -> None:
        raise ValueError("bad value 42")

    with pytest.raises(ValueError, match="bad value 42"), alongside(work, "test"):
        pass


class _Unpicklable(Exception):
    def __reduce__(self):
        raise TypeError("no")


def test_an_exception_that_cannot_travel_is_told_as_text():
    def work() -> None:
        raise _Unpicklable("lost")

    with (
        pytest.raises(RuntimeError, match=r"^counting: _Unpicklable: lost$"),
        alongside(work, "counting"),
    ):
        pass


def test_a_child_that_dies_is_an_error_naming_the_work():
    def work() -> None:
        os.kill(os.getpid(), signal.SIGKILL)

    with (
        pytest.raises(RuntimeError, match=r"^drawing: its process ended with wait status 9$"),
        alongside(work, "drawing"),
    ):
        pass


def test_leaving_by_an_exception_kills_and_reaps_the_child(tmp_path: Path):
    marker = tmp_path / "pid"

    def work() -> None:
        marker.write_text(str(os.getpid()))
        time.sleep(60)

    def started_then_fail() -> None:
        while not marker.exists() or not marker.read_text():
            time.sleep(0.01)
        raise KeyError("stop")

    t = time.perf_counter()
    with pytest.raises(KeyError), alongside(work, "sleeping"):
        started_then_fail()
    assert time.perf_counter() - t < 30  # not the child's 60 s
    with pytest.raises(ProcessLookupError):  # reaped: no such process any more
        os.kill(int(marker.read_text()), 0)


def test_inline_runs_here_when_asked_for():
    with alongside(os.getpid, "here", inline=True) as job:
        pass
    assert job.result() == os.getpid()


SCENARIO = """\
[scenario]
name = "small"
[vehicle]
preset = "e2o"
[[runs]]
id = "nedc"
cycle = "nedc"
stop = { laps = 1 }
"""


def test_the_report_with_figures_drawn_alongside_is_the_inline_one(tmp_path, monkeypatch):
    sc = tmp_path / "small.toml"
    sc.write_text(SCENARIO, encoding="utf-8")
    monkeypatch.setenv("EVSIM_RECORDING_INLINE", "0")
    assert main([str(sc), "--out", str(tmp_path / "forked"), "--no-rrd", "-q"]) == 0
    monkeypatch.setenv("EVSIM_FIGURES_INLINE", "1")
    assert main([str(sc), "--out", str(tmp_path / "inline"), "--no-rrd", "-q"]) == 0
    for name in ("report.html", "report.pdf"):
        forked = (tmp_path / "forked" / name).read_bytes()
        assert forked == (tmp_path / "inline" / name).read_bytes(), name
    assert forked.startswith(b"%PDF")
    assert b"<svg" in (tmp_path / "forked" / "report.html").read_bytes()
