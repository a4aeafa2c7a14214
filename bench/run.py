"""evsim's benchmark: one command, the figures of issues 8 and 15, FASTSim 3 side by side.

    python bench/run.py              # everything (creates bench/.venv-fastsim on first use)
    python bench/run.py --no-fastsim # evsim only
    python bench/run.py --quick      # fewer repeats and variants (a smoke run)
    python bench/run.py --first-run  # only 8: the first run after install, and the summary
    python bench/run.py --no-first-run  # everything but 8 (it takes 4-6 minutes)
    python bench/run.py --trips [--cv-json FILE]  # also 7: the BMW i3 trips (bench/i3_trips.py)

The run ends with one table: each issue-15 target, the figure measured, met or not.
The machine is shared; its load average is printed at the start and the end, beside
the number of cores, because the figures move with it.

Figures are medians of repeated runs after a warm-up. FASTSim runs in its own
venv (fastsim 3.1.0 pins polars < 2) with RUST_BACKTRACE=0 (with 1 it is
13-19x slower); the value in effect is printed with its figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
FASTSIM_VENV = BENCH / ".venv-fastsim"
FASTSIM_VERSION = "3.1.0"


def median_time(fn, repeats: int, warmup: int = 2, times: list[float] | None = None) -> float:
    """Median of ``repeats`` timed calls after ``warmup`` calls (``times`` receives them all)."""
    for _ in range(warmup):
        fn()
    ts = [] if times is None else times
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def measure_isolated(
    cmd: list[str],
    cwd: Path | None = None,
    env: dict[str, str] | None = None,
    usage: dict[str, float] | None = None,
) -> tuple[float, float, str]:
    """Run ``cmd`` under a tiny wrapper that reports the child's own peak RSS (os.wait4).

    ``usage`` (if given) receives ``cpu_s``: the child's user + system CPU seconds,
    its threads and the processes it forked and reaped included (os.wait4's rusage).
    """
    wrapper = (
        "import os,sys,subprocess,time,json;"
        "t=time.perf_counter();p=subprocess.Popen(sys.argv[1:],stdout=subprocess.PIPE,stderr=subprocess.PIPE);"
        "o,e=b'',b'';import threading;"
        "out=[];th=[threading.Thread(target=lambda s=s,b=b:b.append(s.read())) for s,b in ((p.stdout,out),)];"
        "[x.start() for x in th];err=p.stderr.read();[x.join() for x in th];"
        "_,st,ru=os.wait4(p.pid,0);"
        "sys.stdout.write(json.dumps({'wall':time.perf_counter()-t,'rss_mb':ru.ru_maxrss/1024,'cpu_s':ru.ru_utime+ru.ru_stime,'rc':os.waitstatus_to_exitcode(st),"
        "'out':out[0].decode(),'err':err.decode()[-3000:]}))"
    )
    r = subprocess.run(
        [sys.executable, "-c", wrapper, *cmd],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    d = json.loads(r.stdout)
    if d["rc"] != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({d['rc']}): {d['err']}")
    if usage is not None:
        usage["cpu_s"] = d["cpu_s"]
    return d["wall"], d["rss_mb"], d["out"] + d["err"]


# ----------------------------------------------------------------------------- evsim figures


def single_runs(repeats: int) -> dict[str, dict[str, float]]:
    from evsim.inputs.cycles import constant_speed, load_bundled
    from evsim.inputs.vehicle import load_vehicle
    from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

    veh = load_vehicle("e2o")
    settings = RunSettings(
        params=StepParams(auxiliary_w=veh.auxiliary_w), soc_thresholds=(), repeat=False
    )
    out: dict[str, dict[str, float]] = {}
    for name in ("nedc", "udds", "const3600"):
        cyc = constant_speed(50.0, duration_s=3600.0) if name == "const3600" else load_bundled(name)
        tr = Trace(cyc.time_s, cyc.speed_mps, None, name)
        steps = cyc.n_samples - 1
        t = median_time(lambda tr=tr: simulate(veh, tr, settings), repeats)
        out[name] = {"steps": steps, "time_s": t, "steps_per_s": steps / t}
    return out


def _cycle_runs(veh: object, repeats: int) -> dict[str, dict[str, float]]:
    """One run of ``veh`` on NEDC, UDDS and HWFET, series kept: median and best time, Wh/km."""
    from evsim.inputs.cycles import load_bundled
    from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

    settings = RunSettings(
        params=StepParams(auxiliary_w=veh.auxiliary_w),  # type: ignore[attr-defined]
        soc_thresholds=(),
        repeat=False,
    )
    out = {}
    for name in ("nedc", "udds", "hwfet"):
        cyc = load_bundled(name)
        tr = Trace(cyc.time_s, cyc.speed_mps, None, name)
        res = simulate(veh, tr, settings)  # type: ignore[arg-type]
        ts: list[float] = []
        t = median_time(lambda tr=tr: simulate(veh, tr, settings), repeats, times=ts)  # type: ignore[arg-type]
        out[name] = {
            "steps": cyc.n_samples - 1,
            "time_s": t,
            "time_min_s": min(ts),
            "wh_per_km": res.energy_wh_per_km("terminal"),
        }
    return out


_CYCLE_RUNS = """
import json, sys
sys.path.insert(0, @BENCH@)
from run import _cycle_runs
from evsim.inputs.vehicle import load_vehicle
print(json.dumps(_cycle_runs(load_vehicle(@VEHICLE@), @REPEATS@)))
"""


def fresh_cycle_runs(vehicle: str, repeats: int, processes: int = 2) -> dict[str, object]:
    """:func:`_cycle_runs` of ``vehicle`` in ``processes`` fresh processes, the faster one kept.

    The rule FASTSim's side gets (:func:`fastsim_figures` runs twice, the
    process with the faster UDDS is compared): this VM draws one of two speed
    modes per process (bench/FASTSIM.md), so one process per side compares the
    draw as much as the code. Returns the kept figures (``"cycles"``) and each
    process's UDDS median (``"udds_s"``, in the order run).
    """
    code = (
        _CYCLE_RUNS.replace("@BENCH@", repr(str(BENCH)))
        .replace("@VEHICLE@", repr(vehicle))
        .replace("@REPEATS@", repr(repeats))
    )
    runs = []
    for _ in range(processes):
        _wall, _rss, out = measure_isolated([sys.executable, "-c", code], cwd=ROOT)
        runs.append(json.loads(next(ln for ln in out.splitlines() if ln.startswith("{"))))
    kept = min(runs, key=lambda r: r["udds"]["time_s"])
    return {"cycles": kept, "udds_s": [r["udds"]["time_s"] for r in runs]}


def _ms(seconds: list[float]) -> str:
    return ", ".join(f"{x * 1e3:.2f}" for x in seconds)


def paper_range_runs(repeats: int) -> dict[str, float]:
    from evsim.inputs.scenario import load_scenario
    from evsim.runs.runner import _VehicleCache, run_one

    sc = load_scenario(ROOT / "scenarios" / "paper_e2o.toml")
    cache = _VehicleCache(sc)
    out = {}
    for spec in sc.runs:
        out[spec.id] = median_time(
            lambda spec=spec: run_one(sc, spec, cache), max(3, repeats // 4), warmup=1
        )
    return out


def batch_throughput(n_variants: int) -> dict[str, float]:
    """A grid of e2o variants (mass x drag x gear ratio) on NEDC to SOC 0.2 and 0, in a fresh process.

    Two throughputs: kernel cells (variant x step evaluated: one lap each,
    the threshold lap is solved without stepping through the others) and the
    engine steps those ranges stand for (what a stepping simulator such as
    FASTSim has to run to reach the same thresholds).
    """
    code = f"""
