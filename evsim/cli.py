"""Command line: the only place that prints and exits.

Exit statuses: 0 success; 2 bad input or usage, or outputs that cannot be
written (one line, no traceback); 1 an internal fault (one line;
``EVSIM_DEBUG=1`` shows the traceback); 130 interrupted (Ctrl-C), 143
terminated (SIGTERM), 129 hung up (SIGHUP). Text from input files (a title, an
id) is printed with its control characters escaped.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from evsim import __version__
from evsim.errors import EvsimError, InputError, did_you_mean
from evsim.output.artefacts import Signalled, new_run, signal_message
from evsim.resources import data_dir

SUBCOMMANDS = ("run", "check", "validate", "schema", "cycles", "view")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # usage errors: one line, exit 2
        raise InputError(f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="evsim",
        description="Electric-vehicle energy and range simulator. "
        "'evsim SCENARIO.toml' runs a scenario and writes results.json, Parquet time series, "
        "a Rerun recording and HTML/PDF reports.",
        epilog="Exit statuses: 0 success, 2 bad input or usage, 1 internal fault, "
        "130 interrupted, 143 terminated, 129 hung up. "
        "Default scenario: scenarios/paper_e2o.toml (the paper reproduction).",
    )
    p.add_argument("--version", action="version", version=f"evsim {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="run a scenario (also: evsim SCENARIO.toml)")
    _run_args(r)
    c = sub.add_parser("check", help="the paper's analytic check at a constant speed (Section II)")
    c.add_argument(
        "--speed-kmh", type=float, default=50.0, help="speed [km/h] (default 50, the paper's)"
    )
    c.add_argument(
        "--vehicle", default="e2o", help="bundled vehicle name or vehicle TOML path (default e2o)"
    )
    c.add_argument(
        "--json",
        action="store_true",
        help="print a JSON list of {symbol, quantity, unit, value, paper}",
    )
    v = sub.add_parser("validate", help="check a scenario or vehicle file without running it")
    v.add_argument("file", type=Path)
    sub.add_parser("schema", help="print the JSON Schema of the scenario format")
    cy = sub.add_parser(
        "cycles", help="list the bundled drive cycles with statistics from the data"
    )
    cy.add_argument("--json", action="store_true")
    vw = sub.add_parser("view", help="open the Rerun viewer on an output folder or .rrd file")
    vw.add_argument("target", type=Path)
    return p


def _run_args(r: argparse.ArgumentParser) -> None:
    r.add_argument("scenario", type=Path, help="scenario TOML file")
    r.add_argument(
        "--out",
        type=_out_arg,
        default=None,
        help="output folder (default: the scenario's, else reports/<name>)",
    )
    r.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    r.add_argument("--no-pdf", action="store_true", help="skip the PDF report")
    r.add_argument("--no-html", action="store_true", help="skip the HTML report")
    r.add_argument(
        "--scheduler",
        default=None,
        help="Dask scheduler address for studies (e.g. tcp://host:8786)",
    )
    r.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes for studies (default: all cores)",
    )
    r.add_argument("-q", "--quiet", action="store_true", help="print only the summary")


def _out_arg(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(
            "got an empty path; expected an output folder (use --out . for this folder)"
        )
    return Path(text)


def _on_signal(signum: int, frame: Any) -> None:
    """SIGTERM and SIGHUP end a run like Ctrl-C (exit 143 and 129)."""
    raise Signalled(signum, signal_message(signum))


_CONTROL = re.compile(r"[\x00-\x09\x0b-\x1f\x7f-\x9f]")
_CONTROL_OR_NEWLINE = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _printable(text: str, *, one_line: bool = False) -> str:
    """``text`` with control characters (an escape sequence in a title) shown, not obeyed."""
    pattern = _CONTROL_OR_NEWLINE if one_line else _CONTROL
    return pattern.sub(lambda m: repr(m.group())[1:-1], text)


def _echo(line: str = "", file: Any = None) -> None:
    """Print a line of the summary or progress (newlines kept, other controls escaped)."""
    print(_printable(line), file=file)


def _fail(line: str) -> None:
    """Print the one stderr line of a failed or interrupted run."""
    print(_printable(line, one_line=True), file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    import signal

    for s in (signal.SIGTERM, signal.SIGHUP):
        with contextlib.suppress(ValueError):  # not the main thread (e.g. a test runner thread)
            signal.signal(s, _on_signal)
    new_run()
    args_in = list(sys.argv[1:] if argv is None else argv)
    # 'evsim [options] SCENARIO' means 'evsim run [options] SCENARIO'
    first = next((a for a in args_in if not a.startswith("-")), None)
    if (
        first is not None
        and first not in SUBCOMMANDS
        and not {"-h", "--help", "--version"} & set(args_in)
    ):
        args_in = ["run", *args_in]
    try:
        args = _parser().parse_args(args_in)
        if args.command is None:
            _parser().print_help()
            return 0
        return int(_dispatch(args) or 0)
    except KeyboardInterrupt as e:
        _fail(f"evsim: {str(e) or signal_message(signal.SIGINT)}")
        return e.exit_status if isinstance(e, Signalled) else 130
    except InputError as e:
        _fail(f"evsim: error: {e}")
        return 2
    except EvsimError as e:
        _fail(f"evsim: error: {e}")
        return e.exit_status
    except BrokenPipeError:
        return 0
    except Exception as e:  # an internal fault: say so in one line
        if os.environ.get("EVSIM_DEBUG"):
            raise
        _fail(
            f"evsim: internal error: {type(e).__name__}: {e} (set EVSIM_DEBUG=1 for the traceback)"
        )
        return 1


def _dispatch(args: argparse.Namespace) -> int:
    cmd = args.command
    if cmd == "run":
        return cmd_run(args)
    if cmd == "check":
        return cmd_check(args)
    if cmd == "validate":
        return cmd_validate(args.file)
    if cmd == "schema":
        # lazy: a command imports only what it runs (start-up time)
        from evsim.inputs.scenario import scenario_spec

        schema = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "evsim scenario",
            **scenario_spec().json_schema(),
        }
        print(json.dumps(schema, indent=2))
        return 0
    if cmd == "cycles":
        return cmd_cycles(args.json)
    if cmd == "view":
        return cmd_view(args.target)
    raise InputError(f"unknown command {cmd!r}")


def cmd_check(args: argparse.Namespace) -> int:
    # lazy: a command imports only what it runs (start-up time)
    from evsim.analysis.check import analytic_check, check_json, check_warnings
    from evsim.analysis.plausibility import implausible_values
    from evsim.inputs.vehicle import load_vehicle

    if not (0 < args.speed_kmh <= 300):
        raise InputError(
            "--speed-kmh out of range",
            key="--speed-kmh",
            value=args.speed_kmh,
            expected="0 < v <= 300 km/h",
        )
    veh = load_vehicle(args.vehicle, base_dir=Path.cwd())
    rows = analytic_check(veh, args.speed_kmh)
    warnings = [*implausible_values(veh), *check_warnings(veh, args.speed_kmh)]
    if args.json:  # stdout stays the JSON list; the warnings go to stderr
        print(json.dumps(check_json(rows), indent=2))
        for w in warnings:
            _fail(f"evsim: warning: {w}")
        return 0
    print(f"Analytic check at {args.speed_kmh:g} km/h, {veh.name} (Bhatt 2016, Section II)")
    print(f"{'symbol':<11}{'quantity':<38}{'unit':<7}{'evsim':>12}{'paper':>12}{'dev %':>9}  note")
    for r in rows:
        paper = "" if r["paper"] is None else f"{r['paper']:.6g}"
        dev = "" if r["deviation_pct"] is None else f"{r['deviation_pct']:+.2f}"
        print(
            f"{r['symbol']:<11}{r['quantity']:<38}{r['unit']:<7}{r['value']:>12.6g}{paper:>12}{dev:>9}  {r['flag']}"
        )
    for w in warnings:
        _echo(f"! {w}")
    return 0


def cmd_validate(path: Path) -> int:
    """Check a scenario, vehicle or CSV file without running it: the line 'valid ...' and its warnings.

    A scenario is read and costed as a run reads it (``preflight``), then each
    run's first laps are run (``first_laps``: the engine's own first-lap checks,
    series off), so a scenario called valid is not one its run rejects there; the
    checks only a whole run makes are named on the last line.
    """
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.scenario import load_scenario
    from evsim.inputs.vehicle import VEHICLE_SPEC, build_vehicle, read_toml

    if path.suffix.lower() == ".csv":
        return _validate_csv(path)
    raw = read_toml(path, "file")
    if "runs" in raw or "scenario" in raw or "stop" in raw:
        sc = load_scenario(path)
        # lazy: a command imports only what it runs (start-up time)
        from evsim.analysis.check import check_warnings
        from evsim.runs.runner import first_laps, preflight, vehicle_warnings

        vehicles = preflight(sc)
        warnings = vehicle_warnings(sc, vehicles)
        if sc.analytic_check_kmh is not None:
            warnings += [
                f"analytic_check.speed_kmh: {w}"
                for w in check_warnings(vehicles.get({}), sc.analytic_check_kmh)
            ]
        t0 = time.perf_counter()
        laps = [first_laps(sc, r, vehicles) for r in sc.runs]
        ms = (time.perf_counter() - t0) * 1000.0
        print(
            f"{path}: valid scenario '{sc.name}' with {len(sc.runs)} run(s), {len(sc.variations)} variation(s), {len(sc.studies)} stud(y/ies)"
            f"; each run's first lap(s) run in {ms:.0f} ms"
        )
        for w in warnings:
            _echo(f"  ! {w}")
        for fl in laps:
            if fl.skipped:
                _echo(f"  run {fl.spec.id}: {fl.skipped}")
            for w in fl.warnings:
                _echo(f"  ! run {fl.spec.id}: {w}")
        later = _full_run_checks(sc, laps)
        if later:
            _echo(f"  checked only by the full run: {'; '.join(later)}")
    else:
        # lazy: a command imports only what it runs (start-up time)
        from evsim.analysis.plausibility import implausible_values

        data = VEHICLE_SPEC.check(raw, "", str(path))
        veh = build_vehicle(data, file=str(path), base_dir=path.resolve().parent)
        print(f"{path}: valid vehicle '{veh.name}'")
        for w in implausible_values(veh):
            _echo(f"  ! {w}")
    return 0


def _full_run_checks(sc: Any, laps: list[Any]) -> list[str]:
    """What ``evsim validate`` leaves to the run: one phrase per kind, naming the runs."""
    out = []
    skipped = [fl.spec.id for fl in laps if fl.skipped]
    if skipped:
        out.append(f"runs {', '.join(skipped)} (too long to run here)")
    longer = [fl.spec.id for fl in laps if fl.outcome is None and not fl.skipped]
    if longer:
        out.append(
            f"the torque and battery warnings of runs {', '.join(longer)} "
            "(counted over the whole run, which goes on past its first laps)"
        )
    evented = [r.id for r in sc.runs if r.events and r.repeat]
    if evented:
        out.append(
            f"whether the stop of runs {', '.join(evented)} can be reached (scheduled events "
            "may change the load: the engine decides after 1000 laps)"
        )
    n_var = sum(len(v["runs"]) for v in sc.variations)
    if n_var:
        out.append(f"the {n_var} Table III variation pair(s), run from the finished runs")
    if sc.studies:
        out.append(f"the variants of {len(sc.studies)} stud(y/ies)")
    return out


def _validate_csv(path: Path) -> int:
    """A CSV is a drive cycle or a motor map, told apart by its header."""
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.cycles import read_cycle_csv
    from evsim.inputs.motor_maps import HEADER, read_map_csv

    head = ""
    if path.is_file():
        with path.open("rb") as f:
            raw = f.read(4096).removeprefix(b"\xef\xbb\xbf")  # a byte-order mark is accepted
            lines = [ln.decode("utf-8", "replace").strip() for ln in raw.splitlines()]
        head = next((ln for ln in lines if ln and not ln.startswith("#")), "")
    if [c.strip() for c in head.split(",")] == list(HEADER):
        m = read_map_csv(path)
        print(
            f"{path}: valid motor map, {m.speed_rpm.size} speeds x {m.torque_nm.size} torques"
            + (" (with a recuperation map)" if m.regen_efficiency is not None else "")
        )
    else:
        c = read_cycle_csv(path)
        print(
            f"{path}: valid cycle, {c.duration_s:g} s, {c.distance_m / 1000:.4f} km, "
            f"max {c.max_speed_mps * 3.6:.2f} km/h"
        )
        # lazy: a command imports only what it runs (start-up time)
        from evsim.runs.results import gap_warnings

        for w in gap_warnings(c):
            _echo(f"  ! {w}")
    return 0


def cmd_cycles(as_json: bool) -> int:
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.cycles import cycle_table

    df = cycle_table()
    if as_json:
        print(json.dumps(df.to_dicts(), indent=2))
        return 0
    print(
        f"{'name':<22}{'duration s':>11}{'distance km':>13}{'max km/h':>10}{'mean km/h':>11}{'idle %':>8}  description"
    )
    for r in df.iter_rows(named=True):
        print(
            f"{r['name']:<22}{r['duration_s']:>11.0f}{r['distance_km']:>13.4f}{r['max_speed_kmh']:>10.2f}"
            f"{r['mean_speed_kmh']:>11.2f}{r['idle_pct']:>8.1f}  {r['description'][:70]}"
        )
    return 0


def cmd_view(target: Path) -> int:
    import shutil
    import subprocess

    rrd = target / "recording.rrd" if target.is_dir() else target
    if not rrd.is_file():
        raise InputError(
            "no recording found",
            file=rrd,
            expected="an output folder with recording.rrd or an .rrd file",
        )
    # the viewer ships with rerun-sdk next to this interpreter, also in a venv that is not activated
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        raise InputError(
            "the 'rerun' viewer command is not on PATH",
            expected="rerun-sdk installed in this environment",
        )
    return subprocess.call([exe, str(rrd)])


def _scenario_path(arg: Path) -> Path:
    """A scenario file, or the name of a bundled one (``evsim paper_e2o`` from any folder)."""
    if arg.exists() or arg.suffix or len(arg.parts) > 1:
        return arg

    bundled = data_dir("scenarios") / f"{arg.name}.toml"
    if bundled.is_file():
        return bundled
    names = sorted(q.stem for q in data_dir("scenarios").glob("*.toml"))

    raise InputError(
        f"no scenario file or bundled scenario of that name{did_you_mean(arg.name, names)}",
        file=arg,
        expected=f"a path to a .toml file or one of {', '.join(names)}",
    )


def _out_dir(args: argparse.Namespace, sc: Any, scenario_file: Path) -> Path:
    """The output folder: --out, else the scenario's outputs.dir, else reports/<name>."""
    if args.out is not None:
        return args.out
    if sc.out_dir is not None:
        if not sc.out_dir.strip():
            raise InputError(
                "empty output folder",
                file=scenario_file,
                key="outputs.dir",
                value=sc.out_dir,
                expected="a folder path (or no outputs.dir: reports/<name>)",
            )
        return Path(sc.out_dir)
    if sc.name in (".", ".."):  # reports/.. is the current folder, not a report folder
        raise InputError(
            "a name that is not a folder name",
            file=scenario_file,
            key="scenario.name",
            value=sc.name,
            expected="a name with a letter or digit (the output folder is reports/<name>)",
        )
    return Path("reports") / sc.name


