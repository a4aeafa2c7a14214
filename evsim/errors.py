"""One error hierarchy. Library code raises; only :mod:`evsim.cli` prints and exits.

Exit statuses: 0 success, 2 bad input or usage (:class:`InputError`), 1 an
internal fault (any other exception), 130 interrupted.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path


class EvsimError(Exception):
    """Base class of every error evsim raises on purpose."""

    exit_status = 1


class InputError(EvsimError):
    """Bad input: a file, key or value that is not valid. Exit status 2.

    The message is one line: ``FILE: KEY: got VALUE; expected WHAT``.
    """

    exit_status = 2

    def __init__(
        self,
        message: str | None = None,
        *,
        file: str | Path | None = None,
        key: str | None = None,
        value: object = None,
        expected: str | None = None,
        has_value: bool | None = None,
    ) -> None:
        self.file = str(file) if file is not None else None
        self.key = key
        self.value = value
        self.expected = expected
        parts: list[str] = []
        if self.file:
            parts.append(self.file)
        if key:
            parts.append(key)
        body: list[str] = []
        if message:
            body.append(message)
        show_value = has_value if has_value is not None else value is not None
        if show_value:
            body.append(f"got {_short(value)}")
        if expected:
            body.append(f"expected {expected}")
        parts.append("; ".join(body) if body else "invalid input")
        text = ": ".join(parts)
        super().__init__(" ".join(text.split()))


class ScenarioError(InputError):
    """A scenario or vehicle file is malformed or holds an impossible value."""


class CycleError(InputError):
    """A drive-cycle file cannot be read or breaks the format."""


class MapError(InputError):
    """A motor map file is malformed."""


class OutputError(InputError):
    """An output folder or file cannot be written."""


def no_kernel_cache_error() -> OutputError:
    """The error for a numba that can cache evsim's compiled code nowhere (names the fix)."""
    import os  # lazy: only this rare error reads the environment

    return OutputError(
        "numba finds no writable folder to cache evsim's compiled kernel in",
        key="NUMBA_CACHE_DIR",
        value=os.environ.get("NUMBA_CACHE_DIR", "(unset)"),
        expected="a writable folder in NUMBA_CACHE_DIR (or a writable evsim install or home folder)",
    )


class PhysicsLimitError(EvsimError):
    """A request exceeds what a component can physically deliver.

    Raised by physics functions called with ``over="raise"``; the engine
    catches the condition itself and records a limit event instead.
    """

    exit_status = 2


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """Return ``' (did you mean "x"?)'`` for the closest candidate, or ``''``."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f' (did you mean "{close[0]}"?)' if close else ""


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
