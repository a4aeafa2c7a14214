"""evsim and FASTSim 3.1 on the 20 measured BMW i3 trips: time and per-trip accuracy.

    python bench/i3_trips.py                     # runs tools/fit_bmw_i3.py --json (~4 min)
    python bench/i3_trips.py --cv-json FILE      # CV figures from that file (a --json of it)
    python bench/i3_trips.py --no-fastsim        # evsim only

Benchmark only (issue 13 item 6; issue 15 item 4); evsim never imports this.

1. Timing. ``scenarios/bmw_i3_trips.toml`` is loaded once and its 20 measured-HVAC runs
   are built once (vehicle, trace with the logged channels, settings), as
   ``tools/fit_bmw_i3.py`` builds its calibration cases. After a warm-up, the 20 calls of
   :func:`evsim.sim.engine.simulate` are timed together, with ``keep_series`` on and off,
   median of ``--repeats`` (5). FASTSim is timed the same way in its own venv: the 20
   vehicles and cycles that ``bench/fastsim_trips.py`` builds are captured, and the 20
   ``SimDrive(veh, cyc).run_once()`` calls are timed together (construction included: it
   copies vehicle and cycle, as ``simulate`` sets up its arrays), with history kept
   (``save_interval = 1``) and without (``None``). Neither figure includes reading files,
   the grade filter, or results.
2. Accuracy. evsim's errors are the leave-one-trip-out cross-validated ones of
   ``tools/fit_bmw_i3.py`` (each trip predicted with the drive unknowns fitted on the other
   19), with measured HVAC and with the HVAC model. FASTSim's are its published-data runs
   (``bench/FASTSIM.md``, last section; nothing fitted): its default run, and with
   ``--no-summer-heating`` (the heater signal dropped on all 11 summer trips). Neither is
   quite evsim's heater plausibility rule (``evsim.runs.runner.heater_implausible``),
   which replaces the heater signal only where it exceeds the pack's standstill draw (4
   summer trips), by the heating half of its HVAC model (zero above 19.75 degC, so a few
   tens of Wh at most on these trips; printed per trip). The column "FS rule" is the
   counterpart: ``--no-summer-heating`` on the trips evsim flags, the default on the rest.
   Every column is against the same measurement, the log's int U I dt (evsim's
   ``runs[].measured.energy_wh``); ``fastsim_trips.py``'s own ``deviation_pct`` uses
   ``trips.csv`` (the trips where the two differ by > 0.5 % are named).
3. ``bench/results_i3_trips.json`` receives every figure, with a provenance record.

Error = simulated / measured pack energy - 1 [%], discharge positive, both simulators at
the pack terminals.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
SCENARIO = ROOT / "scenarios" / "bmw_i3_trips.toml"
PRESET = ROOT / "evsim" / "data" / "vehicles" / "bmw_i3_60ah.toml"
FIT_TOOL = ROOT / "tools" / "fit_bmw_i3.py"
FASTSIM_PY = BENCH / ".venv-fastsim" / "bin" / "python"
OUT_JSON = BENCH / "results_i3_trips.json"

#: issue 15 item 4: the 20 trips, simulation only
TIME_TARGET_S = 1.0
#: issue 13: (column, statistic) -> bound
TARGETS = {
    ("evsim_measured_hvac", "mean_abs_pct"): 4.0,
    ("evsim_measured_hvac", "median_abs_pct"): 3.0,
    ("evsim_model_hvac", "mean_abs_pct"): 8.0,
}
SOC_TARGET_POINTS = 2.0  # end SOC within 2 points on the median trip
#: evsim's measured energy (from the log) and FASTSim's (trips.csv) may differ by this share
MEASURED_AGREE = 0.005

COLUMNS = (
    ("evsim_measured_hvac", "evsim CV, measured HVAC"),
    ("evsim_model_hvac", "evsim CV, HVAC model"),
    ("fastsim_default", "FASTSim, default"),
    ("fastsim_no_summer_heating", "FASTSim, --no-summer-heating"),
    ("fastsim_evsim_rule", "FASTSim, evsim's heater rule"),
)


# ----------------------------------------------------------------------------- evsim


def evsim_runs() -> list[dict[str, Any]]:
    """The scenario's measured-HVAC runs, built once: id, vehicle, trace, settings, km, note."""
    # lazy: the evsim imports only when the benchmark runs (bench/run.py imports this module)
    import numpy as np

    from evsim.inputs.scenario import load_scenario
    from evsim.runs.runner import preflight, prepare_run, run_one
    from evsim.sim.engine import simulate

    sc = load_scenario(SCENARIO)
    vehicles = preflight(sc)
    runs = []
    for spec in sc.runs:
        if spec.hvac != "measured":
            continue
        o = run_one(sc, replace(spec, record=False), vehicles)
        cyc = o.cycle
        p = prepare_run(sc, spec, vehicles)  # exactly what run_one ran
        trace, settings = p.trace, p.settings
        again = simulate(p.veh, trace, replace(settings, keep_series=False))
        if abs(again.terminal_energy_j - o.result.terminal_energy_j) > 1e-9 * abs(
            o.result.terminal_energy_j
        ):
            raise RuntimeError(f"{spec.id}: the rebuilt run does not reproduce run_one's energy")
        s = o.summary()
        heater_wh = None
        if o.hvac_note is not None:
            # what evsim gives the heater instead of its log: HVAC channel - logged aircon,
            # each sample held over the step that starts at it [Wh]
            ac = cyc.measured.at("aircon_power_w", cyc.time_s)
            ac = np.where(np.isfinite(ac), np.maximum(ac, 0.0), 0.0)
            heater = trace.channels[:, 0] - ac
            heater_wh = float(np.sum(heater[:-1] * np.diff(cyc.time_s)) / 3600.0)
        runs.append(
            {
                "trip": spec.id,
                "vehicle": o.vehicle,
                "trace": trace,
                "settings": settings,
                "steps": int(cyc.time_s.size - 1),
                "distance_km": s["measured"]["distance_km"],
                "hvac_note": o.hvac_note,
                "modelled_heater_wh": heater_wh,
            }
        )
    return runs


