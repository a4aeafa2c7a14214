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
import math
import os
import re
import shlex
import sys
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from evsim import __version__
from evsim.errors import EvsimError, InputError, did_you_mean
from evsim.output.artefacts import Signalled, new_run, signal_message
from evsim.resources import data_dir

SUBCOMMANDS = ("run", "check", "validate", "schema", "cycles", "vehicles", "init", "view")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # usage errors: one line, exit 2
        raise InputError(f"{message} (see '{self.prog} --help')")


class _Version(argparse.Action):
    """``--version``: evsim's version, and where the compiled kernel comes from (one line each)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from evsim.physics.equation import COMPILED_CODE  # lazy: imports numpy

        print(f"evsim {__version__}\ncompiled kernel: {COMPILED_CODE}")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="evsim",
        description="Electric-vehicle energy and range simulator. "
        "'evsim SCENARIO.toml' runs a scenario and writes results.json, Parquet time series, "
        "a Rerun recording and HTML/PDF reports; 'evsim CYCLE.csv' runs a cycle file on a "
        "bundled vehicle for a first look; 'evsim init FOLDER' writes a vehicle file and a "
        "scenario for your own car.",
        epilog="Exit statuses: 0 success, 2 bad input or usage, 1 internal fault, "
        "130 interrupted, 143 terminated, 129 hung up. "
        "Default scenario: scenarios/paper_e2o.toml (the paper reproduction).",
    )
    p.add_argument(
        "--version",
        action=_Version,
        nargs=0,
        help="show evsim's version and where its compiled kernel comes from, and exit",
    )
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
    sc = sub.add_parser(
        "schema",
        help="print the JSON Schema of the scenario format (--parameters: the parameter paths)",
    )
    sc.add_argument(
        "--parameters",
        action="store_true",
        help="list every parameter path (vehicle.overrides, variations, studies) with unit "
        "and bounds instead",
    )
    cy = sub.add_parser(
        "cycles", help="list the bundled drive cycles with statistics from the data"
    )
    cy.add_argument("--json", action="store_true")
    ve = sub.add_parser("vehicles", help="list the bundled vehicles and motor maps")
    ve.add_argument("--json", action="store_true")
    ini = sub.add_parser(
        "init",
        help="write vehicle.toml and scenario.toml for your own car (every key commented)",
    )
    ini.add_argument(
        "folder", type=Path, nargs="?", default=Path("."), help="where (default: here)"
    )
    ini.add_argument(
        "--from",
        dest="preset",
        default="e2o",
        help="bundled vehicle to start from (evsim vehicles; default e2o)",
    )
    vw = sub.add_parser("view", help="open the Rerun viewer on an output folder or .rrd file")
    vw.add_argument("target", type=Path)
    return p


def _run_args(r: argparse.ArgumentParser) -> None:
    r.add_argument(
        "scenario",
        type=Path,
        help="scenario TOML file, a bundled scenario's name, or a drive-cycle CSV file",
    )
    r.add_argument(
        "--vehicle",
        default=None,
        help="for a cycle CSV: the bundled vehicle (evsim vehicles) or vehicle TOML to drive "
        "it (default e2o)",
    )
    r.add_argument(
        "--force",
        action="store_true",
        help="overwrite an output folder that holds another scenario file's results, or files of your own where artefacts go",
    )
    r.add_argument(
        "--out",
        type=_out_arg,
        default=None,
        help="output folder (default: the scenario's, else reports/<name>; "
        "for a cycle CSV reports/<file stem>)",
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
        help="local worker processes for studies (default and at most: all cores)",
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
        signalled = _interrupt_behind(e)
        if signalled is not None:  # a signal that landed inside a compiled call
            _fail(f"evsim: {str(signalled) or signal_message(signal.SIGINT)}")
            return signalled.exit_status if isinstance(signalled, Signalled) else 130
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
        return cmd_schema(args.parameters)
    if cmd == "cycles":
        return cmd_cycles(args.json)
    if cmd == "vehicles":
        return cmd_vehicles(args.json)
    if cmd == "init":
        return cmd_init(args.folder, args.preset)
    if cmd == "view":
        return cmd_view(args.target)
    raise InputError(f"unknown command {cmd!r}")


def cmd_check(args: argparse.Namespace) -> int:
    # lazy: a command imports only what it runs (start-up time)
    from evsim.analysis.check import analytic_check, check_json, check_warnings
    from evsim.analysis.check import paper_vehicle_differences as differences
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
    differ = differences(veh)
    about = "Bhatt 2016, Section II"
    if differ:  # the paper's values are its e2o's: not shown for another vehicle
        named = ", ".join(differ[:3])
        more = f" and {len(differ) - 3} more" if len(differ) > 3 else ""
        verb = "differs" if len(differ) == 1 else "differ"
        about = (
            "the equations of Bhatt 2016, Section II; its printed values are for its e2o, "
            f"which this vehicle is not: {named}{more} {verb}"
        )
    print(f"Analytic check at {args.speed_kmh:g} km/h, {_printable(veh.name)} ({about})")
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
        from evsim.runs.runner import check_variations, first_laps, preflight, vehicle_warnings

        vehicles = preflight(sc, keep_prepared=True)
        warnings = vehicle_warnings(sc, vehicles)
        if sc.analytic_check_kmh is not None:
            warnings += [
                f"analytic_check.speed_kmh: {w}"
                for w in check_warnings(vehicles.get({}), sc.analytic_check_kmh)
            ]
        t0 = time.perf_counter()
        laps = [first_laps(sc, r, vehicles) for r in sc.runs]
        check_variations(sc, vehicles)  # each variant's id and run, prepared, not run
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
            "change the load: the engine decides on the first lap with no event still to "
            "come, or after 1000 laps)"
        )
    n_var = sum(len(v["runs"]) for v in sc.variations)
    if n_var:
        out.append(
            f"the {n_var} Table III variation pair(s)' runs (their inputs and vehicles are read)"
        )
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
    if path.is_file() and not head:  # nothing tells a cycle from a map: name both formats
        raise InputError(
            "no header row (the file is empty, or only comments and blank lines)",
            file=path,
            expected="a drive cycle's header (time_s and speed_kmh or speed_mps, see "
            f"cycles/README.md) or a motor map's ({','.join(HEADER)})",
        )
    cols = [c.strip().lower() for c in head.split(",")]
    # a map's words in a header without a cycle's time_s (a map with its columns in another
    # order, in rad/s, in per cent, with losses, ...): read as a map, whose error names the
    # header it expects, rather than as a cycle, whose error would offer cycle columns (a
    # probe); a trip log may log motor_torque_nm beside its time_s
    map_words = ("rpm", "torque", "efficiency", "radps", "rad/s", "loss")
    if cols == list(HEADER) or (
        "time_s" not in cols and any(w in c for c in cols for w in map_words)
    ):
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


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema of the scenario format, with every parameter path spelled out.

    The spec declares overrides as "any key" (a key is a dotted path); here each
    path becomes a property with its unit and bounds, and the ``parameter`` of a
    variation and the ``path`` of a study parameter an ``enum`` of the paths.
    """
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.parameters import all_parameter_paths
    from evsim.inputs.scenario import scenario_spec
    from evsim.inputs.vehicle import override_paths
    from evsim.model.components import BOOL_PATHS

    schema: dict[str, Any] = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "evsim scenario",
        **scenario_spec().json_schema(),
    }
    overrides = {p: n.json_schema() for p, n in override_paths().items()}
    paths = list(all_parameter_paths())
    for where, key, value in (
        (("vehicle", "overrides"), "properties", overrides),
        (("runs", "*", "overrides"), "properties", overrides),
        (("variations", "*", "parameter"), "enum", paths),
        (("studies", "*", "parameters", "*", "path"), "enum", [*paths, *BOOL_PATHS]),
    ):
        node: Any = schema
        for part in where:
            node = (
                node.get("items") if part == "*" else node.get("properties", {}).get(part)
            ) or {}
        if node:
            node[key] = value
    return schema


