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
    """Fail early (exit 2, nothing written) if ``out`` cannot become an output folder."""
    if out.exists() and not out.is_dir():
        raise OutputError(
            "output path is a file, not a folder",
            file=out,
            expected="a folder (or a path that does not exist)",
        )
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(
            "output path lies under a file", file=out, expected="a path under a folder"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(
            "output folder cannot be written (permission denied)",
            file=parent,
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
        """Move every staged file into the output folder (SIGINT deferred until done)."""
        assert self.dir is not None
        files = sorted(p for p in self.dir.rglob("*") if p.is_file())
        moved: list[Path] = []
        with _defer_sigint():
            try:
                self.out.mkdir(parents=True, exist_ok=True)
                for src in files:
                    rel = src.relative_to(self.dir)
                    dst = self.out / rel
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(src, dst)
                    moved.append(dst)
            except OSError as e:
                raise OutputError(
                    f"cannot write output: {e.strerror}",
                    file=self.out,
                    expected="a writable folder",
                ) from None
        return moved

    def __exit__(self, *exc: object) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)


@contextlib.contextmanager
def _defer_sigint() -> Iterator[None]:
    """Hold Ctrl-C until the block ends, then deliver it."""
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
            raise KeyboardInterrupt