def time_evsim(runs: list[dict[str, Any]], repeats: int) -> dict[str, Any]:
    """Median time of the 20 ``simulate`` calls together, series kept and not."""
    from evsim.sim.engine import simulate  # lazy: see evsim_runs

    out: dict[str, Any] = {"trips": len(runs), "steps": sum(r["steps"] for r in runs)}
    for keep in (True, False):
        jobs = [(r["vehicle"], r["trace"], replace(r["settings"], keep_series=keep)) for r in runs]

        def once(jobs=jobs) -> list[Any]:
            return [simulate(v, t, s) for v, t, s in jobs]

        once()  # warm-up (numba's cached code, first-touch of the arrays)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            once()
            times.append(time.perf_counter() - t0)
        out["keep_series" if keep else "no_series"] = {
            "median_s": statistics.median(times),
            "min_s": min(times),
            "times_s": times,
        }
    return out


def cv_figures(cv_json: Path | None) -> dict[str, Any]:
    """``tools/fit_bmw_i3.py --json``'s figures: read from ``cv_json`` or produced now."""
    if cv_json is not None:
        doc = json.loads(cv_json.read_text(encoding="utf-8"))
        mtime = cv_json.stat().st_mtime
        src = {"from": str(cv_json), "produced": "earlier (--cv-json)"}
        if PRESET.stat().st_mtime > mtime:
            src["warning"] = f"{PRESET.name} is newer than {cv_json}: the CV may be stale"
    else:
        with tempfile.TemporaryDirectory(prefix="evsim-i3-cv-") as tmp:
            path = Path(tmp) / "cv.json"
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, str(FIT_TOOL), "--json", str(path)],
                cwd=ROOT,
                check=True,
                capture_output=True,
                text=True,
            )
            doc = json.loads(path.read_text(encoding="utf-8"))
            src = {
                "from": f"{FIT_TOOL.relative_to(ROOT)} --json (a temporary file)",
                "produced": "now",
                "wall_s": time.perf_counter() - t0,
            }
    if "cv_rows" not in doc:
        raise ValueError(f"{src['from']}: no cv_rows (was it run with --no-cv?)")
    doc["source"] = src
    return doc


# ----------------------------------------------------------------------------- FASTSim

