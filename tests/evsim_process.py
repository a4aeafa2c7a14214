"""``python -m evsim ARGS`` for the CLI tests, forked from a process that has imported evsim.

A fresh ``python -m evsim`` spends 1-3 s importing numba, llvmlite, numpy, polars and
loading the cached kernel before evsim's first line runs, and the CLI tests start
about two hundred of them. Here one server process (this file run as a script)
does those imports once; each request forks a child that then *is* the process
``python -m evsim ARGS`` would be: its own pid, working folder, environment,
standard streams (files, read back by the client), Python's default signal
dispositions and its own exit status, with ``evsim/__main__.py`` run by ``runpy``
so that exceptions, ``SystemExit``, ``atexit`` and thread shutdown behave as at a
real interpreter's top level.

What a fork cannot reproduce is the import itself: a request whose environment
changes a variable read at import time (``NUMBA_*``, ``PYTHON*``, ``LD_*``), or
that asks for ``real=True``, runs as a real subprocess instead. The server stays
free of Python threads (checked before each fork: a fork copies only the forking
thread, and a lock another thread held stays locked in the child), and nothing
that starts a working thread pool (polars' compute, Rerun) runs in it. The native
threads its imports start are idle and fork-aware: OpenBLAS's workers and
jemalloc's background threads (both re-initialised by their ``pthread_atfork``
handlers) and polars' out-of-core cleaner. evsim's own study workers are forked
the same way (``multiprocessing``'s default start method on Linux), after the same
imports.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

_IMPORT_TIME_ENV = ("NUMBA_", "PYTHON", "LD_", "EVSIM_FORK")


# --------------------------------------------------------------------------- the server


def _threads() -> int:
    """Python threads in this process (the native ones are fork-safe: see the module doc)."""
    return threading.active_count()


def _warm_up() -> None:
    """Import what every run imports (not what starts threads: polars compute, Rerun)."""
    import numpy  # noqa: F401
    import polars  # noqa: F401

    import evsim.cli
    import evsim.inputs.scenario
    import evsim.output.artefacts
    import evsim.pipeline
    import evsim.runs.results
    import evsim.runs.runner
    import evsim.sim.kernel  # noqa: F401


def _drop_dac_override() -> None:
    """Drop root's permission bypass (see tests/cli/test_bad_inputs.py)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    pr_capbset_drop, cap_dac_override, cap_dac_read_search = 24, 1, 2
    for cap in (cap_dac_override, cap_dac_read_search):
        if libc.prctl(pr_capbset_drop, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")
    # the bounding set limits what an exec gains; a fork that never execs must lose them too
    _drop_effective_caps(libc, (cap_dac_override, cap_dac_read_search))


def _drop_effective_caps(libc: Any, caps: tuple[int, ...]) -> None:
    """Clear ``caps`` from this process's effective, permitted and inheritable sets."""
    import ctypes

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [
            ("effective", ctypes.c_uint32),
            ("permitted", ctypes.c_uint32),
            ("inheritable", ctypes.c_uint32),
        ]

    header = Header(0x20080522, 0)  # _LINUX_CAPABILITY_VERSION_3: two 32-bit words
    data = (Data * 2)()
    if libc.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget failed")
    mask = ~sum(1 << c for c in caps) & 0xFFFFFFFF
    for field in ("effective", "permitted", "inheritable"):
        setattr(data[0], field, getattr(data[0], field) & mask)
    if libc.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset failed")


def _become(req: dict[str, Any]) -> None:
    """In the child: turn this process into ``python -m evsim ARGS`` (before runpy)."""
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
        signal.signal(s, signal.SIG_DFL)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    for fd, name in ((1, "stdout"), (2, "stderr")):
        f = os.open(req[name], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(f, fd)
        os.close(f)
    os.close(devnull)
    if req.get("rlimit_as"):
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (req["rlimit_as"], req["rlimit_as"]))
    if req.get("unprivileged") and os.geteuid() == 0:
        _drop_dac_override()
    import evsim

    sys.argv = [str(Path(evsim.__file__).with_name("__main__.py")), *req["argv"]]


def _serve() -> dict[str, Any]:
    """Answer requests until stdin closes; return (only in a forked child) its request."""
    _warm_up()
    out = sys.stdout
    for line in sys.stdin:
        req = json.loads(line)
        if _threads() > 1:  # a fork would copy a process whose other threads vanish
            out.write(json.dumps({"error": f"server has {_threads()} threads"}) + "\n")
            out.flush()
            continue
        out.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            return req
        deadline = time.monotonic() + req["timeout"]
        status, timed_out = None, False
        while status is None:
            done, st = os.waitpid(pid, os.WNOHANG)
            if done:
                status = st
            elif time.monotonic() > deadline:
                os.kill(pid, 9)
                _, status = os.waitpid(pid, 0)
                timed_out = True
            else:
                time.sleep(0.002)
        rc = os.waitstatus_to_exitcode(status)
        out.write(json.dumps({"returncode": rc, "timeout": timed_out}) + "\n")
        out.flush()
    os._exit(0)


# --------------------------------------------------------------------------- the client


class _Server:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.proc: subprocess.Popen[str] | None = None
        self.env: dict[str, str] = {}
        self.tmp = tempfile.mkdtemp(prefix="evsim-fork-")

    def request(self, req: dict[str, Any]) -> dict[str, Any]:
        with self.lock:
            if self.proc is None or self.proc.poll() is not None:
                self.env = dict(os.environ)
                self.proc = subprocess.Popen(
                    [sys.executable, __file__],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    text=True,
                    cwd=self.tmp,
                )
            assert self.proc.stdin is not None
            assert self.proc.stdout is not None
            self.proc.stdin.write(json.dumps(req) + "\n")
            self.proc.stdin.flush()
            answer = self.proc.stdout.readline()
            if not answer:
                raise RuntimeError("the evsim fork server died")
            return json.loads(answer)


_SERVER = _Server()


def _needs_real_process(env: dict[str, str]) -> bool:
    if os.environ.get("EVSIM_FORK_SERVER", "1") == "0" or not hasattr(os, "fork"):
        return True
    base = _SERVER.env or os.environ
    keys = {k for k in (*env, *base) if k.startswith(_IMPORT_TIME_ENV)}
    return any(env.get(k) != base.get(k) for k in keys)


def run_evsim(
    cwd: Path | str,
    *args: str,
    env: dict[str, str] | None = None,
    timeout: float = 120.0,
    unprivileged: bool = False,
    rlimit_as: int | None = None,
    real: bool = False,
) -> subprocess.CompletedProcess[str]:
    """``subprocess.run([python, -m, evsim, *args], cwd=cwd, capture_output=True, text=True)``.

    ``env`` is the child's whole environment (default: this one without
    ``EVSIM_DEBUG``); ``unprivileged`` drops root's permission bypass;
    ``rlimit_as`` caps the child's address space; ``real`` forces a real process.
    Raises :class:`subprocess.TimeoutExpired` like ``subprocess.run``.
    """
    if env is None:
        env = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"}
    argv = [sys.executable, "-m", "evsim", *args]
    if real or _needs_real_process(env):
        return _run_real(argv, cwd, env, timeout, unprivileged, rlimit_as)
    fd_out, out_path = tempfile.mkstemp(prefix="out-", dir=_SERVER.tmp)
    fd_err, err_path = tempfile.mkstemp(prefix="err-", dir=_SERVER.tmp)
    os.close(fd_out)
    os.close(fd_err)
    try:
        answer = _SERVER.request(
            {
                "argv": list(args),
                "cwd": str(Path(cwd).resolve()),
                "env": env,
                "stdout": out_path,
                "stderr": err_path,
                "timeout": timeout,
                "unprivileged": unprivileged,
                "rlimit_as": rlimit_as,
            }
        )
        if "error" in answer:  # the server could not fork safely: a real process instead
            return _run_real(argv, cwd, env, timeout, unprivileged, rlimit_as)
        stdout = Path(out_path).read_text(encoding="utf-8", errors="replace")
        stderr = Path(err_path).read_text(encoding="utf-8", errors="replace")
    finally:
        for p in (out_path, err_path):
            Path(p).unlink(missing_ok=True)
    if answer["timeout"]:
        raise subprocess.TimeoutExpired(argv, timeout, stdout, stderr)
    return subprocess.CompletedProcess(argv, answer["returncode"], stdout, stderr)


def _run_real(
    argv: list[str],
    cwd: Path | str,
    env: dict[str, str],
    timeout: float,
    unprivileged: bool,
    rlimit_as: int | None,
) -> subprocess.CompletedProcess[str]:
    def preexec() -> None:
        if rlimit_as:
            import resource

            resource.setrlimit(resource.RLIMIT_AS, (rlimit_as, rlimit_as))
        if unprivileged and os.geteuid() == 0:
            _drop_dac_override()

    return subprocess.run(
        argv,
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=preexec if (rlimit_as or unprivileged) else None,
    )


def _run_as_main() -> None:
    """Run ``evsim/__main__.py``, then end this process as Python's own exit would.

    Python's exit joins non-daemon threads, runs ``atexit`` callbacks and flushes
    the standard streams, then finalises every module, which with numba and
    llvmlite loaded takes a second and more; the first three are what a program can
    observe, so those are done and the finalisation is skipped (``os._exit``).
    An uncaught exception prints its traceback and exits 1; an uncaught
    KeyboardInterrupt ends the process by SIGINT, as CPython does.
    """
    import atexit
    import runpy
    import signal
    import traceback

    code, interrupted = 0, False
    try:
        runpy.run_module("evsim", run_name="__main__", alter_sys=True)
    except SystemExit as e:
        if e.code is None:
            code = 0
        elif isinstance(e.code, int):
            code = e.code
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except KeyboardInterrupt:
        traceback.print_exc()
        interrupted = True
    except BaseException:
        sys.excepthook(*sys.exc_info())
        code = 1
    threading._shutdown()  # type: ignore[attr-defined]  # join non-daemon threads
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    if interrupted:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
    os._exit(code & 0xFF)


if __name__ == "__main__":
    _become(_serve())  # _serve returns only in a forked child
    _run_as_main()