import json, time
import numpy as np
from evsim.sim.batch import run_batch
from evsim.inputs.cycles import load_bundled
from evsim.sim.engine import RunSettings, StepParams, Trace
from evsim.inputs.vehicle import load_vehicle
n = {n_variants}
k = int(round(n ** (1 / 3)))
while k ** 3 < n:
    k += 1
m, cd, i = np.meshgrid(np.linspace(900, 1300, k), np.linspace(0.25, 0.4, k), np.linspace(7, 11, k), indexing="ij")
table = {{"vehicle.mass_kg": m.ravel()[:n], "vehicle.drag_coefficient": cd.ravel()[:n], "drivetrain.gear_ratio": i.ravel()[:n]}}
veh = load_vehicle("e2o")
c = load_bundled("nedc")
tr = Trace(c.time_s, c.speed_mps, None, "nedc")
st = RunSettings(params=StepParams(auxiliary_w=veh.auxiliary_w), soc_thresholds=(0.2, 0.0), keep_series=False)
import evsim.sim.kernel  # numba's start-up, once per process: measured on its own (figure 0)
stats = {{}}
t0 = time.perf_counter()
df = run_batch(table, tr, st, vehicle=veh, stats=stats, progress=False)
el = time.perf_counter() - t0
assert df.height == n
print(json.dumps({{"time_s": el, "cells_per_s": stats["cells"] / el, "variant_steps_per_s": stats["steps"] / el,
                  "cells": stats["cells"], "steps": stats["steps"]}}))
