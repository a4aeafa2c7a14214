"""Outputs are all or nothing under every fault and signal (issue 16).

Faults are injected in process, through ``evsim.cli.main``: ENOSPC, EIO, EXDEV
and EACCES at each write of each artefact (to the staging folder) and at each
rename of the commit (parking a previous file, placing a new one); each run
must end with exit 2 and one ``evsim: error:`` line naming the reason, the
previous outputs byte for byte as they were, and no staging folder or journal
left. Real processes get SIGTERM, SIGHUP and SIGKILL while paused at a given
rename (the ``EVSIM_TEST_PAUSE_AT_MOVE`` hook): the first two are held until
the set is complete (exit 143, 129); after SIGKILL the folder is mixed until
the next run, which rolls the journal back. Where this user can mount a tmpfs
(root), a real full disk, a mount point as the output folder and a
``timeseries/`` folder on another file system are tried as well.

The recording and the report are replaced by small fake writers in the rename
tests (renames do not care what the bytes are, and the real ones take seconds);
the write tests use the real recording writer.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import polars as pl
import pytest

from evsim import cli
from evsim.output import artefacts, recording, report, tables

STAGING = artefacts.STAGING_PREFIX
SCENARIO = """\
[scenario]
name = "faults"
title = "{title}"

[vehicle]
preset = "e2o"

[stop]
distance_km = {km}

[[runs]]
id = "c1"
constant = {{ speed_kmh = 50.0 }}

[[runs]]
id = "c2"
constant = {{ speed_kmh = 30.0 }}
"""
ARTEFACTS = [
    ".evsim-manifest.json",
    "recording.rrd",
    "report.html",
    "report.pdf",
    "results.json",
    "timeseries/c1.parquet",
    "timeseries/c2.parquet",
]
ERRNOS = [errno.ENOSPC, errno.EIO, errno.EXDEV, errno.EACCES]
LIGHT = ("--no-rrd", "--no-pdf", "--no-html")  # the subprocess runs: results.json and Parquet


def scenario(km: float = 10.0, title: str = "fault injection") -> str:
    return SCENARIO.format(km=km, title=title)


def tree(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with the SHA-256 of each file's bytes."""
    return {
        str(p.relative_to(root)): "dir"
        if p.is_dir()
        else hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
    }


def leftovers(root: Path) -> list[str]:
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.name.startswith(STAGING) or p.name == artefacts.JOURNAL
    )


# --------------------------------------------------------------------------- fakes and runs

_fakes = {"n": 0}


@contextlib.contextmanager
def fake_recording(sr: Any, path: Path) -> Iterator[None]:
    _fakes["n"] += 1
    Path(path).write_bytes(f"recording {_fakes['n']}\n".encode())
    yield


def fake_report(sr: Any, html: Path | None, pdf: Path | None, **_: Any) -> None:
    _fakes["n"] += 1
    for p in (html, pdf):
        if p is not None:
            Path(p).write_text(f"report {_fakes['n']}\n", encoding="utf-8")


def use_fakes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(recording, "load_rerun", lambda: None)
    monkeypatch.setattr(recording, "open_recording", fake_recording)
    monkeypatch.setattr(report, "render_report", fake_report)