def cmd_schema(parameters: bool) -> int:
    if not parameters:
        print(json.dumps(scenario_schema(), indent=2))
        return 0
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.parameters import all_parameter_paths
    from evsim.inputs.starter import describe_node
    from evsim.inputs.vehicle import override_paths

    numeric = all_parameter_paths()
    rows = []
    for path, node in {**override_paths(), **numeric}.items():
        kind, unit, bounds, default, meaning = describe_node(node)
        use = "all" if path in numeric else "overrides"
        rows.append([path, unit or "-", kind if bounds == "" else bounds, default, use, meaning])
    # lazy: as above
    from evsim.model.components import BOOL_PATHS
    from evsim.sim.engine import LOAD_PATHS

    print(
        "Parameter paths: [vehicle.overrides] and [runs.overrides] take any of them; "
        "[[variations]] the numeric ones (use: all); [[studies]] those and the switches "
        f"{' and '.join(BOOL_PATHS)}; [[runs.events]] set the loads "
        f"{', '.join(p.split('.')[-1] for p in LOAD_PATHS)} (set = {{ slope_pct = 2.0 }})."
    )
    headers = ["path", "unit", "bounds", "default", "use", "meaning"]
    for line in _table(headers, rows, "<<<<<<", wrap={2: 30, 5: 60}):
        _echo(line)
    return 0


