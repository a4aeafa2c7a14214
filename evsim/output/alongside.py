"""Work done in a forked child process while this one goes on: the recording, the figures.

An evsim run's outputs are mostly CPU under the GIL (Rerun's encoding, matplotlib
drawing), so threads would not overlap them; a forked child, which starts with
a copy-on-write view of the results already in memory, does. :func:`alongside`
is that child, for any function of what is already in memory:

* its result (pickled) comes back through a pipe, read before the child is
  reaped, so a large one (the report's SVG figures, about 1 MB) cannot block it;
* an exception it raised is raised in the parent as itself (an ``OSError`` of a
  full disk is the same error as inline), or as a ``RuntimeError`` naming it
  when it cannot be pickled;
* leaving the block by an exception (Ctrl-C, a failed report) kills and reaps
  the child before the caller cleans up, and a parent killed outright takes
  the child with it (Linux ``PR_SET_PDEATHSIG``), so nothing writes into an
  output folder nobody owns;
* the child takes SIGINT, SIGTERM and SIGHUP at their default (it ends; the
  parent reports and cleans up) and leaves through ``os._exit``: no atexit
  handler, no buffered output of the parent's runs twice.

Where ``os.fork`` is missing (Windows), or the caller says ``inline``, the work
runs in this process when its result is first asked for: the same result,
without the overlap.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import time
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

__all__ = ["Job", "alongside", "can_fork"]

T = TypeVar("T")


def can_fork() -> bool:
    """Whether this platform has ``os.fork`` (not Windows)."""
    return hasattr(os, "fork")


class Job(Generic[T]):
    """The work of :func:`alongside`: :meth:`result` waits for it (once) and returns it."""

    def __init__(self, work: Callable[[], T], what: str) -> None:
        self._work = work
        self.what = what
        self._pid: int | None = None
        self._fd = -1
        self._done = False
        self._value: T | None = None
        self._error: BaseException | None = None
        #: seconds :meth:`result` waited for the child (0 inline)
        self.waited_s = 0.0

    def _start(self) -> None:
        r, w = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            _run_and_exit(r, w, self._work, self.what, parent)
        os.close(w)
        self._pid, self._fd = pid, r

    def result(self) -> T:
        """The work's return value; its exception re-raised. Waits for the child once."""
        if not self._done:
            self._done = True
            if self._pid is None:
                self._value = self._work()
            else:
                self._collect()
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]

    def _collect(self) -> None:
        t = time.perf_counter()
        with os.fdopen(self._fd, "rb") as pipe:
            self._fd = -1
            data = pipe.read()  # until the child exits (its end closes)
        _, status = os.waitpid(self._pid, 0)  # type: ignore[arg-type]
        self._pid = None
        self.waited_s = time.perf_counter() - t
        if status != 0 and not data:
            self._error = RuntimeError(f"{self.what}: its process ended with wait status {status}")
            return
        ok, payload = pickle.loads(data)
        if ok:
            self._value = payload
        else:
            self._error = payload

    def _kill(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if self._pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._pid, signal.SIGKILL)
            os.waitpid(self._pid, 0)
            self._pid = None


@contextlib.contextmanager
def alongside(work: Callable[[], T], what: str, *, inline: bool = False) -> Iterator[Job[T]]:
    """Run ``work`` in a forked child while the block runs; see the module docstring.

    ``what`` names the work in an error ("writing the recording"). Leaving the
    block normally waits for the child and raises what the work raised, if
    :meth:`Job.result` has not already; leaving it by an exception kills the child.
    """
    job: Job[T] = Job(work, what)
    if not inline and can_fork():
        job._start()
    try:
        yield job
    except BaseException:
        job._kill()
        raise
    job.result()


def _run_and_exit(r: int, w: int, work: Callable[[], object], what: str, parent: int) -> None:
    """The child of :func:`alongside`: run the work, send back its result or error, exit."""
    code = 1
    try:
        os.close(r)
        _end_with(parent)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        try:
            data = pickle.dumps((True, work()))
        except BaseException as e:
            data = pickle.dumps((False, _portable(e, what)))
        with os.fdopen(w, "wb") as pipe:
            pipe.write(data)
        code = 0
    except BaseException:
        code = 1
    finally:
        os._exit(code)


def _portable(e: BaseException, what: str) -> BaseException:
    """``e`` if it survives pickling, else a RuntimeError that tells it as text."""
    try:
        pickle.loads(pickle.dumps(e))
    except Exception:
        return RuntimeError(f"{what}: {type(e).__name__}: {e}")
    return e


def _end_with(parent: int) -> None:
    """Be killed when ``parent`` ends (Linux: PR_SET_PDEATHSIG), even by SIGKILL.

    A parent killed outright cannot reap its child; without this the child would go on
    writing into a staging folder nobody owns. Elsewhere the parent's cleanup is all.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # it ended before the request took effect
        os._exit(1)