# Runs in the FASTSim venv: bench/fastsim_trips.py's main() as is (its table and --json),
# with its SimDrive constructor wrapped to keep the 20 (vehicle, cycle) pairs it builds;
# those are then timed as evsim's runs are.
_FASTSIM_TIMER = """
import json, statistics, sys, time
sys.path.insert(0, @BENCH@)
import fastsim
import fastsim_trips as ft

pairs = []

class _Capture:
    def __getattr__(self, name):
        return getattr(fastsim, name)

    def SimDrive(self, veh, cyc):
        pairs.append((veh, cyc))
        return fastsim.SimDrive(veh, cyc)

ft.fastsim = _Capture()
t0 = time.perf_counter()
rc = ft.main(@ARGV@)
wall = time.perf_counter() - t0
if rc:
    sys.exit(rc)
timing = {"trips": len(pairs), "script_wall_s": wall, "energy_wh": []}
for veh, cyc in pairs:  # the captured pairs reproduce the reported energies (checked)
    sd = fastsim.SimDrive(veh, cyc)
    sd.run_once()
    res = sd.to_dict()["veh"]["pt_type"]["BEV"]["res"]["state"]
    timing["energy_wh"].append(res["energy_out_electrical_joules"] / 3600.0)
for label, interval in (("history_kept", 1), ("no_history", None)):
    jobs = []
    for veh, cyc in pairs:
        v = veh.copy()
        v.set_save_interval(interval)
        jobs.append((v, cyc))
    def once():
        for v, c in jobs:
            fastsim.SimDrive(v, c).run_once()
    once()  # warm-up
    times = []
    for _ in range(@REPEATS@):
        t = time.perf_counter()
        once()
        times.append(time.perf_counter() - t)
    timing[label] = {"median_s": statistics.median(times), "min_s": min(times), "times_s": times}
print("@@TIMING@@" + json.dumps(timing))
"""


def fastsim_side(no_summer_heating: bool, repeats: int) -> dict[str, Any]:
    """``bench/fastsim_trips.py``'s JSON report, plus its 20 runs timed (``timing``)."""
    with tempfile.TemporaryDirectory(prefix="evsim-i3-fs-") as tmp:
        path = Path(tmp) / "rows.json"
        argv = ["--json", str(path)] + (["--no-summer-heating"] if no_summer_heating else [])
        code = (
            _FASTSIM_TIMER.replace("@BENCH@", repr(str(BENCH)))
            .replace("@ARGV@", repr(argv))
            .replace("@REPEATS@", str(repeats))
        )
        env = {**os.environ, "RUST_BACKTRACE": "0", "RUST_LIB_BACKTRACE": "0"}
        r = subprocess.run(
            [str(FASTSIM_PY), "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
        )
        if r.returncode != 0:
            raise RuntimeError(
                f"bench/fastsim_trips.py {' '.join(argv)} failed: {r.stderr[-2000:]}"
            )
        doc = json.loads(path.read_text(encoding="utf-8"))
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("@@TIMING@@"))
    doc["timing"] = json.loads(line.removeprefix("@@TIMING@@"))
    reported = [x.get("fastsim_energy_wh") for x in doc["rows"]]
    timed = doc["timing"].pop("energy_wh")
    if len(timed) != len(reported) or any(
        r is None or abs(t - r) > 1e-6 * max(1.0, abs(r))
        for t, r in zip(timed, reported, strict=False)
    ):
        raise RuntimeError(
            f"the timed FASTSim runs do not reproduce the reported energies: {timed} vs {reported}"
        )
    return doc


# ----------------------------------------------------------------------------- table


def _trip_key(name: str) -> str:
    """``TripA03`` (FASTSim's file stem) and ``A03`` (evsim's run id) -> ``A03``."""
    return name.removeprefix("Trip")


def column_stats(rows: list[dict[str, Any]], col: str) -> dict[str, Any]:
    """mean |error|, median |error|, mean error and worst, over all trips and per season."""

    def one(sel: list[dict[str, Any]]) -> dict[str, Any] | None:
        vals = [(r["trip"], r[col]) for r in sel if r.get(col) is not None]
        if not vals:
            return None
        a = [abs(v) for _, v in vals]
        worst = max(vals, key=lambda kv: abs(kv[1]))
        return {
            "trips": len(vals),
            "mean_abs_pct": statistics.fmean(a),
            "median_abs_pct": statistics.median(a),
            "mean_pct": statistics.fmean(v for _, v in vals),
            "worst_pct": worst[1],
            "worst_trip": worst[0],
        }

    return {
        "all": one(rows),
        "summer": one([r for r in rows if r["season"] == "summer"]),
        "winter": one([r for r in rows if r["season"] == "winter"]),
    }