"""
    wall, rss, out = measure_isolated([sys.executable, "-c", code], cwd=ROOT)
    d = json.loads(next(ln for ln in out.splitlines() if ln.startswith("{")))
    d["peak_rss_mb"] = rss
    d["wall_s"] = wall
    return d


def end_to_end() -> dict[str, object]:
    out_dir = Path(tempfile.mkdtemp(prefix="evsim-bench-"))
    cmd = [
        sys.executable,
        "-m",
        "evsim",
        str(ROOT / "scenarios" / "paper_e2o.toml"),
        "--out",
        str(out_dir),
    ]
    usage: dict[str, float] = {}
    try:
        wall, rss, text = measure_isolated(cmd, cwd=out_dir, usage=usage)
        line = [ln for ln in text.splitlines() if ln.startswith("wrote ")]
        sizes = {p.name: p.stat().st_size for p in out_dir.iterdir() if p.is_file()}
    finally:  # about 80 MB (the recording): not left in /tmp on every bench run
        shutil.rmtree(out_dir, ignore_errors=True)
    return {
        "wall_s": wall,
        "cpu_s": usage["cpu_s"],
        "peak_rss_mb": rss,
        "summary": line[-1] if line else "",
        "sizes": sizes,
    }


LONG_STEPS = 864_000


def long_trace() -> tuple[np.ndarray, np.ndarray]:
    """A day of driving: the IDC repeated at 10 Hz with its stops (bounded, realistic accelerations)."""
    from evsim.inputs.cycles import load_bundled

    t = np.arange(LONG_STEPS + 1) * 0.1
    c = load_bundled("idc")
    return t, np.interp(t % c.duration_s, c.time_s, c.speed_mps)


_LONG_RUN = """
import json, sys, time
sys.path.insert(0, @BENCH@)
from run import LONG_STEPS, long_trace
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate
from evsim.inputs.vehicle import load_vehicle
veh = load_vehicle(@VEHICLE@, {"battery.capacity_ah": @CAPACITY@})  # a pack that lasts the day
t, v = long_trace()
tr = Trace(t, v, None, "24h")
aux = @AUX@
aux = veh.auxiliary_w if aux is None else aux
import evsim.sim.kernel  # numba's start-up, once per process: measured on its own (figure 0)
t0 = time.perf_counter()
r = simulate(veh, tr, RunSettings(params=StepParams(auxiliary_w=aux), soc_thresholds=(), repeat=False))
el = time.perf_counter() - t0
assert r.n_steps == LONG_STEPS, (r.n_steps, r.stop_reason)
balance = abs(r.cell_energy_j - sum(r.totals_j.values())) / abs(r.cell_energy_j)
print(json.dumps({"steps": r.n_steps, "time_s": el, "steps_per_s": r.n_steps / el, "balance_rel": balance}))
"""


def long_input(
    vehicle: str = "e2o", capacity_ah: float = 10000.0, aux_w: float | None = 350.0
) -> dict:
    """One run of the day-long input in a fresh process (peak RSS is the run's);
    ``aux_w=None``: the vehicle's own auxiliary load."""
    code = (
        _LONG_RUN.replace("@BENCH@", repr(str(BENCH)))
        .replace("@VEHICLE@", repr(vehicle))
        .replace("@CAPACITY@", repr(capacity_ah))
        .replace("@AUX@", repr(aux_w))
    )
    _wall, rss, out = measure_isolated([sys.executable, "-c", code], cwd=ROOT)
    d = json.loads(next(ln for ln in out.splitlines() if ln.startswith("{")))
    d["peak_rss_mb"] = rss
    return d


def outputs_separately() -> dict[str, float]:
    """The paper scenario's recording, HTML and PDF, each timed on its own (a fresh process)."""
    code = f"""
import json, tempfile, time
from pathlib import Path
from evsim.inputs.scenario import load_scenario
from evsim.pipeline import run_scenario
from evsim.output.recording import load_rerun, write_recording
from evsim.output.report import render_report
sr = run_scenario(load_scenario({str(ROOT / "scenarios" / "paper_e2o.toml")!r}))
load_rerun()
out = Path(tempfile.mkdtemp(prefix="evsim-bench-out-"))
import atexit, shutil
atexit.register(shutil.rmtree, out, True)  # about 80 MB: not left in /tmp
t = time.perf_counter()
write_recording(sr, out / "recording.rrd")
rec = time.perf_counter() - t
html = render_report(sr, out / "report.html", None)
pdf = render_report(sr, None, out / "report.pdf")
print(json.dumps({{"recording_s": rec, "figures_s": html["figures"], "html_s": html["html"],
                  "pdf_s": pdf["pdf"], "html_total_s": html["total"], "pdf_total_s": pdf["total"],
                  "sizes_mb": {{p.name: p.stat().st_size / 1e6 for p in out.iterdir()}}}}))
"""
    _wall, _rss, out = measure_isolated([sys.executable, "-c", code], cwd=ROOT)
    return json.loads(next(ln for ln in out.splitlines() if ln.startswith("{")))


def ensure_ahead_of_time() -> None:
    """Measure what an install runs: build this tree's ahead-of-time module as ``pip install .``
    does (hatch_build.py), unless it has a current one (an editable checkout has none)."""
    probe = "from evsim.physics import equation as e; print(e.MODE)"
    env = {k: v for k, v in os.environ.items() if k not in ("EVSIM_JIT", "NUMBA_DISABLE_JIT")}
    mode = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    if mode == "aot":
        return
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "evsim.sim.aot"], cwd=ROOT, env={**env, "EVSIM_JIT": "1"}, check=True
    )
    print(
        f"   (built the ahead-of-time module as pip install . does: {time.perf_counter() - t:.0f} s)"
    )