def _check_environment(args: argparse.Namespace) -> None:
    """The settings a run reads from the environment and the command line, checked up front."""
    if args.workers is not None:
        os.environ["EVSIM_WORKERS"] = str(args.workers)  # the command line wins
    workers = os.environ.get("EVSIM_WORKERS", "").strip()
    if workers and not (workers.isdigit() and int(workers) >= 1):
        raise InputError(
            "bad number of worker processes",
            key="EVSIM_WORKERS (environment variable)",
            value=workers,
            expected="an integer >= 1, or unset (all cores)",
        )
    if args.scheduler:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise InputError(
                "Dask distributed is not installed",
                key="--scheduler",
                value=args.scheduler,
                expected="pip install 'evsim[dask]', or no --scheduler (local processes)",
            ) from None
        os.environ["EVSIM_DASK_SCHEDULER"] = args.scheduler


def cmd_run(args: argparse.Namespace) -> int:
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.scenario import load_scenario
    from evsim.output.artefacts import Staging, check_output_dir
    from evsim.pipeline import run_scenario
    from evsim.runs.results import results_document

    t_start = time.perf_counter()
    # progress goes to a terminal only: piped or captured, stderr carries nothing but errors
    interactive = sys.stderr.isatty() and not args.quiet
    say = (lambda s: _echo(s, sys.stderr)) if interactive else (lambda s: None)
    scenario_file = _scenario_path(args.scenario)
    sc = load_scenario(scenario_file)
    out = _out_dir(args, sc, scenario_file)
    check_output_dir(out)
    if args.workers is not None and args.workers < 1:
        raise InputError(
            "--workers must be at least 1",
            key="--workers",
            value=args.workers,
            expected="an integer >= 1",
        )
    _check_environment(args)
    # lazy: a command imports only what it runs (start-up time)
    from evsim.runs.runner import preflight

    preflight(sc)  # every file read before the first line is printed
    _warm_up_polars()
    # the output folder is locked from here on: a second run on it fails at once
    with Staging(out) as stage:
        say(f"evsim {__version__}: {sc.title} ({args.scenario})")
        command = (
            "evsim " + " ".join(sys.argv[1:])
            if sys.argv and sys.argv[0].endswith("evsim")
            else f"evsim {args.scenario}"
        )
        sr = run_scenario(sc, log=say, command=command)
        t_sim = time.perf_counter() - t_start
        timings = _write_outputs(args, sc, sr, stage, results_document)
        written = stage.commit()
    _print_summary(sr, out, written, t_sim, timings, time.perf_counter() - t_start)
    return 0


