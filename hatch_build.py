"""Wheel build hook: compile evsim's kernel while the wheel is built, and ship it.

The first run after ``pip install .`` used to spend 10-30 s in numba compiling
the step kernel and the equations, and every later process 1-1.5 s importing
numba and loading its cache (issue 15). ``pip install .`` builds the wheel on
the machine that will run it, so the kernel can be compiled for it here.

The hook copies the package to a scratch folder and compiles the kernel there
ahead of time into the extension module ``evsim/_compiled``
(:mod:`evsim.sim.aot`: numba's ``pycc``, about a minute), which the wheel
carries with its manifest. An installed evsim then loads that module and never
imports numba (:mod:`evsim.physics.equation` uses it only while the digest of
the sources it was built from matches the installed ones).

Should that fail (no C compiler, say), the hook says so and falls back to what
it did before: it runs what a first session runs (``evsim check`` and the paper
scenario) so numba compiles, and ships numba's cache files (``__pycache__/*.nbi``,
``*.nbc``), which numba accepts when the source, the Python and numba versions
and this machine's CPU match. Either way a mismatch only costs compile time,
never a wrong result.

Not for editable installs (the source tree compiles just in time, or builds the
module with ``python -m evsim.sim.aot``). ``EVSIM_NO_PRECOMPILE=1`` skips the
step (a quicker build, a slower first run). A failure of both is printed with
its output and the wheel is built without compiled code.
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

#: What numba's pycc links the ahead-of-time module with (its distutils).
_FOR_PYCC = ("setuptools",)


def _in_scratch(
    args: list[str], scratch: Path, env: dict[str, str]
) -> subprocess.CompletedProcess[str]:
    """This Python with ``args`` in the scratch copy, on numba's just-in-time path, output kept."""
    return subprocess.run(
        [sys.executable, *args],
        cwd=scratch,
        env={**env, "EVSIM_JIT": "1"},
        capture_output=True,
        text=True,
        timeout=1800,
        check=False,
    )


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
        ] + list(_FOR_PYCC)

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
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "_compiled*")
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
        if self._ahead_of_time(scratch, env, build_data):
            return
        self._numba_cache(scratch, env, build_data)

    def _ahead_of_time(
        self, scratch: Path, env: dict[str, str], build_data: dict[str, Any]
    ) -> bool:
        """Compile the kernel into evsim/_compiled (evsim.sim.aot) and add it; False if that failed."""
        t = time.perf_counter()
        r = _in_scratch(["-m", "evsim.sim.aot", str(scratch / "evsim")], scratch, env)
        files = sorted((scratch / "evsim").glob("_compiled*"))
        if r.returncode != 0 or len(files) != 2:
            print(
                "evsim build: WARNING: compiling the kernel ahead of time failed; falling back "
                "to numba's cache.\n" + r.stdout[-2000:] + r.stderr[-4000:],
                file=sys.stderr,
            )
            return False
        for p in files:
            build_data["force_include"][str(p)] = str(p.relative_to(scratch))
        # the wheel now holds an extension module of this Python and machine
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        size = sum(p.stat().st_size for p in files)
        print(
            f"evsim build: compiled the kernel ahead of time in {time.perf_counter() - t:.1f} s "
            f"({size / 1e6:.1f} MB): {', '.join(p.name for p in files)}"
        )
        return True

    def _numba_cache(self, scratch: Path, env: dict[str, str], build_data: dict[str, Any]) -> None:
        """The fallback: run a first session in the scratch copy and add numba's cache files."""
        t = time.perf_counter()
        r = _in_scratch(["-c", _FIRST_SESSION], scratch, env)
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