def build_rows(
    runs: list[dict[str, Any]], cv: dict[str, Any], fastsim: dict[str, dict[str, Any]]
) -> list[dict[str, Any]]:
    km = {r["trip"]: r["distance_km"] for r in runs}
    notes = {r["trip"]: r["hvac_note"] for r in runs}
    heater_wh = {r["trip"]: r["modelled_heater_wh"] for r in runs if r["hvac_note"]}
    fs = {label: {_trip_key(x["trip"]): x for x in doc["rows"]} for label, doc in fastsim.items()}
    rows = []
    for c in cv["cv_rows"]:
        k = c["trip"]
        row = {
            "trip": k,
            "season": c["season"],
            "distance_km": km.get(k),
            "measured_wh": c["measured_wh"],
            "evsim_measured_hvac": c["cv_err_pct_measured_hvac"],
            "evsim_model_hvac": c["cv_err_pct_model_hvac"],
            "evsim_soc_points": c.get("cv_soc_points"),
            "evsim_heater_replaced": notes.get(k) is not None,
        }
        for label, by in fs.items():
            x = by.get(k) or {}
            e = x.get("fastsim_energy_wh")
            # against the same measurement as evsim's columns: the log's int U I dt
            # (fastsim_trips.py's own deviation_pct uses trips.csv, kept in its JSON)
            row[label] = None if e is None else (e / c["measured_wh"] - 1.0) * 100.0
            table_wh = x.get("energy_wh_measured")
            if table_wh and abs(table_wh / c["measured_wh"] - 1.0) > MEASURED_AGREE:
                row["trips_csv_wh"] = table_wh
        if fs:
            row["fastsim_evsim_rule"] = row[
                "fastsim_no_summer_heating" if row["evsim_heater_replaced"] else "fastsim_default"
            ]
        row["evsim_modelled_heater_wh"] = heater_wh.get(k)
        rows.append(row)
    return rows


def _fmt(x: float | None, spec: str = "+7.1f") -> str:
    return f"{x:{spec}}" if x is not None else f"{'-':>7}"