def run(cwd: Path, monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    monkeypatch.chdir(cwd)
    # --force: each test's folder is a copy of the previous run's, whose results.json names
    # the template's s.toml (another file to the same-scenario check of check_output_dir)
    return cli.main(["s.toml", "--out", "out", "-q", "--force", *args])


@pytest.fixture(scope="module")
def previous_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``s.toml`` (10 km) and its outputs, all seven files, in ``out/``."""
    root = tmp_path_factory.mktemp("previous")
    (root / "s.toml").write_text(scenario(), encoding="utf-8")
    with pytest.MonkeyPatch.context() as mp:
        use_fakes(mp)
        assert run(root, mp) == 0
    assert sorted(str(p.relative_to(root / "out")) for p in (root / "out").rglob("*.*")) == (
        ARTEFACTS
    )
    return root


@pytest.fixture
def previous(previous_template: Path, tmp_path: Path) -> Path:
    """A private copy of the previous outputs, with a new input (12 km) in ``s.toml``."""
    root = tmp_path / "w"
    shutil.copytree(previous_template, root)
    (root / "s.toml").write_text(scenario(12.0), encoding="utf-8")
    return root


def assert_failed_cleanly(
    code: int, err: str, root: Path, before: dict[str, str], reason: str
) -> None:
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("evsim: error: "), err
    assert reason in lines[0], err
    assert "untouched" in lines[0] or "restored" in lines[0], err
    assert tree(root) == before, "the failed run changed the previous outputs"
    assert leftovers(root) == []


def oserror(code: int, filename: Path | str | None = None) -> OSError:
    return OSError(code, os.strerror(code), None if filename is None else str(filename))


# --------------------------------------------------------------------------- faults at each write


def _fail_results(mp: pytest.MonkeyPatch, e: BaseException) -> None:
    def write_json(self: Any, name: str, doc: Any) -> Path:
        raise e

    mp.setattr(artefacts.Staging, "write_json", write_json)


def _fail_parquet(nth: int):  # type: ignore[no-untyped-def]
    def patch(mp: pytest.MonkeyPatch, e: BaseException) -> None:
        real, calls = tables.write_parquet, []

        def write(df: pl.DataFrame, path: Path) -> None:
            calls.append(path)
            if len(calls) == nth:
                real(df, path)  # half a file would be the same: it is in staging
                raise e
            real(df, path)

        mp.setattr(tables, "write_parquet", write)

    return patch


def _fail_rrd_open(mp: pytest.MonkeyPatch, e: BaseException) -> None:
    def create(path: Path) -> None:
        raise e

    mp.setattr(recording, "_create", create)


def _fail_rrd_write(mp: pytest.MonkeyPatch, e: BaseException) -> None:
    """The recording's bytes are half written when the disk fails."""

    def write(path: Path, data: bytes) -> None:
        assert len(data) > 10_000  # a real recording, finalised in memory
        path.write_bytes(data[: len(data) // 2])
        raise e

    mp.setattr(recording, "_write_rrd", write)


def _fail_report(mp: pytest.MonkeyPatch, e: BaseException) -> None:
    def render(sr: Any, html: Path | None, pdf: Path | None, **kw: Any) -> None:
        assert html is not None
        html.write_text("half", encoding="utf-8")
        raise e  # the PDF cannot be written

    mp.setattr(report, "render_report", render)


WRITES = {
    "results.json": _fail_results,
    "parquet-1": _fail_parquet(1),
    "parquet-2": _fail_parquet(2),
    "rrd-open": _fail_rrd_open,
    "rrd-write": _fail_rrd_write,
    "report": _fail_report,
}


@pytest.mark.parametrize("code", ERRNOS, ids=errno.errorcode.get)
@pytest.mark.parametrize("where", list(WRITES))
def test_a_failed_write_ends_the_run_with_exit_2_and_the_previous_outputs(
    previous: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    where: str,
    code: int,
) -> None:
    if where.startswith("rrd"):  # the real recording writer; the report stays fake
        monkeypatch.setattr(report, "render_report", fake_report)
    else:
        use_fakes(monkeypatch)
    WRITES[where](monkeypatch, oserror(code))
    before = tree(previous)
    t0 = time.monotonic()
    status = run(previous, monkeypatch)
    assert time.monotonic() - t0 < 20.0  # no hang: seconds, even on a loaded machine
    assert_failed_cleanly(status, capsys.readouterr().err, previous, before, os.strerror(code))


def test_polars_reporting_a_full_disk_is_an_output_error(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """polars raises ComputeError('... (os error 28)'), not OSError, when a write fails."""
    use_fakes(monkeypatch)
    e = pl.exceptions.ComputeError(
        "parquet: File out of specification: underlying IO error: No space left on device (os error 28)"
    )
    _fail_parquet(2)(monkeypatch, e)
    before = tree(previous)
    status = run(previous, monkeypatch)
    err = capsys.readouterr().err
    assert_failed_cleanly(status, err, previous, before, "cannot write the time series (Parquet)")
    assert "No space left on device" in err


# --------------------------------------------------------------------------- faults at each rename

# each rename of each artefact (parking the previous file, placing the new one), each error
MOVES = [(rel, phase, code) for rel in ARTEFACTS for phase in ("park", "place") for code in ERRNOS]


def _fail_move(
    mp: pytest.MonkeyPatch, out: Path, rel: str, phase: str, e: BaseException
) -> list[str]:
    """Make the commit's rename of ``rel`` fail once: parking the previous file, or placing."""
    real, seen = artefacts._move, []
    target = out / rel

    def move(src: Path, dst: Path) -> None:
        src_abs, dst_abs = Path(os.path.abspath(src)), Path(os.path.abspath(dst))
        hit = (phase == "park" and src_abs == target and STAGING in str(dst)) or (
            phase == "place" and dst_abs == target
        )
        if hit and not seen:
            seen.append(rel)
            raise e
        real(src, dst)

    mp.setattr(artefacts, "_move", move)
    return seen


@pytest.mark.parametrize(
    ("rel", "phase", "code"), MOVES, ids=[f"{p}-{r}-{errno.errorcode[c]}" for r, p, c in MOVES]
)
def test_a_failed_rename_rolls_every_move_back(
    previous: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    rel: str,
    phase: str,
    code: int,
) -> None:
    use_fakes(monkeypatch)
    out = previous / "out"
    seen = _fail_move(monkeypatch, out, rel, phase, oserror(code, out / rel))
    before = tree(previous)
    status = run(previous, monkeypatch)
    err = capsys.readouterr().err
    assert seen == [rel], "the fault was never injected"
    assert_failed_cleanly(status, err, previous, before, os.strerror(code))
    assert err.startswith(f"evsim: error: {Path('out') / rel}: cannot move the outputs into place")
    assert "the previous outputs are restored" in err


def test_a_failed_removal_of_an_artefact_no_longer_written_is_rolled_back(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without --no-pdf the PDF would be replaced; with it, the old one is parked then removed."""
    use_fakes(monkeypatch)
    out = previous / "out"
    seen = _fail_move(monkeypatch, out, "report.pdf", "park", oserror(errno.EIO))
    before = tree(previous)
    status = run(previous, monkeypatch, "--no-pdf")
    assert seen == ["report.pdf"]
    assert_failed_cleanly(status, capsys.readouterr().err, previous, before, "Input/output error")


def test_a_journal_that_cannot_be_written_leaves_everything(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    use_fakes(monkeypatch)

    def full(out: Path, stage: Path, plan: Any) -> None:
        raise oserror(errno.ENOSPC, stage / artefacts.JOURNAL)

    monkeypatch.setattr(artefacts, "_write_journal", full)
    before = tree(previous)
    status = run(previous, monkeypatch)
    assert_failed_cleanly(status, capsys.readouterr().err, previous, before, "No space left")


def test_a_complete_run_replaces_every_artefact(
    previous: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The control case of the rename tests: without a fault all seven files are new."""
    use_fakes(monkeypatch)
    before = tree(previous)
    assert run(previous, monkeypatch) == 0
    after = tree(previous)
    assert [a for a in ARTEFACTS if after[f"out/{a}"] == before[f"out/{a}"]] == [
        ".evsim-manifest.json"  # the same seven names
    ]
    doc = json.loads((previous / "out" / "results.json").read_text(encoding="utf-8"))
    assert (
        doc["scenario"]["sha256"] == hashlib.sha256((previous / "s.toml").read_bytes()).hexdigest()
    )
    assert leftovers(previous) == []


# --------------------------------------------------------------------------- durable on disk


def test_every_staged_file_is_on_disk_before_the_first_rename_and_every_folder_after(
    previous: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A power cut after the commit point cannot lose the new set: data first, then the names."""
    use_fakes(monkeypatch)
    out = (previous / "out").resolve()
    log: list[tuple[str, Path]] = []
    real_fsync, real_move = artefacts._fsync, artefacts._move

    def fsync(path: Path) -> None:
        log.append(("fsync", Path(os.path.abspath(path))))
        real_fsync(path)

    def move(src: Path, dst: Path) -> None:
        log.append(("move", Path(os.path.abspath(dst))))
        real_move(src, dst)

    monkeypatch.setattr(artefacts, "_fsync", fsync)
    monkeypatch.setattr(artefacts, "_move", move)
    assert run(previous, monkeypatch) == 0
    first_move = next(i for i, (what, _) in enumerate(log) if what == "move")
    synced_before = {p.name for what, p in log[:first_move] if what == "fsync"}
    # the seven staged artefacts (the manifest among them) and the journal
    assert {Path(a).name for a in ARTEFACTS} | {artefacts.JOURNAL} <= synced_before
    last_move = max(i for i, (what, _) in enumerate(log) if what == "move")
    synced_after = [p for what, p in log[last_move:] if what == "fsync"]
    assert out / "timeseries" in synced_after  # where c1.parquet and c2.parquet were renamed in
    assert synced_after[-1] == out  # the journal's removal, the commit point, last


@pytest.mark.parametrize("code", [errno.EIO, errno.ENOSPC])
def test_a_failed_flush_of_a_staged_file_leaves_the_previous_outputs(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], code: int
) -> None:
    use_fakes(monkeypatch)
    real, seen = artefacts._fsync, []

    def fsync(path: Path) -> None:
        if Path(path).name == "c2.parquet" and not seen:
            seen.append(path)
            raise oserror(code, path)
        real(path)

    monkeypatch.setattr(artefacts, "_fsync", fsync)
    before = tree(previous)
    status = run(previous, monkeypatch)
    assert seen, "the fault was never injected"
    assert_failed_cleanly(status, capsys.readouterr().err, previous, before, os.strerror(code))


# --------------------------------------------------------------------------- lock and leftovers


def test_a_second_writer_fails_at_once_while_the_folder_is_locked(
    previous: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    use_fakes(monkeypatch)
    before = tree(previous)
    with artefacts.Staging(previous / "out"):  # another writer holds the folder
        t0 = time.monotonic()
        status = run(previous, monkeypatch)
        assert time.monotonic() - t0 < 5.0
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.splitlines() == [
        "evsim: error: out: another evsim run is writing to this output folder; "
        "expected one run per output folder at a time (wait for it, or use another --out)"
    ]
    assert tree(previous) == before
    assert leftovers(previous) == []


def test_staging_folders_of_a_killed_run_are_removed_by_the_next_run(
    previous: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_fakes(monkeypatch)
    dead = previous / "out" / f"{STAGING}99999-abcdef"
    (dead / "new" / "timeseries").mkdir(parents=True)
    (dead / "new" / "timeseries" / "c1.parquet").write_bytes(b"half a file")
    # its copy for a timeseries/ on another disk, made before its journal was written
    side = previous / "out" / "timeseries" / dead.name
    (side / "new").mkdir(parents=True)
    (side / "new" / "c1.parquet").write_bytes(b"half a copy")
    assert run(previous, monkeypatch) == 0
    assert leftovers(previous) == []
    assert sorted(p.name for p in (previous / "out" / "timeseries").iterdir()) == [
        "c1.parquet",
        "c2.parquet",
    ]


def test_an_output_folder_with_a_240_character_name_is_written(
    previous: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Staging lives inside the output folder, so its name does not grow with the folder's."""
    use_fakes(monkeypatch)
    name = "o" * 240
    monkeypatch.chdir(previous)
    assert cli.main(["s.toml", "--out", name, "-q"]) == 0
    assert (previous / name / "results.json").is_file()
    assert leftovers(previous) == []


# --------------------------------------------------------------------------- other file systems


@pytest.fixture
def tmpfs() -> Iterator[Any]:
    """``mount(path, size)``: a tmpfs at ``path`` (skip unless this user may mount)."""
    mounted: list[Path] = []

    def mount(path: Path, size: str = "8m") -> Path:
        path.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
            capture_output=True,
            check=False,
        )
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
        mounted.append(path)
        return path

    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    yield mount
    for p in reversed(mounted):
        subprocess.run(["umount", "-l", str(p)], check=False)


def test_an_output_folder_that_is_a_mount_point_or_a_link_to_one_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tmpfs: Any
) -> None:
    use_fakes(monkeypatch)
    (tmp_path / "s.toml").write_text(scenario(), encoding="utf-8")
    volume = tmpfs(tmp_path / "volume")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["s.toml", "--out", "volume", "-q"]) == 0  # twice: a replace, too
    assert cli.main(["s.toml", "--out", "volume", "-q"]) == 0
    (tmp_path / "link").symlink_to(volume)
    assert cli.main(["s.toml", "--out", "link", "-q"]) == 0
    assert sorted(str(p.relative_to(volume)) for p in volume.rglob("*.*")) == ARTEFACTS
    assert leftovers(tmp_path) == []


@pytest.fixture(params=["simulated", "tmpfs"])
def timeseries_elsewhere(request: pytest.FixtureRequest, previous: Path) -> Path:
    """``previous`` whose ``out/timeseries`` lies on another file system.

    "tmpfs" mounts one there (root only); "simulated" makes evsim see another
    device id for it (``artefacts._device``), which runs everywhere and takes
    the same path through the code, minus the kernel's EXDEV.
    """
    ts = previous / "out" / "timeseries"
    if request.param == "tmpfs":
        saved = {p.name: p.read_bytes() for p in ts.iterdir()}
        request.getfixturevalue("tmpfs")(ts)
        for name, data in saved.items():
            (ts / name).write_bytes(data)
        assert os.stat(ts).st_dev != os.stat(previous / "out").st_dev
    else:
        real = artefacts._device
        mp = request.getfixturevalue("monkeypatch")

        def device(path: Path) -> int:
            inside = Path(os.path.abspath(path)) == ts or ts in Path(os.path.abspath(path)).parents
            return real(path) + 1 if inside else real(path)

        mp.setattr(artefacts, "_device", device)
    return ts


def test_a_timeseries_folder_on_another_file_system_is_replaced_whole(
    previous: Path, monkeypatch: pytest.MonkeyPatch, timeseries_elsewhere: Path
) -> None:
    """out/timeseries on another disk: its files are staged there, so each rename stays on one."""
    use_fakes(monkeypatch)
    ts = timeseries_elsewhere
    saved = {p.name: p.read_bytes() for p in ts.iterdir()}
    real_copy, copied = shutil.copyfile, []

    def copyfile(src: Any, dst: Any) -> Any:
        copied.append(Path(dst))
        return real_copy(src, dst)

    monkeypatch.setattr(artefacts.shutil, "copyfile", copyfile)
    assert run(previous, monkeypatch) == 0
    assert sorted(Path(os.path.abspath(p)).parents[2] for p in copied) == [
        ts,
        ts,
    ]  # ts/<stage>/new/
    for name, data in saved.items():
        assert (ts / name).read_bytes() != data  # the new run's
    assert leftovers(previous) == []
    # and a rename that fails there is rolled back on both file systems
    (previous / "s.toml").write_text(scenario(14.0), encoding="utf-8")
    _fail_move(monkeypatch, previous / "out", "timeseries/c2.parquet", "place", oserror(errno.EIO))
    before = tree(previous)
    assert run(previous, monkeypatch) == 2
    assert tree(previous) == before
    assert leftovers(previous) == []


def test_a_full_disk_under_the_real_recording_writer_ends_the_run_at_once(
    previous: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tmpfs: Any,
) -> None:
    """Rerun's own file sink waits forever on ENOSPC; evsim's writer fails in seconds."""
    monkeypatch.setattr(report, "render_report", fake_report)
    out = previous / "out"
    saved = {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    shutil.rmtree(out)
    tmpfs(out, "1m")
    for rel, data in saved.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    # room for results.json and the Parquet files, not for a real recording (2.5 MB)
    assert shutil.disk_usage(out).free < 1_000_000
    before = tree(previous)
    t0 = time.monotonic()
    status = run(previous, monkeypatch, "--no-html", "--no-pdf")
    assert time.monotonic() - t0 < 20.0
    err = capsys.readouterr().err
    assert_failed_cleanly(status, err, previous, before, "No space left on device")
    assert "cannot write the Rerun recording" in err


# --------------------------------------------------------------------------- signals, real processes


def _evsim(cwd: Path, pause: tuple[int, Path] | None, *args: str) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"}
    if pause is not None:
        env[artefacts.PAUSE_ENV] = f"{pause[0]}:{pause[1]}"
    return subprocess.Popen(
        [sys.executable, "-m", "evsim", "s.toml", "--out", "out", "-q", *LIGHT, *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


# (signal, the move it arrives before): the moves are results.json, c1, c2, the manifest
SIGNALS = {
    "sigterm": (signal.SIGTERM, 1),
    "sighup": (signal.SIGHUP, 2),
    "sigint": (signal.SIGINT, 3),
    "sigkill": (signal.SIGKILL, 1),
}


@pytest.fixture(scope="module")
def signalled(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Four evsim processes, each paused at a rename and signalled there, run side by side.

    Side by side, as each process takes seconds to start; while the SIGTERM one
    is paused (holding the lock), a second writer is tried on its folder.
    """
    base = tmp_path_factory.mktemp("signals")
    (base / "s.toml").write_text(scenario(), encoding="utf-8")
    with pytest.MonkeyPatch.context() as mp:
        assert run(base, mp, *LIGHT) == 0
    (base / "s.toml").write_text(scenario(12.0), encoding="utf-8")
    cases: dict[str, Any] = {}
    for name, (sig, move) in SIGNALS.items():
        root = base.parent / f"{base.name}-{name}"
        shutil.copytree(base, root)
        flag = root / "paused"
        before = tree(root)
        cases[name] = {"root": root, "before": before, "flag": flag, "sig": sig}
        cases[name]["proc"] = _evsim(root, (move, flag))
    t0 = time.monotonic()
    for c in cases.values():
        while not c["flag"].exists():
            assert c["proc"].poll() is None, c["proc"].communicate()
            assert time.monotonic() - t0 < 120, "evsim never reached the rename"
            time.sleep(0.01)
        c["during"] = tree(c["root"])
    # a second writer while the SIGTERM process holds its folder
    term = cases["sigterm"]
    err = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stderr(err):
        t1 = time.monotonic()
        term["second"] = (run(term["root"], mp, *LIGHT), err.getvalue(), time.monotonic() - t1)
    for c in cases.values():
        c["proc"].send_signal(c["sig"])
        time.sleep(0.05)  # the handler has run (or the process is gone)
        c["flag"].unlink(missing_ok=True)
    for c in cases.values():
        c["out"], c["err"] = c["proc"].communicate(timeout=60)
        c["code"] = c["proc"].returncode
    return cases


@pytest.mark.parametrize(
    ("name", "status", "word"),
    [("sigterm", 143, "terminated"), ("sighup", 129, "hung up"), ("sigint", 130, "interrupted")],
)
def test_a_signal_at_a_rename_is_held_until_the_new_set_is_complete(
    signalled: dict[str, Any], name: str, status: int, word: str
) -> None:
    c = signalled[name]
    assert c["code"] == status, c["err"]
    assert c["err"].splitlines() == [f"evsim: {word} after the outputs were written in full to out"]
    after = tree(c["root"])
    root = c["root"]
    doc = json.loads((root / "out" / "results.json").read_text(encoding="utf-8"))
    assert doc["scenario"]["sha256"] == hashlib.sha256((root / "s.toml").read_bytes()).hexdigest()
    for rel in ("results.json", "timeseries/c1.parquet", "timeseries/c2.parquet"):
        assert after[f"out/{rel}"] != c["before"][f"out/{rel}"], rel  # all new: none old
    assert leftovers(root) == []


def test_a_second_process_on_a_locked_folder_fails_at_once(signalled: dict[str, Any]) -> None:
    code, err, seconds = signalled["sigterm"]["second"]
    assert code == 2, err
    assert seconds < 5.0
    assert err.splitlines() == [
        "evsim: error: out: another evsim run is writing to this output folder; "
        "expected one run per output folder at a time (wait for it, or use another --out)"
    ]


def test_after_sigkill_at_a_rename_the_next_run_restores_the_previous_outputs(
    signalled: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    c = signalled["sigkill"]
    root, before = c["root"], c["before"]
    assert c["code"] == -signal.SIGKILL
    killed = tree(root)
    # the kill left a mixed set (results.json new, Parquet old) and its journal
    assert killed["out/results.json"] != before["out/results.json"]
    assert killed["out/timeseries/c1.parquet"] == before["out/timeseries/c1.parquet"]
    assert (root / "out" / artefacts.JOURNAL).is_file()
    # the next run rolls it back before anything else; here it then fails itself
    _fail_parquet(1)(monkeypatch, oserror(errno.ENOSPC))
    status = run(root, monkeypatch, *LIGHT)
    assert_failed_cleanly(status, capsys.readouterr().err, root, before, "No space left")
    # and a run that succeeds after that leaves nothing behind either
    monkeypatch.undo()
    assert run(root, monkeypatch, *LIGHT) == 0
    assert leftovers(root) == []


@pytest.mark.parametrize(
    ("fault", "status", "line"),
    [
        ("sigterm", 143, "evsim: terminated after the outputs were written in full to out"),
        ("ctrl-c", 130, "evsim: interrupted after the outputs were written in full to out"),
    ],
)
def test_a_signal_after_the_commit_says_the_outputs_are_complete(
    previous: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    fault: str,
    status: int,
    line: str,
) -> None:
    """While the summary prints, the new set is in place: the message must not say 'untouched'."""
    use_fakes(monkeypatch)

    def summary(*args: Any) -> None:
        if fault == "sigterm":
            cli._on_signal(signal.SIGTERM, None)  # what the handler does when SIGTERM arrives
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_print_summary", summary)
    before = tree(previous)
    assert run(previous, monkeypatch) == status
    assert capsys.readouterr().err.splitlines() == [line]
    after = tree(previous)
    assert after["out/results.json"] != before["out/results.json"]
    assert leftovers(previous) == []
