"""The first run after install, as a new user meets it (issue 15, item 1).

    python bench/first_run.py          # prints the figures (bench/run.py --first-run prints them too)
    python bench/first_run.py --keep   # and keeps the scratch folder (clone, venv, outputs)

Benchmark only; evsim never imports this. The steps, each timed on the wall clock
(``time.perf_counter`` around the child process, nothing subtracted):

1. ``git clone -q`` of this repository's committed HEAD (uncommitted edits are not in it)
   into a scratch folder, and a fresh venv made by this Python (``python -m venv``).
2. ``pip install .`` in the clone: the README's one command, a standard wheel built with
   ``hatch_build.py``'s hook (which compiles evsim's kernel ahead of time into
   ``evsim/_compiled``, or, should that fail, ships numba's cache). Run with ``-v`` so
   the hook's own line is kept; the installed RECORD is read for what the wheel carried.
3. In an empty folder: the first ``evsim check``, the first ``evsim paper_e2o`` (every
   artefact: results.json, Parquet series, Rerun recording, HTML and PDF reports), then a
   second ``evsim check`` and ``evsim paper_e2o`` (the latter in another empty folder, so
   it writes everything again instead of refusing to overwrite). Peak RSS is the child's
   own (``os.wait4``).
4. A later process: the venv's ``python`` runs a tiny script that stamps
   ``time.perf_counter()`` after ``import numpy``, after importing evsim's engine, before
   and after the first ``evsim.simulate`` on a one-step trace, and after a second call;
   it reports where the compiled code came from and whether numba was imported. On
   Linux ``perf_counter`` is the system-wide monotonic clock, so the stamps are read
   against the parent's stamp taken just before it starts the process: "start to first
   kernel return" includes the interpreter's own start-up.

The child environment drops ``NUMBA_*``, ``PYTHONPATH`` and ``VIRTUAL_ENV`` so that
nothing of the caller's setup (a cache folder, a disabled JIT) leaks in.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: issue 15 item 1 [s]
TARGET_FIRST_PAPER_S = 8.0
TARGET_FIRST_CHECK_S = 3.0
TARGET_LATER_START_S = 0.3

_LATER_PROCESS = """
import time
t_start = time.perf_counter()
import numpy as np
t_numpy = time.perf_counter()
import evsim
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate
t_evsim = time.perf_counter()
veh = evsim.load_vehicle("e2o")
tr = Trace(np.array([0.0, 1.0]), np.array([0.0, 1.0]), None, "one step")
st = RunSettings(params=StepParams(auxiliary_w=veh.auxiliary_w), soc_thresholds=(), repeat=False)
t_before = time.perf_counter()
r = evsim.simulate(veh, tr, st)
t_first = time.perf_counter()
evsim.simulate(veh, tr, st)
t_second = time.perf_counter()
assert r.n_steps == 1, r.n_steps
import json, sys
from evsim.physics import equation
print("@@STAMPS@@" + json.dumps({"start": t_start, "numpy": t_numpy, "evsim": t_evsim,
      "before": t_before, "first": t_first, "second": t_second, "mode": equation.MODE,
      "numba_imported": "numba" in sys.modules}))
"""


def child_env(venv: Path) -> dict[str, str]:
    """The caller's environment without anything that steers numba or Python's path."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("NUMBA_") and k not in ("PYTHONPATH", "VIRTUAL_ENV")
    }
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return env


def timed_run(cmd: list[str], cwd: Path, env: dict[str, str]) -> dict[str, Any]:
    """Wall time (perf_counter around the child), its peak RSS and output, reaping the child with ``os.wait4`` so its own peak RSS is read."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as log:
        p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
        _pid, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        log.seek(0)
        text = log.read().decode(errors="replace")
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} (in {cwd}) exited {p.returncode}:\n{text[-3000:]}")
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024, "output": text}


def later_process(py: Path, cwd: Path, env: dict[str, str]) -> dict[str, float]:
    """A warm process's start to its first kernel return, and the parts of it [s]."""
    t0 = time.perf_counter()
    r = subprocess.run(
        [str(py), "-c", _LATER_PROCESS], cwd=cwd, env=env, capture_output=True, text=True
    )
    if r.returncode != 0:
        raise RuntimeError(f"the later-process script failed:\n{r.stderr[-3000:]}")
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("@@STAMPS@@"))
    s = json.loads(line.removeprefix("@@STAMPS@@"))
    return {
        "start_to_first_kernel_s": s["first"] - t0,
        "interpreter_s": s["start"] - t0,
        "import_numpy_s": s["numpy"] - s["start"],
        "import_evsim_s": s["evsim"] - s["numpy"],
        "vehicle_s": s["before"] - s["evsim"],
        "first_simulate_s": s["first"] - s["before"],
        "second_simulate_s": s["second"] - s["first"],
        "mode": s["mode"],
        "numba_imported": s["numba_imported"],
    }