def print_report(doc: dict[str, Any]) -> None:
    t = doc["timing"]
    ev = t["evsim"]
    print(
        f"BMW i3 trips: {ev['trips']} measured-HVAC runs of {SCENARIO.relative_to(ROOT)}, "
        f"{ev['steps']} steps"
    )
    print(f"{doc['provenance']['line']}\n")
    print(
        f"1. timing, simulation only (all {ev['trips']} trips together, median of "
        f"{len(ev['keep_series']['times_s'])}; target < {TIME_TARGET_S:.0f} s, issue 15 item 4)"
    )
    for key, label in (("keep_series", "keep_series=True "), ("no_series", "keep_series=False")):
        m = ev[key]["median_s"]
        ok = "meets" if m < TIME_TARGET_S else "MISSES"
        print(
            f"   evsim   {label}   {m * 1e3:8.1f} ms  (best {ev[key]['min_s'] * 1e3:.1f} ms; "
            f"{ok} the {TIME_TARGET_S:.0f} s target)"
        )
    fst = t.get("fastsim")
    if fst:
        for key, label in (
            ("history_kept", "history kept     "),
            ("no_history", "no history       "),
        ):
            m = fst[key]["median_s"]
            print(
                f"   FASTSim {label}   {m * 1e3:8.1f} ms  (best {fst[key]['min_s'] * 1e3:.1f} ms; "
                f"{m / ev['keep_series' if key == 'history_kept' else 'no_series']['median_s']:.1f}x "
                "evsim's)"
            )
        print(
            f"   (FASTSim: SimDrive(veh, cyc).run_once() per trip; its whole script, files, "
            f"grade and results included, took {fst['script_wall_s']:.2f} s)"
        )
    src = doc["cv_source"]
    print(
        f"\n2. pack energy error per trip [%] (simulated / measured - 1). evsim: leave-one-"
        f"trip-out CV from {src['from']}, produced {src['produced']}"
        + (f" in {src['wall_s']:.0f} s" if "wall_s" in src else "")
    )
    if "warning" in src:
        print(f"   WARNING: {src['warning']}")
    print(
        "   measured = the log's int U I dt (evsim's runs[].measured.energy_wh), in every column.\n"
        "   ev meas / ev model: evsim held out, measured HVAC / HVAC model. SOC pt: evsim's end\n"
        "   SOC error (measured HVAC, held out). FASTSim (published i3 data, nothing fitted;\n"
        "   bench/FASTSIM.md): FS dflt its default run; FS noSH with --no-summer-heating (no\n"
        "   heater on any summer trip); FS rule, the counterpart of evsim's heater rule: noSH\n"
        "   on the trips whose heater signal evsim replaces by its HVAC model, dflt on the\n"
        "   others (FASTSim then lacks only the modelled heater Wh shown on those rows)"
    )
    cols = [c for c in COLUMNS if c[0] in doc["stats"]]
    hdr = f"   {'trip':<6}{'season':<8}{'km':>7}{'meas Wh':>9}"
    short = {
        "evsim_measured_hvac": "ev meas",
        "evsim_model_hvac": "ev model",
        "fastsim_default": "FS dflt",
        "fastsim_no_summer_heating": "FS noSH",
        "fastsim_evsim_rule": "FS rule",
    }
    hdr += "".join(f"{short[c]:>10}" for c, _ in cols) + f"{'SOC pt':>8}"
    print(hdr)
    for r in doc["rows"]:
        line = (
            f"   {r['trip']:<6}{r['season']:<8}{_fmt(r['distance_km'], '7.2f')}"
            f"{r['measured_wh']:>9.0f}"
        )
        line += "".join(f"   {_fmt(r[c])}" for c, _ in cols)
        line += f" {_fmt(r['evsim_soc_points'], '+7.2f')}"
        if r["evsim_heater_replaced"]:
            line += f"  heater replaced by the model ({r['evsim_modelled_heater_wh']:.0f} Wh)"
        print(line)
    print(f"   {'-' * (len(hdr) - 3)}")
    for stat, label in (
        ("mean_abs_pct", "mean |err|"),
        ("median_abs_pct", "median |err|"),
        ("worst_pct", "worst"),
    ):
        for season in ("all", "summer", "winter"):
            cells = []
            for c, _ in cols:
                s = doc["stats"][c][season]
                cells.append(
                    f"   {_fmt(None if s is None else s[stat], '7.1f' if stat != 'worst_pct' else '+7.1f')}"
                )
            goals = [
                f"{short[c]} <= {bound:.0f}"
                for (c, st), bound in TARGETS.items()
                if st == stat and season == "all" and c in doc["stats"]
            ]
            note = f"   target (issue 13): {', '.join(goals)}" if goals else ""
            print(f"   {label + ' ' + season:<30}" + "".join(cells) + note)
    differ = [f"{r['trip']} {r['trips_csv_wh']:.0f}" for r in doc["rows"] if "trips_csv_wh" in r]
    if differ:
        print(
            f"   trips.csv's measured Wh differ by > {MEASURED_AGREE:.1%} on: {', '.join(differ)} "
            "(not used)"
        )
    print(
        "   worst trips: "
        + "; ".join(f"{name}: {doc['stats'][c]['all']['worst_trip']}" for c, name in cols)
    )
    print("\n   issue 13 targets (evsim, held-out errors):")
    for (c, stat), bound in TARGETS.items():
        v = doc["stats"][c]["all"][stat]
        print(
            f"   {dict(COLUMNS)[c]:<28} {stat.replace('_abs_pct', ' |err|'):<14}"
            f"{v:6.2f} %  target <= {bound:.0f} %  {'met' if v <= bound else 'NOT MET'}"
        )
    soc = doc["soc_median_abs_points"]
    if soc is not None:
        print(
            f"   {'end SOC (measured HVAC)':<28} {'median |err|':<14}{soc:6.2f} pt target <= "
            f"{SOC_TARGET_POINTS:.0f} pt {'met' if soc <= SOC_TARGET_POINTS else 'NOT MET'}"
        )
    print(f"\nwrote {doc['written_to']}")


# ----------------------------------------------------------------------------- main


def _git_head() -> str:
    r = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return r.stdout.strip() or "unknown"