def compiled_startup() -> dict[str, float]:
    """A fresh process's cost of the compiled kernel: numpy, then the kernel module (the
    ahead-of-time module, or numba and its cache), and where the code came from."""
    code = (
        "import time,json,sys;t=time.perf_counter();import numpy;t1=time.perf_counter();"
        "import evsim.sim.kernel;t2=time.perf_counter();"
        "from evsim.physics import equation as e;"
        "print(json.dumps({'numpy_s':t1-t,'load_s':t2-t1,'mode':e.MODE,"
        "'why':e.COMPILED_CODE,'numba':'numba' in sys.modules}))"
    )
    _wall, rss, out = measure_isolated([sys.executable, "-c", code], cwd=ROOT)
    d = json.loads(next(ln for ln in out.splitlines() if ln.startswith("{")))
    d["peak_rss_mb"] = rss
    return d


def state_battery_runs(repeats: int) -> dict[str, object]:
    """One run of the BMW i3 preset (OCV over SOC, resistance over temperature, the charge
    limit: the state-dependent battery of the i3 issue) on NEDC, UDDS and HWFET, series kept
    (:func:`fresh_cycle_runs`)."""
    return fresh_cycle_runs("bmw_i3_60ah", repeats)


def i3_trips_time(repeats: int = 5) -> dict[str, object]:
    """The 20 development trips of the i3, simulation only (bench/i3_trips.py's timing)."""
    sys.path.insert(0, str(BENCH))
    import i3_trips

    return i3_trips.time_evsim(i3_trips.evsim_runs(), repeats)


# ----------------------------------------------------------------------------- FASTSim


def ensure_fastsim() -> Path:
    py = FASTSIM_VENV / "bin" / "python"
    if not py.exists():
        print(
            f"creating {FASTSIM_VENV} with fastsim=={FASTSIM_VERSION} (once) ...", file=sys.stderr
        )
        subprocess.run([sys.executable, "-m", "venv", str(FASTSIM_VENV)], check=True)
        subprocess.run(
            [str(py), "-m", "pip", "install", "-q", f"fastsim=={FASTSIM_VERSION}"], check=True
        )
    return py


def fastsim_figures(repeats: int, batch: int) -> dict[str, object]:
    py = ensure_fastsim()
    env = {k: v for k, v in os.environ.items()}
    env["RUST_BACKTRACE"] = "0"
    env["RUST_LIB_BACKTRACE"] = "0"
    cmd = [
        str(py),
        str(BENCH / "fastsim_peer.py"),
        "--repeats",
        str(repeats),
        "--json",
        "--batch",
        str(batch),
    ]
    for c in ("nedc", "udds", "hwfet"):
        cmd += ["--cycle", str(ROOT / "cycles" / f"{c}.csv")]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(r.stdout)


def fastsim_long() -> dict[str, float]:
    """FASTSim on the day-long input (history kept), in a process of its own."""
    py = ensure_fastsim()
    env = {**os.environ, "RUST_BACKTRACE": "0", "RUST_LIB_BACKTRACE": "0"}
    t, v = long_trace()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "day10hz.csv"
        rows = "\n".join(f"{a:.1f},{b:.9f}" for a, b in zip(t, v * 3.6, strict=True))
        path.write_text("time_s,speed_kmh\n" + rows + "\n")
        cmd = [str(py), str(BENCH / "fastsim_peer.py"), "--json", "--long", str(path)]
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(r.stdout)["long"]


