"""All-or-nothing artefact writing: stage every file, then switch them in under a journal.

A run either replaces its output folder's artefacts as a whole or leaves them
as they were, whatever happens: a Ctrl-C, SIGTERM or SIGHUP, a full disk, an
I/O error, a file system boundary, a second evsim writing the same folder, or
SIGKILL at any instant. The steps:

1. **Lock.** :class:`Staging` takes an exclusive ``flock`` on the output folder
   itself (the folder's own file descriptor; no lock file), so a second evsim
   run on the same folder fails at once (exit 2). A lock dies with its process.
2. **Recover.** Holding the lock, it finishes what a killed run left: a journal
   (``.evsim-journal.json``) is rolled back, so the artefacts before that run
   are back in place, and staging folders (``.evsim-staging-*``) are removed
   (under the lock no other writer can own them).
3. **Stage.** Every artefact is written in full to a hidden staging folder
   *inside* the output folder (``.evsim-staging-<pid>-*/new/``), so it lies on
   the destination's file system even when the output folder is a mount point
   or a symlink to another disk, and its name stays short.
4. **Commit.** :meth:`Staging.commit` checks every destination, copies staged
   files whose destination folder lies on another file system (say
   ``timeseries/`` is a mount) to a staging folder in that folder first, then
   writes the journal: for each artefact, the staged file, its destination and
   where the previous file is parked. Then, with SIGINT, SIGTERM and SIGHUP
   held, each previous file is renamed aside and the new one renamed in (one
   ``os.replace`` each, on one file system). A failed rename rolls every move
   back, in this process, or in the next run if this one was killed.
   Removing the journal is the last step: after it the new set is the outputs.

A held signal is delivered after the moves (or after the roll-back), with a
message that says which set of outputs the folder holds. The manifest
(``.evsim-manifest.json``) lists what a run wrote, so the next run removes
artefacts it no longer writes (parked like the others, so a roll-back restores
them) and leaves foreign files alone.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import shutil
import signal
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evsim.errors import OutputError

STAGING_PREFIX = ".evsim-staging-"
MANIFEST = ".evsim-manifest.json"
JOURNAL = ".evsim-journal.json"
#: Signals held while files move into place, and the word each one's message uses.
HELD_SIGNALS = {
    signal.SIGINT: "interrupted",
    signal.SIGTERM: "terminated",
    signal.SIGHUP: "hung up",
}
#: Test hook: ``N:FILE`` makes the commit create FILE before move N (0 = the first)
#: and wait until FILE is removed, so a test can signal the process at that move.
PAUSE_ENV = "EVSIM_TEST_PAUSE_AT_MOVE"
_OS_ERROR = re.compile(r"\(os error (\d+)\)")


class Signalled(KeyboardInterrupt):
    """A signal evsim handles like Ctrl-C; the exit status is 128 + the signal number."""

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


#: The output folder this process's run has committed to, once it has (for the messages).
_committed: dict[str, Path | None] = {"out": None}


def new_run() -> None:
    """Forget an earlier run's commit (a process may run several, as tests do)."""
    _committed["out"] = None


def signal_message(signum: int) -> str:
    """What a signal that ends the run means for the outputs, at the moment it arrives."""
    word = HELD_SIGNALS.get(signum, "interrupted")
    done = _committed["out"]
    if done is not None:
        return f"{word} after the outputs were written in full to {done}"
    return f"{word}; earlier outputs are untouched"