def _artefacts(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def first_run(keep: bool = False, log=print) -> dict[str, Any]:
    """Clone, fresh venv, ``pip install .``, then the first and later commands (module doc)."""
    scratch = Path(tempfile.mkdtemp(prefix="evsim-first-run-"))
    out: dict[str, Any] = {"scratch": str(scratch)}
    try:
        src, venv = scratch / "src", scratch / "venv"
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        out["head"] = head
        subprocess.run(["git", "clone", "-q", str(ROOT), str(src)], check=True)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        out["venv_s"] = time.perf_counter() - t
        env = child_env(venv)
        log(f"   fresh clone of {head} and a venv ({out['venv_s']:.1f} s); pip install . ...")
        # -v: pip shows the build backend's output, where the hook reports what it compiled
        pip = timed_run([str(venv / "bin" / "pip"), "install", "-v", "."], src, env)
        out["pip_install_s"] = pip["wall_s"]
        lines = pip["output"].splitlines()
        hook = [ln.strip() for ln in lines if "evsim build" in ln]
        out["build_hook"] = hook
        failed = next(
            (i for i, ln in enumerate(lines) if "code failed" in ln or "time failed" in ln), None
        )
        if failed is not None:  # what the hook printed of its failed session (its tail)
            out["build_hook_failure"] = "\n".join(lines[failed : failed + 60])
            log("   the build hook's failure:\n" + out["build_hook_failure"])
        log(
            f"   pip install . {pip['wall_s']:.1f} s; the build hook said: {' | '.join(hook) or '(nothing)'}"
        )
        record = next((venv / "lib").glob("python*/site-packages/evsim-*.dist-info/RECORD"))
        shipped = [ln.split(",")[0] for ln in record.read_text().splitlines()]
        out["shipped_cache_files"] = sum(f.endswith((".nbi", ".nbc")) for f in shipped)
        out["shipped_module"] = [f for f in shipped if f.startswith("evsim/_compiled")]
        log(
            f"   the installed wheel carries {out['shipped_cache_files']} numba cache files and "
            f"{', '.join(out['shipped_module']) or 'no ahead-of-time module'}"
        )
        evsim = str(venv / "bin" / "evsim")
        for label, argv, folder in (
            ("first_check", ["check"], "work1"),
            ("first_paper", ["paper_e2o"], "work1"),
            ("second_check", ["check"], "work2"),
            ("second_paper", ["paper_e2o"], "work2"),
        ):
            cwd = scratch / folder
            cwd.mkdir(exist_ok=True)
            r = timed_run([evsim, *argv], cwd, env)
            out[label] = {"wall_s": r["wall_s"], "peak_rss_mb": r["peak_rss_mb"]}
            if label.endswith("paper"):
                out[label]["files"] = len(_artefacts(cwd))
                # the command's own itemisation: "wrote N file(s) to ... (simulation x s, ...)"
                wrote = [ln for ln in r["output"].splitlines() if ln.startswith("wrote ")]
                out[label]["itemised"] = wrote[-1] if wrote else ""
            log(
                f"   {label.replace('_', ' ')}: evsim {' '.join(argv)} {r['wall_s']:.2f} s, "
                f"{r['peak_rss_mb']:.0f} MB"
            )
            if out[label].get("itemised"):
                log(f"      {out[label]['itemised']}")
        out["later_process"] = [
            later_process(venv / "bin" / "python", scratch, env) for _ in range(3)
        ]
        out["paper_artefacts"] = _artefacts(scratch / "work1")
    finally:
        if not keep:
            shutil.rmtree(scratch, ignore_errors=True)
    return out


def print_first_run(fr: dict[str, Any]) -> None:
    lp = min(fr["later_process"], key=lambda d: d["start_to_first_kernel_s"])
    starts = ", ".join(f"{d['start_to_first_kernel_s']:.2f}" for d in fr["later_process"])
    print(
        f"   later process (venv python, 3 processes: {starts} s; the fastest itemised): "
        f"interpreter {lp['interpreter_s']:.3f} s, import numpy {lp['import_numpy_s']:.3f} s, "
        f"import evsim's engine {lp['import_evsim_s']:.3f} s, bundled vehicle {lp['vehicle_s']:.3f} s, "
        f"first simulate {lp['first_simulate_s']:.3f} s, "
        f"second {lp['second_simulate_s'] * 1e3:.2f} ms; compiled code: {lp['mode']}"
        f"{', numba imported' if lp['numba_imported'] else ', numba never imported'}"
    )
    print(f"   the first paper run wrote {fr['first_paper']['files']} files")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder")
    a = ap.parse_args(argv)
    fr = first_run(keep=a.keep)
    print_first_run(fr)
    if a.keep:
        print(f"   scratch folder kept: {fr['scratch']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
