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

:func:`early` is the same child forked before its input exists: it prepares
(imports its libraries, on a core the runs leave idle) and then waits; the
input is handed to it once made (:meth:`EarlyJob.give`: pickled once into an
anonymous file the child maps, its arrays read in place), and from there on it
is :func:`alongside`'s child. An input that cannot be pickled is worked on in
this process instead, with the same result.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

__all__ = ["EarlyJob", "Job", "alongside", "can_fork", "early"]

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

    def _finish(self) -> None:
        """The block ended normally: wait for the result (and raise what the work raised)."""
        self.result()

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
    with _forked(Job(work, what), inline) as job:
        yield job


J = TypeVar("J", bound="Job[Any]")


@contextlib.contextmanager
def _forked(job: J, inline: bool) -> Iterator[J]:
    """Start ``job``'s child (unless ``inline`` or no fork) for the block; leaving it by an
    exception kills the child, leaving it normally finishes the job (:meth:`Job._finish`)."""
    if not inline and can_fork():
        job._start()
    try:
        yield job
    except BaseException:
        job._kill()
        raise
    job._finish()


class EarlyJob(Job[T]):
    """The work of :func:`early`: forked before its input exists, handed it by :meth:`give`."""

    def __init__(self, prepare: Callable[[], object], work: Callable[[Any], T], what: str) -> None:
        super().__init__(self._here, what)
        self._prepare = prepare
        self._work_on = work
        self._go = -1  # write end of the pipe that tells the child where its input is
        self._handoff = -1  # the anonymous file the input is written to
        self._given = False
        self._payload: Any = None

    def _start(self) -> None:
        handoff = _handoff_file()
        r_go, w_go = os.pipe()
        r, w = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            os.close(w_go)
            prepare, work = self._prepare, self._work_on
            _run_and_exit(
                r, w, lambda: _prepare_then_work(r_go, handoff, prepare, work), self.what, parent
            )
        os.close(w)
        os.close(r_go)
        self._pid, self._fd, self._go, self._handoff = pid, r, w_go, handoff

    def give(self, payload: Any) -> None:
        """Hand the work its input: the child (or, inline, :meth:`result`) works on it."""
        if self._given:
            raise RuntimeError(f"{self.what}: its input was given twice")
        self._given = True
        if self._pid is None:
            self._payload = payload
            return
        try:
            where = _write_payload(self._handoff, payload)
        except (pickle.PicklingError, TypeError, AttributeError, BufferError):
            # an input that cannot travel is worked on here, when its result is asked for
            self._kill()
            self._payload = payload
            return
        with contextlib.suppress(BrokenPipeError):  # a child gone already: result() says how
            os.write(self._go, where)
        self._close_handoff()

    def result(self) -> T:
        if not self._given:
            raise RuntimeError(f"{self.what}: its result was asked for before it had its input")
        return super().result()

    def _here(self) -> T:
        self._prepare()
        return self._work_on(self._payload)

    def _finish(self) -> None:
        if self._given:
            self.result()
        else:  # never given its input: nothing to wait for
            self._kill()

    def _close_handoff(self) -> None:
        for fd in (self._go, self._handoff):
            if fd >= 0:
                os.close(fd)
        self._go = self._handoff = -1

    def _kill(self) -> None:
        self._close_handoff()
        super()._kill()


@contextlib.contextmanager
def early(
    prepare: Callable[[], object], work: Callable[[Any], T], what: str, *, inline: bool = False
) -> Iterator[EarlyJob[T]]:
    """A forked child that runs ``prepare()`` now and ``work(input)`` once given the input.

    As :func:`alongside` (``what`` names it in errors; ``inline`` runs both in
    this process, when the result is asked for), but forked before the input
    exists, so that ``prepare`` (imports) overlaps what this process does until
    it calls :meth:`EarlyJob.give`. Leaving the block normally waits for the
    result (a job never given its input is ended instead); leaving it by an
    exception kills the child.
    """
    with _forked(EarlyJob(prepare, work, what), inline) as job:
        yield job


#: alignment of each array in the hand-off file (numpy's widest natural alignment, and more)
_ALIGN = 64


def _handoff_file() -> int:
    """An anonymous file for :meth:`EarlyJob.give` (memory on Linux; a deleted temp file else)."""
    if hasattr(os, "memfd_create"):
        return os.memfd_create("evsim-handoff", os.MFD_CLOEXEC)
    with tempfile.TemporaryFile() as f:
        return os.dup(f.fileno())


def _write_payload(fd: int, payload: Any) -> bytes:
    """Pickle ``payload`` into ``fd``: its out-of-band buffers (arrays) first, each aligned,
    then the pickle and their places; returns the line that tells the child where that is."""
    buffers: list[pickle.PickleBuffer] = []
    head = pickle.dumps(payload, protocol=5, buffer_callback=buffers.append)
    spans: list[tuple[int, int]] = []
    pos = 0
    for b in buffers:
        raw = b.raw()
        _pwrite_all(fd, raw, pos)
        spans.append((pos, raw.nbytes))
        pos += -(-raw.nbytes // _ALIGN) * _ALIGN
    index = pickle.dumps((head, spans), protocol=5)
    _pwrite_all(fd, index, pos)
    return f"{pos} {len(index)}\n".encode()


def _pwrite_all(fd: int, data: Any, offset: int) -> None:
    view = memoryview(data).cast("B")
    while view.nbytes:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


def _read_payload(fd: int, where: bytes) -> Any:
    """The payload :func:`_write_payload` put in ``fd``, its arrays read in place (a private,
    copy-on-write mapping: writable, and nothing written goes back to the file)."""
    pos, size = (int(x) for x in where.split())
    view = memoryview(mmap.mmap(fd, 0, access=mmap.ACCESS_COPY))
    head, spans = pickle.loads(view[pos : pos + size])
    return pickle.loads(head, buffers=[view[a : a + n] for a, n in spans])


def _prepare_then_work(
    go: int, handoff: int, prepare: Callable[[], object], work: Callable[[Any], object]
) -> object:
    """The child of :func:`early`: prepare, wait for the input, work on it.

    A failure to prepare is raised once the input comes (the parent hears it then,
    as it would inline); a parent that goes on without giving it ends the child.
    """
    failed: Exception | None = None
    try:
        prepare()
    except Exception as e:
        failed = e
    with os.fdopen(go, "rb") as pipe:
        where = pipe.readline()
    if not where:  # the pipe closed without an input: nothing to do
        os._exit(0)
    payload = _read_payload(handoff, where)
    if failed is not None:
        raise failed
    return work(payload)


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