def _write_outputs(
    args: argparse.Namespace, sc: Any, sr: Any, stage: Any, results_document: Any
) -> dict[str, float]:
    """Write every requested artefact to the staging folder; return the time of each kind."""
    want = set(sc.artefacts)
    if args.no_rrd:
        want.discard("rrd")
    if args.no_pdf:
        want.discard("pdf")
    if args.no_html:
        want.discard("html")
    timings: dict[str, float] = {}
    if "results" in want:
        with stage.writing("results.json"):
            stage.write_json("results.json", results_document(sr))
    if "parquet" in want:
        t = time.perf_counter()
        # lazy: a command imports only what it runs (start-up time)
        from evsim.output.tables import series_frame, write_parquet

        with stage.writing("the time series (Parquet)"):
            for o in [*sr.runs, *sr.variation_runs]:
                if o.result.series is not None:
                    write_parquet(series_frame(o), stage.path(f"timeseries/{_safe(o.id)}.parquet"))
            for st in sr.studies:
                st.write(stage)
        timings["parquet"] = time.perf_counter() - t
    with stage.writing("the Rerun recording"), contextlib.ExitStack() as recording:
        if "rrd" in want:
            t = time.perf_counter()
            # lazy: a command imports only what it runs (start-up time)
            from evsim.output.recording import load_rerun, open_recording

            load_rerun()  # 0.5 s of imports, timed apart from writing

            timings["rerun import"] = time.perf_counter() - t
            t = time.perf_counter()
            # Rerun compresses and writes in its own thread: the report is made meanwhile,
            # and the recording is finalised when this block ends
            recording.enter_context(open_recording(sr, stage.path("recording.rrd")))
            timings["recording"] = time.perf_counter() - t
        if "html" in want or "pdf" in want:
            t = time.perf_counter()
            # lazy: a command imports only what it runs (start-up time)
            from evsim.output.report import render_report

            with stage.writing("the report"):
                render_report(
                    sr,
                    stage.path("report.html") if "html" in want else None,
                    stage.path("report.pdf") if "pdf" in want else None,
                )
            timings["report"] = time.perf_counter() - t
        t = time.perf_counter()
    if "rrd" in want:
        timings["recording flush"] = time.perf_counter() - t
    return timings


