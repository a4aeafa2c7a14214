"""Atomic artefact writing: every file goes to a staging folder, then into place.

An interrupted run (Ctrl-C, a fault halfway) leaves the previous outputs
intact and no partial files: nothing touches the output folder until every
artefact has been written in full to a staging folder beside it; the moves
into place are ``os.replace`` calls (atomic on one file system) done with
SIGINT deferred, and the staging folder is removed whatever happens.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from evsim.errors import OutputError

STAGING_PREFIX = ".evsim-staging-"


def check_output_dir(out: Path) -> None:
    """Fail early (exit 2, nothing written) if ``out`` cannot become an output folder.

    The staging folder is made beside ``out``, so its parent must be writable too.
    """
    try:
        if out.exists() and not out.is_dir():
            raise OutputError(
                "output path is a file, not a folder",
                file=out,
                expected="a folder (or a path that does not exist)",
            )
        # the folders that must be writable: out itself if it exists (files move into it)
        # and the nearest existing ancestor of its parent (the staging folder goes there)
        targets = [out] if out.exists() else []
        parent = out.parent
        while not parent.exists():
            parent = parent.parent
        targets.append(parent)
    except OSError as e:  # e.g. an ancestor that cannot be searched
        raise OutputError(
            f"cannot inspect the output path: {e.strerror or e}",
            file=out,
            expected="a path in folders you can read and write",
        ) from None
    if not parent.is_dir():
        raise OutputError(
            f"output path lies under a file ({parent})",
            file=out,
            expected="a path under a folder",
        )
    for folder in targets:
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(
                "output folder cannot be written (permission denied)",
                file=folder,
                expected="a writable folder",
            )


class Staging:
    """A staging folder next to the output folder; ``commit()`` moves files into place."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.dir: Path | None = None

    def __enter__(self) -> Staging:
        check_output_dir(self.out)
        parent = self.out.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.dir = Path(
                tempfile.mkdtemp(prefix=STAGING_PREFIX + self.out.name + "-", dir=parent)
            )
        except OSError as e:
            raise OutputError(
                f"cannot create a staging folder: {e.strerror}",
                file=parent,
                expected="a writable folder",
            ) from None
        return self

    def path(self, name: str) -> Path:
        assert self.dir is not None
        p = self.dir / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_json(self, name: str, doc: Any) -> Path:
        p = self.path(name)
        with p.open("w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2, sort_keys=False, allow_nan=False)
            f.write("\n")
        return p

    def commit(self) -> list[Path]:
        """Move every staged file into the output folder (SIGINT deferred until done).

        Every destination is checked before the first move, so a folder in the
        way of a file (or a file in the way of a folder) fails with nothing moved.
        A Ctrl-C during the moves is delivered after them, with a message that
        says the outputs are complete.
        """
        assert self.dir is not None
        files = sorted(p for p in self.dir.rglob("*") if p.is_file())
        # the manifest lists what this run wrote, so the next run can remove what it no longer writes
        manifest = self.dir / MANIFEST
        manifest.write_text(
            json.dumps(sorted(str(p.relative_to(self.dir)) for p in files), indent=0) + "\n",
            encoding="utf-8",
        )
        stale = _stale(self.out, {str(p.relative_to(self.dir)) for p in files})
        files.append(manifest)
        moves = [(src, self.out / src.relative_to(self.dir)) for src in files]
        for _, dst in moves:
            blocker = _blocker(self.out, dst)
            if blocker is not None:
                what = "a folder" if blocker == dst else "a file"
                needs = f"output file {dst.name}" if blocker == dst else "an output folder"
                raise OutputError(
                    f"{what} is in the way of {needs}",
                    file=blocker,
                    expected="nothing at that path (remove or rename it); nothing was written",
                )
        moved: list[Path] = []
        with _defer_sigint(f"interrupted after the outputs were written in full to {self.out}"):
            try:
                self.out.mkdir(parents=True, exist_ok=True)
                for src, dst in moves:
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(src, dst)
                    if src != manifest:  # report artefacts, not the bookkeeping
                        moved.append(dst)
                for old in stale:  # artefacts of an earlier run that this run does not write
                    old.unlink(missing_ok=True)
            except OSError as e:
                raise OutputError(
                    f"cannot write output: {e.strerror}",
                    file=self.out,
                    expected="a writable folder",
                ) from None
        return moved

    def __exit__(self, *exc: object) -> None:
        if self.dir is not None:
            with _defer_sigint("interrupted; earlier outputs are untouched"):
                shutil.rmtree(self.dir, ignore_errors=True)


MANIFEST = ".evsim-manifest.json"


def _stale(out: Path, now: set[str]) -> list[Path]:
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
            stale.append(p)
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


@contextlib.contextmanager
def _defer_sigint(message: str = "") -> Iterator[None]:
    """Hold Ctrl-C until the block ends, then deliver it (as ``KeyboardInterrupt(message)``)."""
    got: list[tuple[int, Any]] = []
    try:
        old = signal.signal(signal.SIGINT, lambda s, f: got.append((s, f)))
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got:
            raise KeyboardInterrupt(message)