def check_output_dir(
    out: Path,
    scenario_file: str | None = None,
    *,
    force: bool = False,
    writes: Iterable[str] = (),
) -> None:
    """Fail early (exit 2, nothing written) if ``out`` cannot become an output folder.

    ``out`` itself must be writable if it exists (the staging folder goes inside
    it), else the nearest existing ancestor (``out`` is created there). With
    ``scenario_file`` (the resolved path a run records in results.json), a folder
    whose results.json came from another scenario file is refused unless ``force``:
    a copied scenario that keeps its original's name would otherwise overwrite the
    original's outputs without a word. So is a file at one of the paths the run
    ``writes`` (relative to ``out``) that no evsim run wrote (:func:`_check_foreign`).
    """
    if scenario_file is not None and not force:
        _check_same_scenario(out, scenario_file)
    try:
        if out.exists() and not out.is_dir():
            raise OutputError(
                "output path is a file, not a folder",
                file=out,
                expected="a folder (or a path that does not exist)",
            )
        target = out
        while not target.exists():
            target = target.parent
    except OSError as e:  # e.g. an ancestor that cannot be searched
        raise OutputError(
            f"cannot inspect the output path: {e.strerror or e}",
            file=out,
            expected="a path in folders you can read and write",
        ) from None
    if not target.is_dir():
        raise OutputError(
            f"output path lies under a file ({target})",
            file=out,
            expected="a path under a folder",
        )
    if not os.access(target, os.W_OK | os.X_OK):
        raise OutputError(
            "output folder cannot be written (permission denied)",
            file=target,
            expected="a writable folder",
        )
    if not force:
        _check_foreign(out, writes)


#: How much of an existing results.json is read to find the scenario file it came from:
#: ``scenario.file`` is among its first keys, and a study's results.json can be large.
_RESULTS_HEAD_BYTES = 65536
_RECORDED_FILE = re.compile(r'"scenario"\s*:\s*\{[^{}]*?"file"\s*:\s*("(?:[^"\\]|\\.)*")')


def recorded_scenario_file(out: Path) -> str | None:
    """The scenario file an output folder's results.json records (None: none readable)."""
    try:
        with (out / "results.json").open("rb") as f:
            head = f.read(_RESULTS_HEAD_BYTES).decode("utf-8", "replace")
    except OSError:
        return None
    m = _RECORDED_FILE.search(head)
    if m is None:
        return None
    try:
        value = json.loads(m.group(1))
    except ValueError:
        return None
    return value if isinstance(value, str) and value else None


def _check_same_scenario(out: Path, scenario_file: str) -> None:
    """Refuse ``out`` if its results.json came from a scenario file other than ``scenario_file``.

    Another file is one of another name (``my_car.toml`` copied from
    ``paper_e2o.toml``, keeping its ``scenario.name``), or of the same name elsewhere
    whose recorded original still exists with other content. A project folder that
    was moved or copied whole (the recorded file gone, or the same bytes) is the
    same scenario: its outputs are its own.
    """
    recorded = recorded_scenario_file(out)
    if recorded is None or recorded == scenario_file:
        return
    rec, cur = Path(recorded), Path(scenario_file)
    if rec.name == cur.name:
        try:
            if not rec.is_file() or rec.samefile(cur):
                return
            if rec.stat().st_size == cur.stat().st_size and rec.read_bytes() == cur.read_bytes():
                return
        except (OSError, RuntimeError):  # unreadable, a link loop: nothing to protect there
            return
    raise OutputError(
        f"holds the results of another scenario file ({recorded}), not of {scenario_file}",
        file=out,
        expected="--force to overwrite them, or another folder (--out, or scenario.name)",
    )


def _check_foreign(out: Path, writes: Iterable[str]) -> None:
    """Refuse ``out`` if a file at a path the run writes is the user's, not evsim's.

    evsim's files are those its manifest (:data:`MANIFEST`) lists; a folder
    without a manifest whose results.json records a scenario file holds the
    outputs of an evsim run from before manifests, all evsim's. Any other file
    at an artefact's path (a ``report.html`` of one's own) would be replaced.
    """
    try:
        listed = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        listed = None
        if recorded_scenario_file(out) is not None:
            return
    own = set(listed) if isinstance(listed, list) else set()
    for rel in writes:
        p = out / rel
        if rel in own or not p.is_file():
            continue
        raise OutputError(
            f"holds {p}, which no evsim run wrote (it is not in {out / MANIFEST})",
            file=out,
            expected="--force to overwrite it, or another folder (--out, or scenario.name)",
        )


def os_error_text(e: BaseException) -> str | None:
    """The operating system's reason in an I/O failure (OSError, or a Rust library's error)."""
    if isinstance(e, OSError):
        return e.strerror or str(e)
    m = _OS_ERROR.search(str(e))
    return os.strerror(int(m.group(1))) if m else None


