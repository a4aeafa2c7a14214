"""Work in a forked child (evsim.output.alongside): results, errors, kills, and the report's
figures drawn that way being the figures drawn inline, byte for byte."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from evsim.cli import main
from evsim.output.alongside import alongside, can_fork, early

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


def _wait_for(path: Path, limit_s: float = 60.0) -> None:
    """Until the child has written ``path`` (created is not enough: write_text creates the file
    empty, then writes; a child killed in between left '' to read, a flake under load)."""
    t = time.perf_counter()
    while not path.exists() or not path.read_text():
        assert time.perf_counter() - t < limit_s, f"{path} never appeared"
        time.sleep(0.01)


def test_an_early_child_prepares_before_its_input_and_reads_the_arrays_in_place(tmp_path):
    """early(): forked before the input exists, ``prepare`` runs at once (the marker appears
    before ``give``); the input's arrays arrive equal, writable, and writing them changes
    nothing here; shared references stay shared."""
    marker = tmp_path / "prepared"
    a = np.arange(1_000_000, dtype=np.float64)
    strided = np.arange(30.0).reshape(10, 3)[:, 1]  # not contiguous: pickled in the stream
    payload = {"a": a, "again": a, "strided": strided, "text": "é" * 5}

    def work(p: dict) -> tuple:
        p["a"][0] = -1.0  # the child's copy only
        return os.getpid(), float(p["a"].sum()), p["again"] is p["a"], p["strided"].tolist()

    with early(lambda: marker.write_text(str(os.getpid())), work, "test") as job:
        _wait_for(marker)
        job.give(payload)
        pid, total, shared, col = job.result()
    assert pid == int(marker.read_text()) != os.getpid()
    assert total == float(a.sum()) - 1.0
    assert shared is True
    assert col == strided.tolist()
    assert a[0] == 0.0


def test_an_early_childs_failure_to_prepare_is_raised_with_its_result():
    def prepare() -> None:
        raise ImportError("no matplotlib here")

    with pytest.raises(ImportError, match="no matplotlib here"), early(prepare, abs, "x") as job:
        job.give(1)


def test_an_early_child_never_given_its_input_ends_with_the_block(tmp_path):
    marker = tmp_path / "pid"
    t = time.perf_counter()
    with early(lambda: marker.write_text(str(os.getpid())), lambda p: p, "waiting") as job:
        _wait_for(marker)
    assert time.perf_counter() - t < 30
    with pytest.raises(ProcessLookupError):  # ended and reaped
        os.kill(int(marker.read_text()), 0)
    with pytest.raises(RuntimeError, match="before it had its input"):
        job.result()


def test_an_input_that_cannot_be_pickled_is_worked_on_here():
    with early(lambda: None, lambda p: (os.getpid(), p()), "here") as job:
        job.give(lambda: 42)  # a lambda does not pickle
        assert job.result() == (os.getpid(), 42)


def test_leaving_an_early_block_by_an_exception_kills_the_child(tmp_path):
    marker = tmp_path / "pid"

    def work(p: object) -> None:
        time.sleep(60)

    def given_then_fail(job) -> None:
        _wait_for(marker)
        job.give(0)
        raise KeyError("stop")

    t = time.perf_counter()
    with (
        pytest.raises(KeyError),
        early(lambda: marker.write_text(str(os.getpid())), work, "x") as job,
    ):
        given_then_fail(job)
    assert time.perf_counter() - t < 30
    with pytest.raises(ProcessLookupError):
        os.kill(int(marker.read_text()), 0)


def test_an_early_job_inline_prepares_and_works_here_when_asked():
    seen: list[str] = []
    with early(
        lambda: seen.append("prepared"), lambda p: (os.getpid(), p), "here", inline=True
    ) as job:
        job.give("input")
        assert seen == []  # nothing until the result is asked for
        assert job.result() == (os.getpid(), "input")
    assert seen == ["prepared"]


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


def test_an_early_child_that_died_before_its_input_is_an_error_naming_the_work(tmp_path):
    """A child gone before the input is given (killed: the OOM killer, a signal) makes
    give() go on (no BrokenPipeError, which the CLI takes for a closed stdout) and the
    result the error that names the work and the child's end."""
    marker = tmp_path / "pid"

    def killed_then_given(job) -> None:
        _wait_for(marker)
        os.kill(int(marker.read_text()), signal.SIGKILL)
        time.sleep(0.2)
        job.give(-1)

    with (
        pytest.raises(RuntimeError, match=r"^drawing: its process ended with wait status 9$"),
        early(lambda: marker.write_text(str(os.getpid())), abs, "drawing") as job,
    ):
        killed_then_given(job)