def cmd_vehicles(as_json: bool) -> int:
    """The bundled vehicles (name, title, mass, battery, motor) and motor maps (ranges)."""
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.motor_maps import bundled_map_names, map_summary
    from evsim.inputs.vehicle import bundled_vehicle_names, load_vehicle

    vehicles = []
    for name in bundled_vehicle_names():
        v = load_vehicle(name)
        b, m = v.battery, v.motor
        vehicles.append(
            {
                "name": name,
                "title": v.name,
                "description": _vehicle_description(name),
                "mass_kg": v.chassis.mass_kg,
                "battery_kwh": b.open_circuit_voltage_v * b.capacity_ah / 1000.0,
                "battery_v": b.open_circuit_voltage_v,
                "battery_ah": b.capacity_ah,
                "motor_power_kw": m.power_max_w / 1000.0,
                "motor_torque_nm": m.torque_max_nm,
                "motor_speed_max_rpm": m.speed_max_rpm,
                "motor_map": Path(m.map_file).stem if m.map_file else None,
                "file": v.file,
            }
        )
    maps = [map_summary(data_dir("motors") / f"{n}.csv") for n in bundled_map_names()]
    if as_json:
        print(json.dumps({"vehicles": vehicles, "motor_maps": maps}, indent=2))
        return 0
    rows = [
        [
            v["name"],
            v["title"],
            f"{v['mass_kg']:.0f}",
            f"{v['battery_kwh']:.1f} kWh ({v['battery_v']:g} V x {v['battery_ah']:g} Ah)",
            f"{v['motor_power_kw']:.1f} kW, {v['motor_torque_nm']:g} N m, "
            f"{v['motor_speed_max_rpm']:g} rpm, "
            + (f"map {v['motor_map']}" if v["motor_map"] else "no map"),
        ]
        for v in vehicles
    ]
    _echo(
        "Bundled vehicles ([vehicle] preset = NAME, evsim CYCLE.csv --vehicle NAME, evsim init --from NAME):"
    )
    for line in _table(["name", "title", "mass kg", "battery (nominal)", "motor"], rows, "<<><<"):
        _echo(line)
    rows = [
        [
            str(m["name"]),
            f"{m['speed_min_rpm']:g}-{m['speed_max_rpm']:g}",
            f"{m['torque_min_nm']:g}-{m['torque_max_nm']:g}",
            f"{m['speeds']} x {m['torques']}",
            f"{m['efficiency_max']:.3f}",
            "yes" if m["regen_map"] else "no (motoring map both ways)",
        ]
        for m in maps
    ]
    _echo("\nBundled motor maps (motor.map = NAME in a vehicle file):")
    for line in _table(
        ["name", "speed rpm", "torque N m", "grid", "max eta", "regen map"], rows, "<>>>><"
    ):
        _echo(line)
    return 0


def _vehicle_description(name: str) -> str:
    """The ``description`` of a bundled vehicle file ("" if it has none)."""
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.vehicle import load_vehicle_data

    return str(load_vehicle_data(data_dir("vehicles") / f"{name}.toml")["description"])


def cmd_init(folder: Path, preset: str) -> int:
    """Write a starter vehicle file and scenario (refuses to overwrite either)."""
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.starter import write_starter

    vehicle, scenario = write_starter(folder, preset)
    print(f"wrote {vehicle} (your car, from {preset}) and {scenario} (what to run)")
    # quoted as a shell reads them: a folder with a space or a quote is one argument
    print(
        f"next: edit {_printable(shlex.quote(str(vehicle)))}, then run: "
        f"evsim {_printable(shlex.quote(str(scenario)))}"
    )
    return 0


#: Where the viewer's server listens: this machine only (Rerun's default is 0.0.0.0,
#: every interface, which would share the recording with the whole network).
VIEWER_BIND = "127.0.0.1"


def _display_problem() -> str | None:
    """Why the viewer has no display to open on (None: one answers, or macOS or Windows).

    On Linux (and other X11/Wayland systems) DISPLAY or WAYLAND_DISPLAY must be set, and
    one of them must answer: a stale DISPLAY (an SSH session's forwarding that ended, a
    display number with no X server) would otherwise start the viewer, which fails with
    a page of its own log.
    """
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return None
    x, wayland = os.environ.get("DISPLAY", ""), os.environ.get("WAYLAND_DISPLAY", "")
    if not x and not wayland:
        return "no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset)"
    tried: list[str] = []
    if wayland:
        runtime = os.environ.get("XDG_RUNTIME_DIR", "")
        path = wayland if os.path.isabs(wayland) or not runtime else os.path.join(runtime, wayland)
        if _answers(path):
            return None
        tried.append(f"WAYLAND_DISPLAY={wayland!r}: no compositor at {path}")
    if x:
        where = _x11_address(x)
        if where is not None and _answers(where):
            return None
        at = (
            "" if where is None else f" at {where if isinstance(where, str) else _host_port(where)}"
        )
        tried.append(f"DISPLAY={x!r}: no X server answers{at}")
    return "no display answers (" + "; ".join(tried) + ")"


