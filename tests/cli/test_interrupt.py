"""Outputs are atomic: an interrupted or failed run leaves the previous outputs as they were.

Real ``evsim`` processes get SIGINT (Ctrl-C) while they simulate and while they
write their outputs; in-process runs get a fault in an output writer halfway.
Each time the earlier outputs must be untouched byte for byte and no staging
folder (``.evsim-staging-*``) or other new file may be left behind.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pty
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from evsim import cli
from evsim.output import artefacts, tables

STAGING = artefacts.STAGING_PREFIX
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html")
INTERRUPTED = "evsim: interrupted; earlier outputs are untouched"

QUICK = """\
[scenario]
name = "quick"

[vehicle]
preset = "e2o"

[stop]
distance_km = 2.0

[[runs]]
id = "q1"
cycle = "nedc"

[[runs]]
id = "q2"
constant = { speed_kmh = 50.0, duration_s = 60.0 }
"""

# Eight 24 h inputs at 10 Hz (864,000 steps each, no series kept): several seconds
# in all, and a progress line on stderr after each, so the test knows it is mid-run.
LONG_RUNS = """\
[scenario]
name = "long"

[vehicle]
preset = "e2o"
overrides = {{ "battery.capacity_ah" = 10000.0 }}
{runs}"""
LONG_RUN = """
[[runs]]
id = "day{i}"
constant = {{ speed_kmh = {v}, duration_s = 86400.0 }}
dt_s = 0.1
repeat = false
record = false
"""

# One 12 h input at 10 Hz with its series kept: writing its Parquet takes a while.
BIG_SERIES = """\
[scenario]
name = "big"

[vehicle]
preset = "e2o"
overrides = { "battery.capacity_ah" = 10000.0 }

[[runs]]
id = "half_day"
constant = { speed_kmh = 40.0, duration_s = 43200.0 }
dt_s = 0.1
repeat = false
"""


def evsim_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "evsim", *args]


def tree(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with the SHA-256 of each file's bytes."""
    out: dict[str, str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def staging_left(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith(STAGING)]


def staged(root: Path, name: str) -> bool:
    """Whether artefact ``name`` is written in full to a staging folder of ``root/out``."""
    return any((p / "new" / name).is_file() for p in (root / "out").glob(STAGING + "*"))


@pytest.fixture
def previous(tmp_path: Path) -> Path:
    """A working folder with the outputs of an earlier run in ``out/``.

    The tests write other scenarios (long.toml, big.toml) into it: with ``--force``,
    as a folder holding another scenario file's results is otherwise refused.
    """
    (tmp_path / "quick.toml").write_text(QUICK, encoding="utf-8")
    r = subprocess.run(
        evsim_cmd("quick.toml", "--out", "out", "-q", *NO_EXTRAS),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "results.json").is_file()
    assert sorted(p.name for p in (tmp_path / "out" / "timeseries").iterdir()) == [
        "q1.parquet",
        "q2.parquet",
    ]
    return tmp_path


def _interrupt_when(
    proc: subprocess.Popen[str], ready: object, sig: int = signal.SIGINT, limit_s: float = 120.0
) -> tuple[str, str]:
    """Send ``sig`` once ``ready()`` is true; return (stdout, stderr) after the process ends."""
    t0 = time.monotonic()
    while not ready():  # type: ignore[operator]
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"evsim ended (exit {proc.returncode}) before the signal:\n{err or ''}")
        if time.monotonic() - t0 > limit_s:
            proc.kill()
            pytest.fail("evsim never reached the point to interrupt")
        time.sleep(0.002)
    proc.send_signal(sig)
    return proc.communicate(timeout=120)


def _assert_interrupted(code: int, stderr: str, message: str = INTERRUPTED, status: int = 130):
    assert code == status, stderr
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert lines[-1] == message, stderr
    # everything before the message is progress (the header, then indented stage and run lines)
    assert all(ln.startswith(("evsim ", "  ")) for ln in lines[:-1]), stderr


def test_ctrl_c_mid_run_leaves_the_previous_outputs_untouched(previous: Path) -> None:
    """Ctrl-C as a user at a terminal gives it: stderr is a (pseudo-)terminal, so evsim
    prints a progress line per run, and the signal goes in after the first of eight."""
    runs = "".join(LONG_RUN.format(i=i, v=30.0 + i) for i in range(8))
    (previous / "long.toml").write_text(LONG_RUNS.format(runs=runs), encoding="utf-8")
    before = tree(previous)

    master, slave = pty.openpty()
    proc = subprocess.Popen(
        evsim_cmd("long.toml", "--out", "out", "--force", *NO_EXTRAS),
        cwd=previous,
        stdout=subprocess.PIPE,
        stderr=slave,
        text=True,
    )
    os.close(slave)
    seen: list[str] = []

    def first_run_done() -> bool:  # the progress line of run 1: runs 2..8 still to go
        if select.select([master], [], [], 0.05)[0]:
            with contextlib.suppress(OSError):  # EIO: the terminal closed, evsim ended
                seen.append(os.read(master, 4096).decode())
        text = "".join(seen)  # the whole line, newline included: runs 2..8 are under way
        return "  run day0" in text and "\n" in text[text.index("  run day0") :]

    try:
        out, _ = _interrupt_when(proc, first_run_done)
        while True:  # the rest of what evsim wrote to the terminal
            try:
                data = os.read(master, 4096)
            except OSError:
                break
            if not data:
                break
            seen.append(data.decode())
    finally:
        os.close(master)
    _assert_interrupted(proc.returncode, "".join(seen).replace("\r\n", "\n"))
    assert out == ""
    assert tree(previous) == before, "the interrupted run changed files"
    assert staging_left(previous) == []


