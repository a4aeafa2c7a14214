"""``python -m evsim`` and the ``evsim`` command: run the CLI, then end the process promptly.

A normal interpreter exit finalises every loaded module after the program is
done; with numba, llvmlite, polars and matplotlib loaded that costs 0.3-0.9 s
on a 2-core machine, after the last line is printed (issue 15: the speed a user
feels). :func:`exit_now` does what a program can observe of an exit (joins no
thread because it runs only when none is left, runs the ``atexit`` callbacks,
flushes the standard streams) and then ends the process without the
finalisation. Whenever a non-daemon thread is still alive it leaves the exit to
Python, which waits for it.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import threading
from typing import NoReturn

from evsim.cli import main


def exit_now(code: int) -> NoReturn:
    """End the process with ``code`` after atexit callbacks and a flush, skipping finalisation."""
    if any(
        t.is_alive() and not t.daemon
        for t in threading.enumerate()
        if t is not threading.main_thread()
    ):
        raise SystemExit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing left to say
            stream.flush()
    os._exit(code & 0xFF)


def console() -> NoReturn:
    """The ``evsim`` command's entry point (``[project.scripts]``)."""
    exit_now(main())


if __name__ == "__main__":
    console()