@dataclass
class _Move:
    dst: str  # relative to the output folder
    src: str  # the staged file, relative to the output folder
    backup: str | None  # where the previous file is parked (None: there was none)


@dataclass
class _Plan:
    moves: list[_Move] = field(default_factory=list)
    stale: list[_Move] = field(default_factory=list)  # earlier artefacts this run does not write
    staging: list[str] = field(default_factory=list)  # every staging folder of the run
    made: list[str] = field(default_factory=list)  # folders the moves create

    def to_json(self) -> dict[str, Any]:
        return {
            "version": 1,
            "moves": [vars(m) for m in self.moves],
            "stale": [vars(m) for m in self.stale],
            "staging": self.staging,
            "made": self.made,
        }

    @classmethod
    def from_json(cls, doc: Any) -> _Plan:
        if not isinstance(doc, dict) or doc.get("version") != 1:
            raise ValueError("not an evsim journal")
        return cls(
            moves=[_Move(**m) for m in doc["moves"]],
            stale=[_Move(**m) for m in doc["stale"]],
            staging=[str(s) for s in doc["staging"]],
            made=[str(s) for s in doc["made"]],
        )


class Staging:
    """The output folder, locked, with a staging folder inside; ``commit()`` switches files in.

    Used as a context manager: entering locks ``out`` (creating it if need be),
    recovers what a killed run left and makes the staging folder; leaving
    removes the staging folder and releases the lock. A run that fails leaves
    ``out`` as it was, a folder it created included (removed again when empty).
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self.dir: Path | None = None
        self._fd: int | None = None
        self._made: list[Path] = []  # folders created to hold ``out`` (removed if left empty)
        self._stat: os.stat_result | None = None  # ``out`` before this run touched it
        self._sides: list[Path] = []  # staging folders on other file systems
        self._committed = False
        self._at: Path | None = None  # the artefact being moved

    # ----------------------------------------------------------------- lock, recover, stage

    def __enter__(self) -> Staging:
        check_output_dir(self.out)
        _committed["out"] = None  # a new run: nothing of it committed yet
        with hold_signals() as held:
            try:
                self._enter()
            except BaseException:
                self._leave()
                raise
        held.deliver(signal_message)
        return self

    def _enter(self) -> None:
        out = self.out
        try:
            missing = []
            p = out
            while not p.exists():
                missing.append(p)
                p = p.parent
            self._stat = os.stat(p)  # out, or the folder that will hold it
            for d in reversed(missing):
                try:
                    d.mkdir()
                except FileExistsError:  # another run made it a moment ago: the lock decides
                    if not d.is_dir():
                        raise
                    continue
                self._made.append(d)
            self._fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as e:
            raise OutputError(
                f"cannot create the output folder: {e.strerror}",
                file=out,
                expected="a writable folder",
            ) from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise OutputError(
                    "another evsim run is writing to this output folder",
                    file=out,
                    expected="one run per output folder at a time (wait for it, or use another --out)",
                ) from None
            # a file system without locks: go on unlocked rather than not at all
        a, b = os.fstat(self._fd), os.stat(out)
        if (a.st_dev, a.st_ino) != (b.st_dev, b.st_ino):  # replaced while we opened it
            raise OutputError(
                "the output folder was replaced while evsim opened it",
                file=out,
                expected="an output folder no other program moves",
            )
        recover(out)
        try:
            self.dir = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=out))
        except OSError as e:
            raise OutputError(
                f"cannot create a staging folder: {e.strerror}",
                file=out,
                expected="a writable folder",
            ) from None

    def path(self, name: str) -> Path:
        """Where to write artefact ``name`` (e.g. ``timeseries/a.parquet``): in staging."""
        assert self.dir is not None
        p = self.dir / "new" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    @contextlib.contextmanager
    def writing(self, what: str) -> Iterator[None]:
        """Turn an I/O failure while writing ``what`` (full disk, I/O error) into exit 2."""
        try:
            yield
        except OutputError:
            raise
        except Exception as e:
            reason = os_error_text(e)
            if reason is None:
                raise
            raise OutputError(
                f"cannot write {what}: {reason}; the previous outputs are untouched",
                file=self.out,
                expected="free space in a writable folder",
            ) from None

    def write_json(self, name: str, doc: Any) -> Path:
        p = self.path(name)
        with p.open("w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2, sort_keys=False, allow_nan=False)
            f.write("\n")
        return p

    # ----------------------------------------------------------------- commit

    def commit(self) -> list[Path]:
        """Switch the staged files in: all of them, or (on a failure) none.

        Every destination is checked before anything moves, so a folder in the
        way of a file (or a file in the way of a folder) fails with nothing
        moved. SIGINT, SIGTERM and SIGHUP are held during the moves and
        delivered after them, with a message that says the outputs are complete
        (or, after a roll-back, untouched).
        """
        assert self.dir is not None
        new = self.dir / "new"
        files = sorted(p for p in new.rglob("*") if p.is_file()) if new.is_dir() else []
        rels = [str(p.relative_to(new)) for p in files]
        # the manifest lists what this run wrote, so the next run can remove what it no longer writes
        manifest = new / MANIFEST
        manifest.write_text(json.dumps(sorted(rels), indent=0) + "\n", encoding="utf-8")
        for rel in rels:
            blocker = _blocker(self.out, self.out / rel)
            if blocker is not None:
                what = "a folder" if blocker == self.out / rel else "a file"
                needs = (
                    f"output file {Path(rel).name}" if what == "a folder" else "an output folder"
                )
                raise OutputError(
                    f"{what} is in the way of {needs}",
                    file=blocker,
                    expected="nothing at that path (remove or rename it); nothing was written",
                )
        try:
            # durable before anything moves: a power cut after the commit point finds the new
            # files whole (a rename can reach the disk before the data it names)
            for f in [*files, manifest]:
                _fsync(f)
            plan = self._plan([*rels, MANIFEST], _stale(self.out, set(rels)))
        except OSError as e:
            raise OutputError(
                f"cannot stage the outputs: {e.strerror}; the previous outputs are untouched",
                file=self.out,
                expected="free space in a writable folder",
            ) from None
        with hold_signals() as held:
            try:
                _write_journal(self.out, self.dir, plan)
                self._switch(plan)
                # the commit point: without the journal, the new set is the outputs
                (self.out / JOURNAL).unlink()
            except OSError as e:
                where = self._at or self.out  # the artefact, not its staged copy
                try:
                    _roll_back(self.out, plan)
                    (self.out / JOURNAL).unlink(missing_ok=True)
                    state = "the previous outputs are restored"
                except OSError:
                    state = "the next evsim run on this folder restores the previous outputs"
                raise OutputError(
                    f"cannot move the outputs into place: {e.strerror}; {state}",
                    file=where,
                    expected="an output folder on one writable file system",
                ) from None
            self._committed = True
            _committed["out"] = self.out
            _fsync_dir(self.out)
        held.deliver(signal_message)
        return [self.out / rel for rel in rels]

    def _plan(self, rels: list[str], stale: list[str]) -> _Plan:
        """Where each staged file and each previous file go; copies files to other file systems."""
        assert self.dir is not None
        out = self.out
        plan = _Plan(staging=[self.dir.name])
        home = _device(self.dir)
        sides: dict[Path, Path] = {}  # destination folder -> staging folder on its file system

        def workdir(folder: Path) -> Path:
            existing = folder
            while not existing.exists():
                existing = existing.parent
            if _device(existing) == home:
                return self.dir  # type: ignore[return-value]
            if existing not in sides:
                side = existing / self.dir.name  # type: ignore[union-attr]
                self._sides.append(side)
                side.mkdir()
                sides[existing] = side
                plan.staging.append(str(side.relative_to(out)))
            return sides[existing]

        for rel in rels:
            dst = out / rel
            src = self.dir / "new" / rel
            work = workdir(dst.parent)
            if work != self.dir:  # copy it over now, before anything moves
                copy = work / "new" / dst.name
                copy.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, copy)
                _fsync(copy)
                src = copy
            backup = None
            if dst.is_file() or dst.is_symlink():
                backup = _relpath(work / "old" / rel, out)
            plan.moves.append(_Move(rel, _relpath(src, out), backup))
        for rel in stale:
            work = workdir((out / rel).parent)
            plan.stale.append(_Move(rel, "", _relpath(work / "old" / rel, out)))
        made: set[str] = set()  # destination folders that do not exist yet
        for m in plan.moves:
            d = (out / m.dst).parent
            while d != out and not d.exists():
                made.add(_relpath(d, out))
                d = d.parent
        plan.made = sorted(made, key=lambda d: d.count("/"))  # parents first
        for m in [*plan.moves, *plan.stale]:  # the parking places
            if m.backup is not None:
                (out / m.backup).parent.mkdir(parents=True, exist_ok=True)
        return plan

    def _switch(self, plan: _Plan) -> None:
        out = self.out
        pause = _pause_hook()
        for d in plan.made:
            (out / d).mkdir(exist_ok=True)
        for i, m in enumerate(plan.moves):
            if pause is not None and pause[0] == i:
                _pause(pause[1])
            self._at = out / m.dst
            if m.backup is not None:
                _move(out / m.dst, out / m.backup)
            _move(out / m.src, out / m.dst)
        for m in plan.stale:
            assert m.backup is not None
            self._at = out / m.dst
            _move(out / m.dst, out / m.backup)
        self._at = None
        # the renames durable: every folder an entry moved into or out of (out last)
        folders = {(out / m.dst).parent for m in [*plan.moves, *plan.stale]}
        folders |= {
            (out / x).parent for m in [*plan.moves, *plan.stale] for x in (m.src, m.backup) if x
        }
        for d in sorted(folders - {out}, key=lambda d: -len(d.parts)):
            _fsync_dir(d)
        _fsync_dir(out)

    # ----------------------------------------------------------------- leave

    def __exit__(self, *exc: object) -> None:
        with hold_signals() as held:
            self._leave()
        held.deliver(signal_message)

    def _leave(self) -> None:
        for d in [self.dir, *self._sides]:
            if d is not None:
                shutil.rmtree(d, ignore_errors=True)
        if not self._committed:
            # a folder this run created goes again (when empty); one it found keeps its times
            for d in reversed(self._made):
                with contextlib.suppress(OSError):
                    d.rmdir()
            st, where = self._stat, (self._made[0].parent if self._made else self.out)
            if st is not None and where.is_dir():
                with contextlib.suppress(OSError):
                    os.utime(where, ns=(st.st_atime_ns, st.st_mtime_ns))
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None


# --------------------------------------------------------------------------- journal


def recover(out: Path) -> None:
    """Undo what a killed run left in ``out`` (call with the folder locked).

    A journal means the run died while switching files in: each move is
    undone (the previous file back from where it was parked, a new file that
    had no predecessor back to staging). Then every staging folder goes.
    """
    journal = out / JOURNAL
    staging = {p for p in out.glob(STAGING_PREFIX + "*") if p.is_dir()}
    staging |= _sides_of(out, staging)  # a run killed before its journal named them
    if journal.exists():
        try:
            plan = _Plan.from_json(json.loads(journal.read_text(encoding="utf-8")))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise OutputError(
                f"cannot read the journal a killed evsim run left ({e})",
                file=journal,
                expected="an evsim journal; remove it to keep the folder as it is",
            ) from None
        try:
            _roll_back(out, plan)
        except OSError as e:
            raise OutputError(
                f"cannot restore the outputs a killed evsim run left half-moved: {e.strerror}",
                file=e.filename or out,
                expected="a writable output folder",
            ) from None
        staging |= {out / s for s in plan.staging}
        journal.unlink()
        _fsync_dir(out)
    for s in staging:
        shutil.rmtree(s, ignore_errors=True)


def _sides_of(out: Path, staging: set[Path]) -> set[Path]:
    """Staging folders of the same names in the folders the staged files were headed for."""
    sides = set()
    for s in staging:
        for f in (s / "new").rglob("*"):
            rel = f.relative_to(s / "new")
            for folder in list(rel.parents)[:-1]:  # not "." (that is ``s`` itself)
                side = out / folder / s.name
                if side.is_dir():
                    sides.add(side)
    return sides


def _roll_back(out: Path, plan: _Plan) -> None:
    """Put every previous file back; idempotent, so it may run again after a crash."""
    for m in reversed(plan.stale):
        assert m.backup is not None
        if (out / m.backup).exists():
            _move(out / m.backup, out / m.dst)
    for m in reversed(plan.moves):
        dst, src = out / m.dst, out / m.src
        if m.backup is not None and (out / m.backup).exists():
            _move(out / m.backup, dst)  # also replaces the new file, if it was moved in
        elif m.backup is None and not src.exists() and dst.exists():
            _move(dst, src)  # a new file with no predecessor: back to staging
    for d in reversed(plan.made):
        with contextlib.suppress(OSError):
            (out / d).rmdir()


def _write_journal(out: Path, stage: Path, plan: _Plan) -> None:
    tmp = stage / JOURNAL
    tmp.write_text(json.dumps(plan.to_json(), indent=1) + "\n", encoding="utf-8")
    _fsync(tmp)
    _move(tmp, out / JOURNAL)
    _fsync_dir(out)


def _device(path: Path) -> int:
    """The file system ``path`` lies on (renames work only within one)."""
    return os.stat(path).st_dev


def _move(src: Path, dst: Path) -> None:
    """One rename (atomic, same file system): the only way files move into place."""
    os.replace(src, dst)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system syncs folders
        _fsync(path)


def _relpath(p: Path, out: Path) -> str:
    return str(p.relative_to(out))


def _pause_hook() -> tuple[int, Path] | None:
    spec = os.environ.get(PAUSE_ENV, "")
    n, _, f = spec.partition(":")
    return (int(n), Path(f)) if n.isdigit() and f else None


def _pause(flag: Path, limit_s: float = 120.0) -> None:
    flag.write_text(str(os.getpid()), encoding="utf-8")
    t0 = time.monotonic()
    while flag.exists() and time.monotonic() - t0 < limit_s:
        time.sleep(0.01)


def _stale(out: Path, now: set[str]) -> list[str]:
    """Files an earlier evsim run wrote to ``out`` (per its manifest) that this run does not."""
    try:
        listed = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if not isinstance(listed, list):
        return []
    base = out.resolve()
    stale = []
    for rel in listed:
        if not isinstance(rel, str) or rel in now:
            continue
        p = (out / rel).resolve()
        if base in p.parents and p.is_file():  # never outside the output folder
            stale.append(str(p.relative_to(base)))
    return stale


def _blocker(out: Path, dst: Path) -> Path | None:
    """The existing path that stops ``dst`` becoming a file: a folder at it or a file above it."""
    if dst.is_dir():
        return dst
    for folder in dst.relative_to(out).parents:
        p = out / folder
        if p.exists() and not p.is_dir():
            return p
    return None


# --------------------------------------------------------------------------- signals


class _Held:
    def __init__(self) -> None:
        self.got: list[int] = []

    def deliver(self, message: Any) -> None:
        """Raise the first held signal (as :class:`Signalled`) with ``message(signum)``."""
        if self.got:
            s = self.got[0]
            self.got.clear()
            raise Signalled(s, message(s))


@contextlib.contextmanager
def hold_signals() -> Iterator[_Held]:
    """Hold SIGINT, SIGTERM and SIGHUP for the block; the caller delivers them after it.

    If the block raises, a held signal is delivered instead of the error (the
    block undid its work, so the message says the earlier outputs are untouched).
    """
    held = _Held()
    old: dict[int, Any] = {}
    try:
        for s in HELD_SIGNALS:
            old[s] = signal.signal(s, lambda n, f: held.got.append(n))
    except ValueError:  # not the main thread: nothing to hold
        old.clear()
    try:
        yield held
    except BaseException:
        _restore(old)
        held.deliver(signal_message)
        raise
    _restore(old)


def _restore(old: dict[int, Any]) -> None:
    for s, h in old.items():
        signal.signal(s, h)