def test_ctrl_c_while_outputs_are_written_leaves_no_partial_files(previous: Path) -> None:
    (previous / "big.toml").write_text(BIG_SERIES, encoding="utf-8")
    before = tree(previous)
    proc = subprocess.Popen(
        evsim_cmd("big.toml", "--out", "out", "-q", "--force", *NO_EXTRAS),
        cwd=previous,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    def writing() -> bool:  # results.json is staged; the big Parquet file is being written
        return staged(previous, "results.json")

    _, err = _interrupt_when(proc, writing)
    _assert_interrupted(proc.returncode, err)
    assert tree(previous) == before, "the interrupted run changed files"
    assert staging_left(previous) == []


def test_sigterm_is_handled_like_ctrl_c(previous: Path) -> None:
    (previous / "big.toml").write_text(BIG_SERIES, encoding="utf-8")
    before = tree(previous)
    proc = subprocess.Popen(
        evsim_cmd("big.toml", "--out", "out", "-q", "--force", *NO_EXTRAS),
        cwd=previous,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    def writing() -> bool:
        return staged(previous, "results.json")

    _, err = _interrupt_when(proc, writing, sig=signal.SIGTERM)
    _assert_interrupted(
        proc.returncode, err, "evsim: terminated; earlier outputs are untouched", status=143
    )
    assert tree(previous) == before
    assert staging_left(previous) == []


# --------------------------------------------------------------------------- faults, in process


def _run_in_process(cwd: Path, monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    monkeypatch.chdir(cwd)
    return cli.main(["quick.toml", "--out", "out", "-q", *NO_EXTRAS, *args])


@pytest.mark.parametrize(
    ("fault", "status", "message"),
    [
        (RuntimeError("disk on fire"), 1, "evsim: internal error: RuntimeError: disk on fire"),
        (KeyboardInterrupt(), 130, INTERRUPTED),
    ],
    ids=["writer-raises", "ctrl-c-in-writer"],
)
def test_a_fault_halfway_through_the_outputs_leaves_the_previous_ones(
    previous: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    fault: BaseException,
    status: int,
    message: str,
) -> None:
    """The second Parquet file fails after the first was written in full (to staging)."""
    # a different input, so that a half-committed folder would show
    (previous / "quick.toml").write_text(QUICK.replace("2.0", "3.0"), encoding="utf-8")
    before = tree(previous)
    real = tables.write_parquet
    calls: list[Path] = []

    def failing(df, path):  # type: ignore[no-untyped-def]
        calls.append(Path(path))
        real(df, path)
        if len(calls) == 2:
            raise fault

    monkeypatch.setattr(tables, "write_parquet", failing)
    code = _run_in_process(previous, monkeypatch)
    err = capsys.readouterr().err
    assert code == status, err
    assert err.splitlines()[-1].startswith(message), err
    assert len(calls) == 2
    assert all(STAGING in str(p) for p in calls), "writers must write to the staging folder"
    assert tree(previous) == before
    assert staging_left(previous) == []


def test_ctrl_c_during_the_moves_is_held_until_the_outputs_are_complete(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A Ctrl-C while files move into place is delivered after the last move: never half."""
    (previous / "quick.toml").write_text(QUICK.replace("2.0", "3.0"), encoding="utf-8")
    before = tree(previous)
    real_replace = os.replace
    moved: list[str] = []

    def replace_and_interrupt(src, dst):  # type: ignore[no-untyped-def]
        if not moved:
            os.kill(os.getpid(), signal.SIGINT)  # arrives between the first and second move
        real_replace(src, dst)
        moved.append(str(dst))

    monkeypatch.setattr(artefacts.os, "replace", replace_and_interrupt)
    code = _run_in_process(previous, monkeypatch)
    err = capsys.readouterr().err
    assert code == 130, err
    bookkeeping = (artefacts.MANIFEST, artefacts.JOURNAL)
    artefacts_moved = [m for m in moved if STAGING not in m and not m.endswith(bookkeeping)]
    assert len(artefacts_moved) == 3  # results.json and both Parquet files: all of them moved
    assert "written in full" in err.splitlines()[-1], err
    after = tree(previous)
    outputs = ["out/results.json", "out/timeseries/q1.parquet", "out/timeseries/q2.parquet"]
    assert all(after[f] != before[f] for f in outputs), "every output is the new run's"
    doc = json.loads((previous / "out" / "results.json").read_text(encoding="utf-8"))
    new_sha = hashlib.sha256((previous / "quick.toml").read_bytes()).hexdigest()
    assert doc["scenario"]["sha256"] == new_sha
    assert staging_left(previous) == []


_WARM_UP_UNDER_CTRL_C = """
import os, signal
import polars
from evsim import cli
real = polars.Series
seen = []
def series(*a, **k):  # where polars first reads a NumPy array: a Ctrl-C lands here
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):  # Python code runs on: the signal's handler has its turn
        seen.append(1)
    return real(*a, **k)
polars.Series = series
try:
    cli._warm_up_polars()
    print("no interrupt", seen)
except KeyboardInterrupt as e:
    print("interrupt after the warm-up:", cli._polars_warm, len(seen), e)
cli._warm_up_polars()  # once per process: no second round
print("calls", len(seen))
"""


def test_a_ctrl_c_during_the_polars_warm_up_waits_until_it_is_done() -> None:
    """The warm-up moved after the runs (issue 15), where a Ctrl-C may well come: it is
    held while polars loads NumPy's C API and raised once that is done, in Python."""
    r = subprocess.run(
        [sys.executable, "-c", _WARM_UP_UNDER_CTRL_C], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [
        "interrupt after the warm-up: True 1000 interrupted; earlier outputs are untouched",
        "calls 1000",
    ], r.stdout + r.stderr
