"""Build the ahead-of-time module: the step kernel compiled into an extension, without numba at run time.

``python -m evsim.sim.aot [FOLDER]`` compiles every function of
:mod:`evsim.sim.kernel` that has a signature (:data:`evsim.physics.equation.COMPILED`),
with the equations it inlines, into ``evsim/_compiled`` (an extension module of
this Python, for this machine's CPU) and writes ``_compiled.json`` beside it:
the digest of the sources it was built from (:func:`evsim.physics.equation.source_digest`),
the numba and Python that built it, and its functions. The wheel build runs it
(``hatch_build.py``), so ``pip install .`` installs a kernel that loads in
milliseconds; :mod:`evsim.physics.equation` uses it only while the digest
matches the sources beside it.

numba's ``pycc`` does the compiling (the same numba front end and LLVM as its
just-in-time compiler, and the same Python source). Two of the just-in-time
options are not ``pycc`` parameters, so they are set on its compiler's flags
for each function here: numpy's error model (a division by zero is inf or
nan, as in the kernel's numba build) and, for the batch engine's passes,
releasing the GIL. ``tests/integration/test_aot.py`` holds that the module's
results equal numba's bit for bit.

It needs what ``pycc`` needs: numba and a C compiler (it links the module
with setuptools). Building takes one to two minutes.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from evsim.physics import equation

PACKAGE = Path(__file__).resolve().parents[1]


def build(folder: Path = PACKAGE, *, verbose: bool = False) -> Path:
    """Compile the kernel into ``folder/_compiled<ext>`` and write its manifest; returns the module's path.

    ``folder`` is the ``evsim`` package folder the module belongs to: the one
    this process imported (the digest is of its sources), by default its own
    path. The old manifest goes first and the new one is written last, so no
    manifest ever vouches for a module built from other sources.
    """
    if equation.MODE == "python":
        raise RuntimeError("NUMBA_DISABLE_JIT is set: numba cannot compile the module")
    if folder.resolve() != PACKAGE.resolve():
        raise RuntimeError(
            f"{folder} is not the evsim package this process imported ({PACKAGE}): run "
            "python -m evsim.sim.aot with that folder's parent first on PYTHONPATH"
        )
    if equation.MODE != "jit":
        raise RuntimeError(
            "the kernel was loaded from the ahead-of-time module; build with EVSIM_JIT=1 "
            "so its functions are numba's"
        )
    # lazy: numba's compiler, and the kernel compiled by it (registers its functions in COMPILED)
    import numba
    from numba.pycc import CC
    from numba.pycc import compiler as pycc_compiler

    import evsim.sim.kernel  # noqa: F401  (lazy: see above)

    entries = [c for c in equation.COMPILED.values() if c.signature is not None]
    nogil = {c.py_func: c.nogil for c in entries}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="evsim-aot-") as scratch:
        cc = CC(equation.AOT_MODULE.rsplit(".", 1)[1])
        cc.output_dir = scratch
        # this CPU's instruction set where its features can be listed (Linux: the manifest
        # lists them, and a CPU lacking one does not use the module), generic code elsewhere
        features = sorted(equation.cpu_flags())
        cc.target_cpu = "host" if features else ""
        cc.verbose = verbose
        for c in entries:
            cc.export(c.name, c.signature)(c.py_func)
        original = pycc_compiler.compile_extra

        def compile_extra(
            typing_ctx: Any, target_ctx: Any, func: Any, *args: Any, **kw: Any
        ) -> Any:
            flags = args[2]
            flags.error_model = "numpy"
            flags.release_gil = nogil.get(func, False)
            return original(typing_ctx, target_ctx, func, *args, **kw)

        pycc_compiler.compile_extra = compile_extra
        try:
            cc.compile()
        finally:
            pycc_compiler.compile_extra = original
        built = next(Path(scratch).glob(cc.name + ".*"))
        target = folder / built.name
        manifest = {
            "digest": equation.source_digest(),
            "numba": numba.__version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
            "built": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "seconds": round(time.perf_counter() - t0, 1),
            "functions": [c.name for c in entries],
            "target_cpu": cc.target_cpu or "generic",
            "cpu_flags": features,
        }
        manifest_path = folder / equation.AOT_MANIFEST.name
        manifest_path.unlink(missing_ok=True)
        for old in folder.glob(cc.name + ".*"):
            old.unlink()
        tmp_module = folder / (built.name + ".tmp")
        shutil.copyfile(built, tmp_module)
        os.replace(tmp_module, target)
        tmp_manifest = manifest_path.with_name(manifest_path.name + ".tmp")
        tmp_manifest.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp_manifest, manifest_path)
    return target


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    folder = Path(args[0]).resolve() if args else PACKAGE
    t = time.perf_counter()
    path = build(folder)
    print(f"built {path} in {time.perf_counter() - t:.1f} s ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