# ----------------------------------------------------------------------------- issue 15 targets

#: issue 15: the ratio targets (evsim over FASTSim)
TARGET_BATCH_RATIO = 30.0
TARGET_STATE_BATTERY_RATIO = 5.0
TARGET_E2E_S = 3.0
TARGET_E2E_RSS_MB = 1024.0
#: rounds of section 6: one process of each side per round (see there)
FASTSIM_ROUNDS = 3


def _row(figure: str, target: str, value: float | None, fmt: str, ok: bool | None, note: str = ""):
    measured = "not measured" if value is None else format(value, fmt) + note
    met = "-" if value is None or ok is None else ("yes" if ok else "NO")
    return (figure, target, measured, met)


def summary_rows(f: dict[str, object]) -> list[tuple[str, str, str, str]]:
    """(figure, target, measured, met) for each issue-15 target; ``f`` holds what was measured
    (a missing key: "not measured", e.g. FASTSim skipped or --quick)."""
    from first_run import TARGET_FIRST_CHECK_S, TARGET_FIRST_PAPER_S, TARGET_LATER_START_S

    def le(key: str, bound: float) -> bool | None:
        return None if f.get(key) is None else f[key] <= bound

    def ge(key: str, bound: float) -> bool | None:
        return None if f.get(key) is None else f[key] >= bound

    rows = [
        _row(
            "1 first `evsim paper_e2o` after pip install (fresh venv, wall)",
            f"<= {TARGET_FIRST_PAPER_S:g} s",
            f.get("first_paper_s"),
            ".2f",
            le("first_paper_s", TARGET_FIRST_PAPER_S),
            " s",
        ),
        _row(
            "1 first `evsim check` after pip install (wall)",
            f"<= {TARGET_FIRST_CHECK_S:g} s",
            f.get("first_check_s"),
            ".2f",
            le("first_check_s", TARGET_FIRST_CHECK_S),
            " s",
        ),
        _row(
            "1 later process: start to first kernel return (median of 3)",
            f"<= {TARGET_LATER_START_S:g} s",
            f.get("later_start_s"),
            ".2f",
            le("later_start_s", TARGET_LATER_START_S),
            " s",
        ),
        _row(
            "2 paper scenario end to end, warm, all artefacts (wall)",
            f"<= {TARGET_E2E_S:g} s",
            f.get("e2e_s"),
            ".2f",
            le("e2e_s", TARGET_E2E_S),
            " s"
            if f.get("e2e_cpu_s") is None
            else f" s (CPU {f['e2e_cpu_s']:.1f} s over {f.get('cores', 1)} cores)",
        ),
        _row(
            "2 its peak RSS",
            "< 1 GB",
            f.get("e2e_rss_mb"),
            ".0f",
            None if f.get("e2e_rss_mb") is None else f["e2e_rss_mb"] < TARGET_E2E_RSS_MB,
            " MB",
        ),
    ]
    for n in (10_000, 100_000):
        k = f"batch_cells_ratio_{n}"
        rows.append(
            _row(
                f"3 batch kernel cells/s over FASTSim's loop, {n:,} variants",
                f">= {TARGET_BATCH_RATIO:g}x",
                f.get(k),
                ".1f",
                ge(k, TARGET_BATCH_RATIO),
                "x",
            )
        )
    for c in ("nedc", "udds", "hwfet"):
        k = f"state_battery_ratio_{c}"
        rows.append(
            _row(
                f"4 one {c.upper()} run, i3 state-dependent battery, vs FASTSim",
                f">= {TARGET_STATE_BATTERY_RATIO:g}x faster",
                f.get(k),
                ".2f",
                ge(k, TARGET_STATE_BATTERY_RATIO),
                "x",
            )
        )
    rows.append(
        _row(
            "4 the i3's 20 development trips, simulation only (series kept)",
            "< 1 s",
            f.get("i3_trips_s"),
            ".2f",
            None if f.get("i3_trips_s") is None else f["i3_trips_s"] < 1.0,
            " s",
        )
    )
    return rows


def print_summary(f: dict[str, object]) -> None:
    rows = [("figure", "target", "measured", "met"), *summary_rows(f)]
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    print("\nissue 15 targets")
    for i, r in enumerate(rows):
        print("   " + "  ".join(x.ljust(w[j]) for j, x in enumerate(r)).rstrip())
        if i == 0:
            print("   " + "  ".join("-" * n for n in w))


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


