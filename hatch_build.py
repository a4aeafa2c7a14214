"""Wheel build hook: compile evsim's numba code while the wheel is built, and ship it.

The first run after ``pip install .`` used to spend 10-30 s in numba compiling
the step kernel and the equations (issue 15). numba caches compiled code beside
each source file (``__pycache__/*.nbi`` index, ``*.nbc`` code) and accepts a
cached entry when the source's content hash, the Python and numba versions, the
function's bytecode and this machine's CPU (LLVM triple, CPU name and features)
all match. ``pip install .`` builds the wheel on the machine that will run it, in
a build environment with the same numba, so code compiled here loads at the
first run instead of compiling again.

The hook copies the package (and the bundled cycles and scenarios) to a scratch
folder, runs what a first session runs there (``evsim check`` and the paper
scenario with its HTML report: every kernel signature and every equation called
from Python), and adds the cache files that appeared to the wheel at the same
paths. Anything that does not match at run time (a wheel built on another CPU, a
different numba) is simply not used: numba compiles as before, so the cost of a
mismatch is the old first run, never a wrong result.

Not for editable installs (the source tree's own ``__pycache__`` fills at the
first run). ``EVSIM_NO_PRECOMPILE=1`` skips the step (a quicker build, a slower
first run). A failure is printed with its output and the wheel is built without
the cache.
"""

from __future__ import annotations

import inspect
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

#: What the scratch copy runs: the first session's commands, in one process.
_FIRST_SESSION = """
import sys, tempfile
from evsim.cli import main
out = tempfile.mkdtemp()
for argv in (["check"], ["paper_e2o", "--out", out, "--no-rrd", "--no-pdf", "-q"]):
    rc = main(argv)
    if rc != 0:
        sys.exit(f"evsim {' '.join(argv)} exited {rc}")
"""


#: Runtime dependencies the first session does not import (the recording, the PDF).
_NOT_FOR_THE_SESSION = ("rerun-sdk", "typst")


class PrecompileHook(BuildHookInterface):  # type: ignore[misc]
    PLUGIN_NAME = "custom"

    def dependencies(self) -> list[str]:
        """evsim's own dependencies in the build environment, for a standard wheel only.

        hatchling asks the same question for an editable install, which compiles
        nothing here; its PEP 517 entry point is then on the stack, and the build
        environment stays as small as before.
        """
        if any(f.function == "get_requires_for_build_editable" for f in inspect.stack()):
            return []
        return [
            d
            for d in self.metadata.core.dependencies
            if not d.lower().startswith(_NOT_FOR_THE_SESSION)
        ]

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        self._scratch: str | None = None
        if self.target_name != "wheel" or version == "editable":
            return
        if os.environ.get("EVSIM_NO_PRECOMPILE", "").strip() not in ("", "0"):
            print("evsim build: EVSIM_NO_PRECOMPILE set, the wheel carries no compiled code")
            return
        root = Path(self.root)
        self._scratch = tempfile.mkdtemp(prefix="evsim-precompile-")
        scratch = Path(self._scratch)
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
        shutil.copytree(root / "evsim", scratch / "evsim", ignore=ignore)
        for kind in ("cycles", "scenarios"):
            shutil.copytree(root / kind, scratch / "evsim" / "_bundled" / kind, ignore=ignore)
        env = {
            k: v
            for k, v in os.environ.items()
            if not k.startswith("NUMBA_") and k not in ("PYTHONPATH", "EVSIM_DEBUG")
        }
        # pip's isolated build environment reaches its packages (numba, numpy, ...) through
        # PYTHONPATH (a sitecustomize there adds them): keep it after the scratch copy, or a
        # fresh venv's first session cannot import them and the wheel ships no cache
        pip_path = os.environ.get("PYTHONPATH", "")
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(scratch), pip_path) if p)
        env["MPLBACKEND"] = "Agg"
        t = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-c", _FIRST_SESSION],
            cwd=scratch,
            env=env,
            capture_output=True,
            text=True,
            timeout=1800,
            check=False,
        )
        if r.returncode != 0:
            print(
                "evsim build: WARNING: compiling the numba code failed; the wheel carries "
                "none and the first run will compile it.\n" + r.stdout[-2000:] + r.stderr[-4000:],
                file=sys.stderr,
            )
            return
        files = sorted(
            p
            for p in (scratch / "evsim").rglob("*")
            if p.suffix in (".nbi", ".nbc") and "_bundled" not in p.parts
        )
        for p in files:
            build_data["force_include"][str(p)] = str(p.relative_to(scratch))
        size = sum(p.stat().st_size for p in files)
        print(
            f"evsim build: compiled the numba code in {time.perf_counter() - t:.1f} s; "
            f"the wheel carries {len(files)} cache files ({size / 1e6:.1f} MB)"
        )

    def finalize(self, version: str, build_data: dict[str, Any], artifact_path: str) -> None:
        if self._scratch:
            shutil.rmtree(self._scratch, ignore_errors=True)