def _warm_up_polars() -> None:
    """Make polars load NumPy's C API now, not at the first Parquet file.

    polars (Rust) loads it by running Python code the first time it reads a NumPy
    array; a Ctrl-C that lands there raises inside that code, and the Rust side
    panics (a traceback, and no clean exit 130). Once loaded, no Python code runs
    inside those calls, so a KeyboardInterrupt arrives between statements as usual.
    """
    import numpy as np
    import polars as pl

    pl.Series("warm_up", np.zeros(1))


def _safe(run_id: str) -> str:
    return "".join(c if c.isalnum() or c in "_-.=" else "_" for c in run_id).replace("@", "_at_")


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _print_summary(
    sr: Any, out: Path, written: list[Path], t_sim: float, timings: dict[str, float], t_total: float
) -> None:
    _echo(f"\n{sr.scenario.title}")
    for w in sr.warnings:  # the scenario's own (results.json warnings)
        _echo(f"! {w}")
    _echo(
        f"{'run':<12}{'input':<34}{'range 80 %':>11}{'paper':>9}{'dev %':>8}{'range 100 %':>12}{'paper':>9}{'dev %':>8}{'Wh/km':>8}"
    )
    for o in sr.runs:
        s = o.summary()
        rk = s["range_km"]
        ref = s["reference_range_km"] or {}
        dev = s["range_deviation_pct"] or {}
        _echo(
            f"{o.id:<12}{s['input']['description'][:33]:<34}{_fmt(rk.get('80')):>11}{_fmt(ref.get('80')):>9}{_fmt(dev.get('80'), '+.1f'):>8}"
            f"{_fmt(rk.get('100')):>12}{_fmt(ref.get('100')):>9}{_fmt(dev.get('100'), '+.1f'):>8}{s['energy_wh_per_km']:>8.1f}"
        )
        for w in s.get("warnings") or []:  # torque and battery limits, as results.json has them
            _echo(f"{'':<12}! {w}")
    if sr.variations:
        _echo(
            f"\n{'parameter':<24}{'run':<8}{'from':>8}{'to':>8}{'before':>9}{'after':>9}{'paper':>9}{'change %':>9}{'paper %':>9}"
        )
        for v in sr.variations:
            _echo(
                f"{v['parameter']:<24}{v['run']:<8}{v['from']:>8.4g}{v['to']:>8.4g}{_fmt(v['range_before_km']):>9}"
                f"{_fmt(v['range_after_km']):>9}{_fmt(v['reference_after_km']):>9}{_fmt(v['change_pct'], '+.1f'):>9}"
                f"{_fmt(v['reference_change_pct'], '+.1f'):>9}"
            )
    if sr.claims:
        _echo("\nclaims of the paper:")
        for c in sr.claims:
            _echo(f"  [{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['evsim']}")
    for st in sr.studies:
        st.print_summary()
    _echo(
        f"\nwrote {len(written)} file(s) to {out}/ in {t_total:.2f} s (simulation {t_sim:.2f} s"
        + "".join(f", {k} {v:.2f} s" for k, v in timings.items())
        + ")"
    )