# ----------------------------------------------------------------------------- report


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-fastsim", action="store_true")
    ap.add_argument("--first-run", action="store_true", help="only 8 (fresh venv) and the summary")
    ap.add_argument("--no-first-run", action="store_true", help="everything but 8")
    ap.add_argument("--trips", action="store_true", help="also the BMW i3 trips (minutes)")
    ap.add_argument("--cv-json", help="with --trips: tools/fit_bmw_i3.py --json output to use")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(BENCH))
    # every child process imports this tree's evsim, whatever the venv has installed
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p
    )
    repeats = 5 if a.quick else 30
    print(
        f"evsim benchmark on {platform.node()}: {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.machine()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(f"load average (1, 5, 15 min) at the start: {_load()} on {os.cpu_count()} cores")
    print(
        f"RUST_BACKTRACE in this shell: {os.environ.get('RUST_BACKTRACE', '(unset)')} (FASTSim is run with 0)\n"
    )
    figures: dict[str, object] = {}
    if not a.no_first_run:
        first_run_section(figures)
    rc = 0 if a.first_run else _sections(a, repeats, figures)
    print_summary(figures)
    print(f"\nload average (1, 5, 15 min) at the end: {_load()} on {os.cpu_count()} cores")
    return rc


def first_run_section(figures: dict[str, object]) -> None:
    """8. The first run after install: bench/first_run.py (fresh clone, venv, pip install .)."""
    import first_run

    print(
        "8. first run after install: fresh clone of HEAD, fresh venv, pip install . (bench/first_run.py)"
    )
    fr = first_run.first_run()
    first_run.print_first_run(fr)
    figures["first_paper_s"] = fr["first_paper"]["wall_s"]
    figures["first_check_s"] = fr["first_check"]["wall_s"]
    figures["later_start_s"] = statistics.median(
        d["start_to_first_kernel_s"] for d in fr["later_process"]
    )
    figures["first_run"] = fr
    print()


def _sections(a: argparse.Namespace, repeats: int, figures: dict[str, object]) -> int:
    """Sections 0-7 (issue 8's figures and issue 15's items 2-4); ``figures`` gains the targets'."""
    ensure_ahead_of_time()
    cs = compiled_startup()  # also compiles and caches the kernel if nothing is cached yet
    cs = compiled_startup()
    print(
        "0. compiled kernel start-up, once per process (not in the figures below): "
        f"import numpy {cs['numpy_s']:.2f} s, the kernel {cs['load_s']:.2f} s "
        f"({cs['why']}; numba {'imported' if cs['numba'] else 'never imported'}), "
        f"{cs['peak_rss_mb']:.0f} MB\n"
    )
    print("1. one run, full time series kept (e2o, median)")
    single = single_runs(repeats)
    for k, v in single.items():
        print(
            f"   {k:<10} {v['steps']:>7.0f} steps  {v['time_s'] * 1e3:8.3f} ms  {v['steps_per_s'] / 1e6:6.2f} M steps/s"
        )

    print("\n2. range-to-threshold runs of the paper scenario (80 % and 100 % in one run)")
    for k, v in paper_range_runs(repeats).items():
        print(f"   {k:<14} {v * 1e3:8.1f} ms")

    print(
        "\n3. batch throughput of a study (grid of variants on NEDC; two processes per figure, "
        "the faster kept; the ratio to FASTSim is measured beside it, in 6)"
    )
    for n in (200, 2000) if a.quick else (1000, 10_000, 100_000):
        both = [batch_throughput(n) for _ in range(2)]
        b = max(both, key=lambda r: r["cells_per_s"])
        print(
            f"   {n:>7} variants in 2 processes: "
            + ", ".join(f"{r['cells_per_s'] / 1e6:.2f}" for r in both)
            + " M kernel cells/s"
        )
        print(
            f"   {n:>7} variants: {b['time_s']:6.2f} s; {b['cells_per_s'] / 1e6:5.2f} M kernel cells/s, "
            f"{b['variant_steps_per_s'] / 1e6:6.1f} M engine-steps/s equivalent; "
            f"peak RSS {b['peak_rss_mb']:.0f} MB (largest process)"
        )
        single[f"batch_{n}"] = b

    print("\n4. evsim scenarios/paper_e2o.toml end to end")
    e2e = end_to_end()
    figures["e2e_s"], figures["e2e_rss_mb"] = e2e["wall_s"], e2e["peak_rss_mb"]
    cores = os.cpu_count() or 1
    figures["e2e_cpu_s"], figures["cores"] = e2e["cpu_s"], cores
    print(
        f"   wall {e2e['wall_s']:.2f} s, peak RSS {e2e['peak_rss_mb']:.0f} MB; CPU {e2e['cpu_s']:.2f} s "
        f"in all (its processes and threads): on {cores} core(s) no schedule takes less than "
        f"{e2e['cpu_s'] / cores:.2f} s"
    )
    print(f"   {e2e['summary']}")
    for name, size in sorted(e2e["sizes"].items()):
        print(f"   {name:<16} {size / 1e6:7.2f} MB")

    o = outputs_separately()
    sizes = o["sizes_mb"]
    print(
        f"   each alone: recording {o['recording_s']:.2f} s ({sizes['recording.rrd']:.1f} MB); "
        f"HTML {o['html_total_s']:.2f} s ({sizes['report.html']:.2f} MB); "
        f"PDF {o['pdf_total_s']:.2f} s ({sizes['report.pdf']:.2f} MB). Each report draws the "
        f"figures ({o['figures_s']:.2f} s; shared when both are made), then writes the HTML "
        f"({o['html_s']:.2f} s) or compiles the PDF ({o['pdf_s']:.2f} s)"
    )

    print("\n5. 24-hour input at 10 Hz (864,000 steps)")
    li = long_input()
    print(
        f"   {li['time_s']:.2f} s, {li['steps_per_s'] / 1e6:.2f} M steps/s, peak RSS {li['peak_rss_mb']:.0f} MB, "
        f"energy balance {li['balance_rel']:.1e}"
    )

    print("\n5b. the i3's state-dependent battery (issue 15 item 4; evsim side, median)")
    sb_runs = state_battery_runs(repeats)
    sb = sb_runs["cycles"]
    print(f"   in 2 processes, UDDS {_ms(sb_runs['udds_s'])} ms: the faster one is kept")
    for k, v in sb.items():
        print(
            f"   {k:<7}{v['steps']:>6.0f} steps {v['time_s'] * 1e3:8.3f} ms (best {v['time_min_s'] * 1e3:.3f})"
        )
    it = i3_trips_time()
    figures["i3_trips_s"] = it["keep_series"]["median_s"]
    print(
        f"   the 20 development trips ({it['steps']:,} steps), simulation only: "
        f"{it['keep_series']['median_s']:.2f} s series kept, {it['no_series']['median_s']:.2f} s without "
        "(median of 5)"
    )

    if a.no_fastsim:
        return i3_trips_section(a)
    print(
        f"\n6. FASTSim {FASTSIM_VERSION} side by side (same cycles; configured alike: bench/FASTSIM.md)"
    )
    # This VM runs each process in one of two speed modes and drifts between them over minutes
    # (bench/FASTSIM.md), so the two sides of a ratio are measured in the same rounds, one
    # process each per round (FASTSim's; evsim's alike e2o, its i3, its batch), and each side's
    # fastest is compared: the process with the faster UDDS for the runs, the most cells or
    # steps per second for the batch. The same number of draws on both sides, close in time.
    sizes = [int(k.split("_")[1]) for k in single if k.startswith("batch_")]
    rounds = []
    for _ in range(FASTSIM_ROUNDS):
        rounds.append(
            {
                "fastsim": fastsim_figures(repeats, 100 if not a.quick else 20),
                "alike": fresh_cycle_runs(str(BENCH / "e2o_fastsim_alike.toml"), repeats, 1),
                "i3": fresh_cycle_runs("bmw_i3_60ah", repeats, 1),
                "batch": {n: batch_throughput(n) for n in sizes},
            }
        )
    runs = [r["fastsim"] for r in rounds]
    fs = min(runs, key=lambda r: r["cycles"]["udds"]["time_per_run_s"])
    alike = min((r["alike"]["cycles"] for r in rounds), key=lambda c: c["udds"]["time_s"])
    i3 = min((r["i3"]["cycles"] for r in rounds), key=lambda c: c["udds"]["time_s"])
    print(
        f"   FASTSim run with RUST_BACKTRACE={fs.get('rust_backtrace')} (found {fs.get('rust_backtrace_on_entry')!r} on entry)"
    )
    print(
        f"   {FASTSIM_ROUNDS} rounds, one process of each side per round; UDDS per run [ms]: "
        f"FASTSim {_ms([r['cycles']['udds']['time_per_run_s'] for r in runs])}; "
        f"evsim alike e2o {_ms([r['alike']['udds_s'][0] for r in rounds])}; "
        f"evsim i3 {_ms([r['i3']['udds_s'][0] for r in rounds])}: each side's faster is compared"
    )
    print(
        f"   {'cycle':<7}{'evsim ms':>10}{'FASTSim ms':>12}{'speed-up':>10}{'best runs':>18}{'speed-up':>10}"
        f"{'evsim Wh/km':>13}{'FASTSim Wh/km':>15}{'ratio':>9}"
    )
    for c in ("nedc", "udds", "hwfet"):
        f = fs["cycles"][c]
        e = alike[c]
        best = f"{e['time_min_s'] * 1e3:.3f} / {f['time_per_run_min_s'] * 1e3:.3f}"
        print(
            f"   {c:<7}{e['time_s'] * 1e3:>10.3f}{f['time_per_run_s'] * 1e3:>12.3f}{f['time_per_run_s'] / e['time_s']:>9.1f}x"
            f"{best:>18}{f['time_per_run_min_s'] / e['time_min_s']:>9.1f}x"
            f"{e['wh_per_km']:>13.3f}{f['battery_wh_per_km']:>15.3f}{e['wh_per_km'] / f['battery_wh_per_km']:>9.5f}"
        )
    print("   the i3 preset (state-dependent battery) against FASTSim's alike e2o:")
    for c in ("nedc", "udds", "hwfet"):
        ratio = fs["cycles"][c]["time_per_run_s"] / i3[c]["time_s"]
        figures[f"state_battery_ratio_{c}"] = ratio
        print(
            f"   {c:<7} evsim {i3[c]['time_s'] * 1e3:.3f} ms (best {i3[c]['time_min_s'] * 1e3:.3f}), "
            f"FASTSim {fs['cycles'][c]['time_per_run_s'] * 1e3:.3f} ms: {ratio:.2f}x"
        )
    fl = fastsim_long()
    el = long_input(str(BENCH / "e2o_fastsim_alike.toml"), 20000.0, None)
    print(
        f"   864,000-step input, series/history kept: evsim {el['time_s']:.2f} s, "
        f"{el['peak_rss_mb']:.0f} MB; FASTSim {fl['time_s']:.2f} s, {fl['peak_rss_mb']:.0f} MB: "
        f"{fl['time_s'] / el['time_s']:.1f}x faster"
    )
    fb = max(
        (r.get("batch") or {} for r in runs),
        key=lambda b: b.get("no_history", {}).get("steps_per_s", 0),
    )
    if fb:
        # FASTSim's best batch figure: a Python loop keeping no history (it has no batch API)
        fsps = fb["no_history"]["steps_per_s"]
        best = {
            n: max((r["batch"][n] for r in rounds), key=lambda b: b["cells_per_s"]) for n in sizes
        }
        for n in sizes:
            figures[f"batch_cells_ratio_{n}"] = best[n]["cells_per_s"] / fsps
        per_round = "; ".join(
            f"{n:,} variants "
            + ", ".join(f"{r['batch'][n]['cells_per_s'] / 1e6:.2f}" for r in rounds)
            for n in sizes
        )
        print(
            "   FASTSim batch loop per round: "
            + ", ".join(
                f"{(r.get('batch') or {}).get('no_history', {}).get('steps_per_s', 0) / 1e6:.2f}"
                for r in runs
            )
            + f" M steps/s; evsim batch per round [M kernel cells/s]: {per_round}"
        )
        print(
            f"   fastest of each: FASTSim {fsps / 1e6:.2f} M steps/s; evsim batch / FASTSim: "
            + ", ".join(
                f"{best[n]['variant_steps_per_s'] / fsps:.0f}x ({n} variants)" for n in sizes
            )
            + " in engine steps; in kernel cells "
            + ", ".join(f"{best[n]['cells_per_s'] / fsps:.1f}x" for n in sizes)
        )
    return i3_trips_section(a)


def i3_trips_section(a: argparse.Namespace) -> int:
    """7. (``--trips``) the BMW i3 trips: bench/i3_trips.py, which prints and writes its own."""
    if not a.trips:
        return 0
    sys.path.insert(0, str(BENCH))
    import i3_trips

    print("\n7. BMW i3 trips, evsim and FASTSim (bench/i3_trips.py)")
    return i3_trips.main(
        ["--no-fastsim"] * a.no_fastsim + (["--cv-json", a.cv_json] if a.cv_json else [])
    )


if __name__ == "__main__":
    raise SystemExit(main())