def _x11_address(display: str) -> str | tuple[str, int] | None:
    """Where the X server of ``display`` (``[host]:number[.screen]``) listens: its local
    socket, or (host, 6000 + number) over TCP as SSH's forwarding gives; None: not a display."""
    host, sep, rest = display.rpartition(":")
    number = rest.split(".", 1)[0]
    if not sep or not number.isdigit():
        return None
    if host in ("", "unix"):
        return f"/tmp/.X11-unix/X{number}"
    return host, 6000 + int(number)


def _host_port(where: tuple[str, int]) -> str:
    return f"{where[0]}:{where[1]}"


def _answers(where: str | tuple[str, int], timeout_s: float = 1.0) -> bool:
    """Whether something accepts a connection at ``where`` (a socket path, or host and port;
    on Linux an X server's socket path may also be an abstract one)."""
    import socket

    if isinstance(where, tuple):
        try:
            with socket.create_connection(where, timeout=timeout_s):
                return True
        except OSError:
            return False
    if not hasattr(socket, "AF_UNIX"):
        return False
    for address in (where, "\0" + where):
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(timeout_s)
            try:
                sock.connect(address)
                return True
            except OSError:
                continue
    return False


def _recording_path(target: Path) -> Path:
    """The .rrd an ``evsim view`` target means; anything else is an input error."""
    expected = "an output folder holding recording.rrd, or a Rerun recording (.rrd)"
    if target.is_dir():
        rrd = target / "recording.rrd"
        if not rrd.is_file():
            raise InputError("no recording.rrd in this folder", file=target, expected=expected)
        return rrd
    if not target.exists():
        raise InputError("no such file or folder", file=target, expected=expected)
    if target.suffix.lower() != ".rrd" or not target.is_file():
        hint = ""
        if target.suffix.lower() == ".toml":
            hint = " (a scenario: run it with 'evsim FILE', then view its output folder)"
        raise InputError(f"not a Rerun recording{hint}", file=target, expected=expected)
    return target


def cmd_view(target: Path) -> int:
    import shutil
    import subprocess

    rrd = _recording_path(target)
    problem = _display_problem()
    if problem is not None:
        raise InputError(
            problem,
            file=rrd,
            expected="a desktop session, or copy the .rrd to a machine with one and run "
            "'rerun FILE.rrd' there",
        )
    # the viewer ships with rerun-sdk next to this interpreter, also in a venv that is not activated
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        raise InputError(
            "the 'rerun' viewer command is not on PATH",
            expected="rerun-sdk installed in this environment",
        )
    return subprocess.call([exe, "--bind", VIEWER_BIND, str(rrd)])