def _git_uncommitted() -> list[str]:
    """Files the figures depend on that differ from HEAD (the working tree is what ran)."""
    r = subprocess.run(
        ["git", "status", "--porcelain", "--", "evsim", "tools", "scenarios", "cycles", "bench"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    return [ln[3:] for ln in r.stdout.splitlines() if ln[3:] != str(OUT_JSON.relative_to(ROOT))]


def provenance(fastsim_version: str | None) -> dict[str, Any]:
    import numba  # lazy: only for its version
    import numpy as np

    import evsim  # lazy: see evsim_runs

    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    p = {
        "date": now,
        "host": platform.node(),
        "nproc": len(os.sched_getaffinity(0)),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "evsim": getattr(evsim, "__version__", "unknown"),
        "git_head": _git_head(),
        "git_uncommitted": _git_uncommitted(),
        "preset_sha256": hashlib.sha256(PRESET.read_bytes()).hexdigest()[:12],
        "fastsim": fastsim_version,
    }
    dirty = p["git_uncommitted"]
    p["line"] = (
        f"provenance: {p['date']}, {p['host']}, nproc {p['nproc']}, Python {p['python']}, "
        f"numpy {p['numpy']}, numba {p['numba']}, evsim {p['evsim']} (git {p['git_head']}"
        + (f" + {len(dirty)} uncommitted files (in the JSON)" if dirty else "")
        + ", "
        f"{PRESET.name} sha256 {p['preset_sha256']}), "
        + (f"fastsim {fastsim_version}" if fastsim_version else "FASTSim not run")
    )
    return p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cv-json",
        type=Path,
        metavar="FILE",
        help="tools/fit_bmw_i3.py --json output to read (else it is run now, ~4 min)",
    )
    ap.add_argument("--no-fastsim", action="store_true", help="evsim only")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats (median)")
    ap.add_argument("--out", type=Path, default=OUT_JSON, help="JSON results file")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if a.cv_json is not None and not a.cv_json.is_file():
        print(f"error: --cv-json {a.cv_json}: no such file", file=sys.stderr)
        return 2
    if a.repeats < 1:
        print(f"error: --repeats {a.repeats}: must be at least 1", file=sys.stderr)
        return 2
    if not a.no_fastsim and not FASTSIM_PY.exists():
        print(
            f"error: {FASTSIM_PY} not found: run bench/run.py once (it creates it) or pass "
            "--no-fastsim",
            file=sys.stderr,
        )
        return 2

    try:  # first: a bad --cv-json fails before minutes of timing
        cv = cv_figures(a.cv_json)
    except (ValueError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = evsim_runs()
    timing: dict[str, Any] = {"evsim": time_evsim(runs, a.repeats)}
    fastsim: dict[str, dict[str, Any]] = {}
    if not a.no_fastsim:
        fastsim["fastsim_default"] = fastsim_side(False, a.repeats)
        fastsim["fastsim_no_summer_heating"] = fastsim_side(True, a.repeats)
        timing["fastsim"] = fastsim["fastsim_default"]["timing"]
    rows = build_rows(runs, cv, fastsim)
    cols = ["evsim_measured_hvac", "evsim_model_hvac", *fastsim]
    if fastsim:
        cols.append("fastsim_evsim_rule")
    soc = [abs(r["evsim_soc_points"]) for r in rows if r["evsim_soc_points"] is not None]
    fs_version = next(iter(fastsim.values()))["fastsim_version"] if fastsim else None
    doc: dict[str, Any] = {
        "about": "bench/i3_trips.py: evsim (leave-one-trip-out CV) and FASTSim (published "
        "data) on the 20 BMW i3 trips; error = simulated / measured pack energy - 1 [%]",
        "provenance": provenance(fs_version),
        "timing": timing,
        "time_target_s": TIME_TARGET_S,
        "cv_source": cv["source"],
        "cv_fitted_on_all": cv.get("fitted_on_all"),
        "cv_training": cv.get("training"),
        "rows": rows,
        "stats": {c: column_stats(rows, c) for c in cols},
        "soc_median_abs_points": statistics.median(soc) if soc else None,
        "targets": {
            **{f"{c}.{s}": b for (c, s), b in TARGETS.items()},
            "soc_median_abs_points": SOC_TARGET_POINTS,
        },
        "fastsim_options": {k: v["options"] for k, v in fastsim.items()},
        "written_to": str(a.out),
    }
    a.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print_report(doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