def _scenario_path(arg: Path) -> Path:
    """A scenario file, or the name of a bundled scenario (``evsim paper_e2o`` from any
    folder) or of a bundled cycle (``evsim nedc``: a first look, as ``evsim CYCLE.csv``)."""
    if arg.exists() or arg.suffix or len(arg.parts) > 1:
        return arg

    bundled = data_dir("scenarios") / f"{arg.name}.toml"
    if bundled.is_file():
        return bundled
    cycle = data_dir("cycles") / f"{arg.name}.csv"  # 'evsim nedc': a first look at a cycle
    if cycle.is_file():
        return cycle
    names = sorted(q.stem for q in data_dir("scenarios").glob("*.toml"))

    raise InputError(
        "no scenario file, bundled scenario or bundled cycle of that name"
        + did_you_mean(arg.name, [*names, *(q.stem for q in data_dir("cycles").glob("*.csv"))]),
        file=arg,
        expected=f"a path to a .toml or cycle .csv file, one of {', '.join(names)}, "
        "or a bundled cycle (evsim cycles)",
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
    for key, address in (
        ("--scheduler", args.scheduler),
        # the command line wins over the environment
        ("EVSIM_DASK_SCHEDULER (environment variable)", os.environ.get("EVSIM_DASK_SCHEDULER")),
    ):
        if not (address or "").strip():
            continue
        if key != "--scheduler" and args.scheduler:
            continue
        # lazy: the study format (numpy, the model) only where an address is given
        from evsim.inputs.study_spec import SCHEDULER_EXPECTED, SCHEDULER_PATTERN

        if re.fullmatch(SCHEDULER_PATTERN, address.strip()) is None:
            raise InputError(
                "not a Dask scheduler address", key=key, value=address, expected=SCHEDULER_EXPECTED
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


def _load(args: argparse.Namespace, scenario_file: Path) -> Any:
    """The scenario to run: a scenario file, or a first look at a cycle CSV (``evsim CYCLE.csv``)."""
    is_cycle = scenario_file.suffix.lower() == ".csv"
    if args.vehicle is not None and not is_cycle:
        raise InputError(
            "--vehicle drives a cycle file; a scenario names its vehicle itself",
            key="--vehicle",
            value=args.vehicle,
            expected="a cycle CSV (evsim CYCLE.csv --vehicle NAME), or [vehicle] preset "
            "in the scenario",
        )
    if is_cycle:
        # lazy: a command imports only what it runs (start-up time)
        from evsim.inputs.starter import DEFAULT_PRESET, cycle_scenario

        return cycle_scenario(scenario_file, args.vehicle or DEFAULT_PRESET)
    # lazy: a command imports only what it runs (start-up time)
    from evsim.inputs.scenario import load_scenario

    return load_scenario(scenario_file)


def cmd_run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    # progress goes to a terminal only: piped or captured, stderr carries nothing but errors
    interactive = sys.stderr.isatty() and not args.quiet
    say = (lambda s: _echo(s, sys.stderr)) if interactive else (lambda s: None)
    # the first line before the imports (numba, polars: seconds on a cold start)
    say(f"evsim {__version__}: {args.scenario}")
    # lazy: a command imports only what it runs (start-up time)
    from evsim.output.artefacts import Staging, check_output_dir
    from evsim.pipeline import run_scenario
    from evsim.runs.results import results_document

    scenario_file = _scenario_path(args.scenario)
    sc = _load(args, scenario_file)
    out = _out_dir(args, sc, scenario_file)
    if not _wanted(args, sc):
        # lazy: loaded with the scenario above
        from evsim.inputs.scenario import ARTEFACTS

        off = [f"--no-{k}" for k in ("rrd", "pdf", "html") if getattr(args, f"no_{k}")]
        raise InputError(
            f"nothing to write: {' '.join(off)} turn{'s' if len(off) == 1 else ''} off every "
            "artefact the scenario asks for",
            key="outputs.artefacts",
            value=list(sc.artefacts),
            expected="at least one artefact left to write (drop an option, or add one of "
            + ", ".join(ARTEFACTS)
            + " to outputs.artefacts); evsim validate checks a scenario without writing",
        )
    check_output_dir(out, sc.file, force=args.force, writes=_artefact_paths(args, sc))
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

    say(f"  {sc.title}: checking its inputs (vehicle, cycles, motor maps)")
    preflight(sc)  # every file read before the first result is printed
    if sc.studies:  # their tables are polars frames, made while simulating
        _warm_up_polars()
    # the output folder is locked from here on: a second run on it fails at once
    with Staging(out) as stage, contextlib.ExitStack() as children:
        figures = _figures_early(args, sc, children)
        recording = _recording_early(args, sc, stage, children)
        extra = f" and {len(sc.variations)} variation(s)" if sc.variations else ""
        say(f"  simulating {len(sc.runs)} run(s){extra}")
        command = (
            "evsim " + " ".join(sys.argv[1:])
            if sys.argv and sys.argv[0].endswith("evsim")
            else f"evsim {args.scenario}"
        )
        sr = run_scenario(sc, log=say, command=command)
        t_sim = time.perf_counter() - t_start
        for child in (figures, recording):
            if child is not None:
                child.give(sr)
        timings = _write_outputs(
            args,
            sc,
            sr,
            stage,
            results_document,
            say if interactive else None,
            figures=None if figures is None else figures.result,
            recording=recording,
        )
        written = stage.commit()
    _print_summary(sr, out, written, t_sim, timings, time.perf_counter() - t_start)
    return 0


class _ReportProgress(dict[str, float]):
    """The timings dict render_report fills, saying each next stage as the last one ends.

    render_report stores a stage's time when the stage ends (``context``, then
    ``figures``, ``html``, ``pdf``); the next stage starts then, and is announced.
    """

    def __init__(self, say: Any, html: bool, pdf: bool) -> None:
        super().__init__()
        self._next = {
            "context": "drawing the figures",
            "figures": "writing report.html" if html else "writing report.pdf (Typst)",
            "html": "writing report.pdf (Typst)" if pdf else "",
        }
        self._say = say

    def __setitem__(self, key: str, value: float) -> None:
        super().__setitem__(key, value)
        if self._next.get(key):
            self._say(f"  {self._next[key]}")


def _wanted(args: argparse.Namespace, sc: Any) -> set[str]:
    """The artefact kinds this run writes: the scenario's, less those the options turn off."""
    want = set(sc.artefacts)
    if args.no_rrd:
        want.discard("rrd")
    if args.no_pdf:
        want.discard("pdf")
    if args.no_html:
        want.discard("html")
    return want


#: The file each single-file artefact kind is written to, relative to the output folder.
_ARTEFACT_FILES = {
    "results": "results.json",
    "html": "report.html",
    "pdf": "report.pdf",
    "rrd": "recording.rrd",
}


def _series_file(run_id: str) -> str:
    """A run's time series, relative to the output folder."""
    return f"timeseries/{_safe(run_id)}.parquet"


def _artefact_paths(args: argparse.Namespace, sc: Any) -> list[str]:
    """Paths (relative to the output folder) the run will write, as far as known before it runs.

    The single files, and the time series of the scenario's own runs (those of
    variations and studies are named after the run).
    """
    want = _wanted(args, sc)
    paths = [f for kind, f in _ARTEFACT_FILES.items() if kind in want]
    if "parquet" in want:
        paths += [_series_file(r.id) for r in sc.runs]
    return paths


def _figures_early(args: argparse.Namespace, sc: Any, children: contextlib.ExitStack) -> Any:
    """The child that draws the report's figures, forked now, before the runs (None: no report).

    It imports matplotlib (about 1 s) on the core the runs leave idle, then waits
    for the results (:func:`evsim.output.alongside.early`); it draws while this
    process writes the Parquet files and the report's tables and another child
    the recording. ``EVSIM_FIGURES_INLINE=1`` draws them in this process instead.
    """
    want = _wanted(args, sc)
    if "html" not in want and "pdf" not in want:
        return None
    # lazy: a command imports only what it runs (start-up time)
    from evsim.output.alongside import early

    return children.enter_context(
        early(
            _prepare_figures,
            _draw_figures,
            "drawing the report's figures",
            inline=os.environ.get("EVSIM_FIGURES_INLINE") == "1",
        )
    )


def _recording_early(
    args: argparse.Namespace, sc: Any, stage: Any, children: contextlib.ExitStack
) -> Any:
    """The child that writes the Rerun recording, forked now, before the runs (None: none
    asked for): it imports Rerun while they run (:func:`evsim.output.recording.recording_early`)."""
    if "rrd" not in _wanted(args, sc):
        return None
    # lazy: a command imports only what it runs (start-up time)
    from evsim.output.recording import recording_early

    with stage.writing("the Rerun recording"):  # an unwritable target fails here, at once
        return children.enter_context(recording_early(stage.path(_ARTEFACT_FILES["rrd"])))


def _prepare_figures() -> None:
    # lazy: the report (jinja2, matplotlib) is loaded in the child that draws its figures
    from evsim.output.report import prepare_figures

    prepare_figures()


def _draw_figures(sr: Any) -> Any:
    # lazy: as above
    from evsim.output.report import draw_scenario_figures

    return draw_scenario_figures(sr)


def _write_outputs(
    args: argparse.Namespace,
    sc: Any,
    sr: Any,
    stage: Any,
    results_document: Any,
    say: Any = None,
    *,
    figures: Any = None,
    recording: Any = None,
) -> dict[str, float]:
    """Write every requested artefact to the staging folder; return the time of each kind.

    ``say`` (progress on a terminal; None: none) hears of each stage as it starts.
    ``figures``: where the report's figures come from (:func:`_figures_early`'s job's
    result; None: drawn here, by the report). ``recording``: the child writing the
    recording (:func:`_recording_early`, given the results) when one is wanted, waited
    for at the end.
    """
    progress = say is not None
    say = say or (lambda s: None)
    want = _wanted(args, sc)
    timings: dict[str, float] = {}
    if "results" in want:
        say("  writing results.json")
        with stage.writing(_ARTEFACT_FILES["results"]):
            stage.write_json(_ARTEFACT_FILES["results"], results_document(sr))
    with stage.writing("the Rerun recording"):
        if "rrd" in want:
            # its child (forked before the runs, given the results) writes it while this
            # process makes the Parquet files and the report; waited for below
            say("  writing the Rerun recording (recording.rrd), alongside the report")
        if "parquet" in want:
            t = time.perf_counter()
            # polars is loaded here, once the children above are forked (0.3 s of import off
            # the path to the figures), unless the studies loaded it before the runs
            _warm_up_polars()
            # lazy: a command imports only what it runs (start-up time)
            from evsim.output.tables import series_frame, write_parquet

            say("  writing the time series (Parquet)")
            with stage.writing("the time series (Parquet)"):
                for o in [*sr.runs, *sr.variation_runs]:
                    if o.result.series is not None:
                        write_parquet(series_frame(o), stage.path(_series_file(o.id)))
                for st in sr.studies:
                    st.write(stage)
            timings["parquet"] = time.perf_counter() - t
        if "html" in want or "pdf" in want:
            t = time.perf_counter()
            # lazy: a command imports only what it runs (start-up time)
            from evsim.output.report import render_report

            say("  making the report: collecting its tables")
            # the report's stages are told through the timings it records
            stages = (
                {"timings": _ReportProgress(say, "html" in want, "pdf" in want)} if progress else {}
            )
            with stage.writing("the report"):
                render_report(
                    sr,
                    stage.path(_ARTEFACT_FILES["html"]) if "html" in want else None,
                    stage.path(_ARTEFACT_FILES["pdf"]) if "pdf" in want else None,
                    figures=figures,
                    **stages,
                )
            timings["report"] = time.perf_counter() - t
        if "rrd" in want:
            say("  finishing the Rerun recording")
            recording.result()  # raises what it failed with (a full disk: exit 2, above)
            timings["recording wait"] = recording.waited_s
    return timings


def _interrupt_behind(e: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM an exception stands for, if it was raised by one (None: not).

    A signal's handler raises where Python code runs, and numba runs some inside
    a compiled call (it unpickles constants there): the KeyboardInterrupt (or
    :class:`Signalled`) raised there comes out as numba's ``SystemError: ...
    returned a result with an exception set``, caused by it. That is the
    interrupt, not a fault of evsim's.
    """
    seen: set[int] = set()
    x: BaseException | None = e
    while x is not None and id(x) not in seen:
        if isinstance(x, KeyboardInterrupt):
            return x
        seen.add(id(x))
        x = x.__cause__ or x.__context__
    return None


def _warm_up_polars() -> None:
    """Import polars and make it load NumPy's C API now, not inside the first Parquet file.

    polars (Rust) loads it by running Python code the first time it reads a NumPy
    array; a Ctrl-C that lands there raises inside that code, and the Rust side
    panics (a traceback, and no clean exit 130). So SIGINT, SIGTERM and SIGHUP are
    held while it happens (:func:`evsim.output.artefacts.hold_signals`: a blocked
    signal would still reach Python through another thread) and delivered once it
    is done; afterwards no Python code runs inside those calls.
    """
    global _polars_warm
    if _polars_warm:  # once per process is enough
        return
    import numpy as np

    # lazy: a command imports only what it runs (start-up time)
    from evsim.output.artefacts import hold_signals, signal_message

    with hold_signals() as held:
        import polars as pl

        pl.Series("warm_up", np.zeros(1))
        _polars_warm = True
    held.deliver(signal_message)


_polars_warm = False


def _safe(run_id: str) -> str:
    return "".join(c if c.isalnum() or c in "_-.=" else "_" for c in run_id).replace("@", "_at_")


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _table(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    align: str,
    *,
    wrap: dict[int, int] | None = None,
) -> list[str]:
    """Lines of a table whose columns are as wide as their widest cell, two spaces apart.

    ``align`` has one ``<`` (left) or ``>`` (right) per column. A cell of a column in
    ``wrap`` (index -> width) longer than that width is wrapped onto continuation
    lines, never cut.
    """
    wrap = wrap or {}
    cells = [
        [
            (textwrap.wrap(c, wrap[i]) or [""]) if i in wrap and len(c) > wrap[i] else [c]
            for i, c in enumerate(r)
        ]
        for r in rows
    ]
    widths = [
        max([len(h)] + [len(line) for r in cells for line in r[i]]) for i, h in enumerate(headers)
    ]

    def line(values: Sequence[str]) -> str:
        return "  ".join(
            v.rjust(w) if a == ">" else v.ljust(w)
            for v, w, a in zip(values, widths, align, strict=True)
        ).rstrip()

    out = [line(headers)]
    for r in cells:
        for k in range(max(len(c) for c in r)):
            out.append(line([c[k] if k < len(c) else "" for c in r]))
    return out


def _threshold_keys(summaries: list[dict[str, Any]]) -> list[str]:
    """The consumption labels ("80", "100") the runs report ranges at, in order of depth."""
    keys: dict[str, None] = {}
    for s in summaries:
        for k in s["range_km"] or {}:
            keys[k] = None
        for k in s["reference_range_km"] or {}:
            keys[k] = None

    def depth(k: str) -> float:
        try:
            return float(k)
        except ValueError:
            return math.inf

    return sorted(keys, key=depth)


def _run_rows(sr: Any) -> list[str]:
    """The run table: ranges (and the reference's, where a run has one) and both energies."""
    summaries = [o.summary() for o in sr.runs]
    keys = _threshold_keys(summaries)
    with_ref = any(s["reference_range_km"] for s in summaries)
    headers = ["run", "input"]
    align = "<<"
    for k in keys:
        headers.append(f"range {k} %")
        align += ">"
        if with_ref:
            headers += ["paper" if sr.claims else "ref.", "dev %"]
            align += ">>"
    # energy_wh_per_km is at the battery terminals, energy_cell_wh_per_km inside the cells
    # (terminal energy + the pack's own I^2 R loss): results.json names them so too
    headers += ["Wh/km terminals", "Wh/km cells"]
    align += ">>"
    rows: list[list[str]] = []
    notes: dict[int, list[str]] = {}
    for o, s in zip(sr.runs, summaries, strict=True):
        rk = s["range_km"] or {}
        ref = s["reference_range_km"] or {}
        dev = s["range_deviation_pct"] or {}
        row = [o.id, s["input"]["description"]]
        for k in keys:
            row.append(_fmt(rk.get(k)))
            if with_ref:
                row += [_fmt(ref.get(k)), _fmt(dev.get(k), "+.1f")]
        row += [_fmt(s["energy_wh_per_km"], ".1f"), _fmt(s.get("energy_cell_wh_per_km"), ".1f")]
        rows.append(row)
        extra = [f"note: {n}" for n in o.notes()]  # what the run took from a trip's notes
        extra += [f"! {w}" for w in s.get("warnings") or []]  # as results.json has them
        notes[len(rows) - 1] = extra
    # the input column wraps beyond 40 characters (never cut); the rest widen to fit
    lines = _table(headers, rows, align, wrap={1: 40})
    out = [lines[0]]
    # re-attach each run's warnings below its (possibly wrapped) lines
    body = lines[1:]
    pos = 0
    indent = " " * (max(len(headers[0]), *(len(o.id) for o in sr.runs)) + 2)  # the input column
    for r_i, row in enumerate(rows):
        height = max(1, len(textwrap.wrap(row[1], 40)) if len(row[1]) > 40 else 1)
        out += body[pos : pos + height]
        pos += height
        out += [indent + n for n in notes[r_i]]
    return out


def _print_summary(
    sr: Any, out: Path, written: list[Path], t_sim: float, timings: dict[str, float], t_total: float
) -> None:
    _echo(f"\n{sr.scenario.title}")
    for w in sr.warnings:  # the scenario's own (results.json warnings)
        _echo(f"! {w}")
    if sr.runs:
        for line in _run_rows(sr):
            _echo(line)
    if sr.variations:
        with_ref = any(
            v["reference_after_km"] is not None or v["reference_change_pct"] is not None
            for v in sr.variations
        )
        ref = "paper" if sr.claims else "ref."
        headers = ["parameter", "run", "from", "to", "before km", "after km"]
        headers += [ref] if with_ref else []
        headers += ["change %"] + ([f"{ref} %"] if with_ref else [])
        rows = []
        for v in sr.variations:
            row = [
                v["parameter"],
                v["run"],
                format(v["from"], ".4g"),
                format(v["to"], ".4g"),
                _fmt(v["range_before_km"]),
                _fmt(v["range_after_km"]),
            ]
            row += [_fmt(v["reference_after_km"])] if with_ref else []
            row += [_fmt(v["change_pct"], "+.1f")]
            row += [_fmt(v["reference_change_pct"], "+.1f")] if with_ref else []
            rows.append(row)
        _echo()
        for line in _table(headers, rows, "<<" + ">" * (len(headers) - 2)):
            _echo(line)
    if sr.claims:
        groups = (
            ("claims of the paper:", [c for c in sr.claims if c.get("source", "paper") != "evsim"]),
            ("evsim's own inferences:", [c for c in sr.claims if c.get("source") == "evsim"]),
        )
        for title, claims in groups:
            if claims:
                _echo(f"\n{title}")
                for c in claims:
                    _echo(f"  [{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['evsim']}")
    for st in sr.studies:
        st.print_summary()
    _echo(
        f"\nwrote {len(written)} file(s) to {out}/ in {t_total:.2f} s (simulation {t_sim:.2f} s"
        + "".join(f", {k} {v:.2f} s" for k, v in timings.items())
        + ")"
    )
