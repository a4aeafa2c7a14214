"""Starting points for one's own car, written from the formats' own declarations.

Three texts come from the specs (:data:`evsim.inputs.vehicle.VEHICLE_SPEC`,
:func:`evsim.inputs.scenario.scenario_spec`), so none can drift from what the
loaders accept:

* :func:`vehicle_reference_markdown`: the reference tables of ``docs/vehicles.md``
  (every table and key with unit, bounds, default and meaning);
* :func:`starter_vehicle_toml` and :func:`starter_scenario_toml`: the files
  ``evsim init`` writes, every key present (unused ones commented out) with a
  comment giving its meaning, unit and bounds, the values those of a bundled vehicle;
* :func:`cycle_scenario`: the scenario ``evsim CYCLE.csv`` runs, a first look at a
  cycle file on a bundled (or given) vehicle with the default stops.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

from evsim.inputs.cycles import read_cycle_csv
from evsim.inputs.motor_maps import is_map_name
from evsim.inputs.scenario import Scenario, load_scenario, scenario_spec
from evsim.inputs.spec import REQUIRED, AnyOf, Bool, List, Node, Num, Str, Table
from evsim.inputs.vehicle import (
    VEHICLE_SPEC,
    bundled_vehicle_names,
    load_vehicle_data,
    read_toml,
    resolve_vehicle_path,
)

#: The bundled vehicle ``evsim init`` and ``evsim CYCLE.csv`` start from by default.
DEFAULT_PRESET = "e2o"

# ----------------------------------------------------------------- describing a node


def _bounds(node: Num) -> str:
    lo = hi = ""
    if node.minimum is not None:
        lo = f"{'>' if node.exclusive_minimum else '>='} {node.minimum:g}"
    if node.maximum is not None:
        hi = f"{'<' if node.exclusive_maximum else '<='} {node.maximum:g}"
    return " and ".join(b for b in (lo, hi) if b)


def _kind(node: Node) -> tuple[str, str, str]:
    """(type, unit, bounds) of a node, for the reference table and the comments."""
    if isinstance(node, Num):
        unit = "" if node.unit in ("-", "") else node.unit
        return ("integer" if node.integer else "number", unit, _bounds(node))
    if isinstance(node, Str):
        return ("string", "", ("one of " + ", ".join(node.choices)) if node.choices else "")
    if isinstance(node, Bool):
        return ("true/false", "", "")
    if isinstance(node, List):
        t, unit, bounds = _kind(node.item)
        if isinstance(node.item, List):  # a grid: list of lists
            _, unit, bounds = _kind(node.item.item)
            rows = f"at least {node.min_items} rows of at least {node.item.min_items} values"
            return (f"list of lists of {_kind(node.item.item)[0]}s", unit, f"{bounds}; {rows}")
        t = f"list of {t}s"
        size = f"at least {node.min_items} item{'s' if node.min_items > 1 else ''}"
        size = size if node.min_items else ""
        parts = [b for b in (bounds, size) if b]
        return (t, unit, "; ".join(dict.fromkeys(parts)))
    if isinstance(node, AnyOf):
        return (node.expected or " or ".join(_kind(o)[0] for o in node.options), "", "")
    if isinstance(node, Table):
        return ("table", "", "")
    return ("value", "", "")


def _default(node: Node) -> str:
    if node.default is REQUIRED:
        return "required"
    if node.default is None:
        return "optional"
    return _toml(node.default)


def _doc(node: Node) -> str:
    doc = node.doc
    if isinstance(node, List) and not doc:
        doc = node.item.doc
    return doc


def describe_node(node: Node) -> tuple[str, str, str, str, str]:
    """(type, unit, bounds, default, meaning) of a spec node, as the reference lists them."""
    kind, unit, bounds = _kind(node)
    return kind, unit, bounds, _default(node), _doc(node)


# ------------------------------------------------------------ the reference tables


def vehicle_reference_markdown() -> str:
    """The reference part of ``docs/vehicles.md``: every table and key of a vehicle file."""
    out = [
        "| key | type | unit | bounds | default | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for key, node in VEHICLE_SPEC.fields.items():
        if not isinstance(node, Table):
            out.append(_md_row(key, node))
    for key, node in VEHICLE_SPEC.fields.items():
        if isinstance(node, Table):
            _md_table(out, key, node)
    return "\n".join(out) + "\n"


def _md_row(key: str, node: Node) -> str:
    t, unit, bounds = _kind(node)
    cells = [f"`{key}`", t, unit or "-", bounds or "-", _default(node), _doc(node) or "-"]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _md_table(out: list[str], path: str, node: Table) -> None:
    presence = {REQUIRED: "", None: " (optional table)"}.get(node.default, "")
    out += ["", f"### `[{path}]`{presence}", ""]
    if node.doc:
        out += [node.doc + ".", ""]
    if node.values is not None and not node.fields:
        t, unit, _ = _kind(node.values)
        out += [
            f'Any key (`"section.key" = ...`); each value: {t}{", " + unit if unit else ""}.',
            "",
        ]
        return
    out += ["| key | type | unit | bounds | default | meaning |", "|---|---|---|---|---|---|"]
    subtables = []
    for key, sub in node.fields.items():
        if isinstance(sub, Table):
            subtables.append((key, sub))
            out.append(f"| `{key}` | table | - | - | {_default(sub)} | see `[{path}.{key}]` |")
        else:
            out.append(_md_row(key, sub))
    for key, sub in subtables:
        _md_table(out, f"{path}.{key}", sub)


# ---------------------------------------------------------------- writing TOML


def _toml(value: Any) -> str:
    """A value as TOML text (inline)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON's escapes are TOML's
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def _comment(node: Node) -> str:
    t, unit, bounds = _kind(node)
    parts = [_doc(node) or t]
    if unit:
        parts[0] += f" [{unit}]"
    if bounds:
        parts.append(bounds)
    d = _default(node)
    parts.append(d if d in ("required", "optional") else f"default {d}")
    return "# " + "; ".join(parts)


def _emit(
    lines: list[str],
    spec: Table,
    values: dict[str, Any] | None,
    path: str,
    *,
    notes: dict[str, str] | None = None,
    examples: dict[str, Any] | None = None,
    skip: tuple[str, ...] = (),
) -> None:
    """Write the keys of table ``spec`` (then its sub-tables); ``values`` None: all commented out.

    A key whose value is None (an optional key not set) is written commented out,
    with its value from ``examples`` (by dotted path) where one is given.
    """
    notes = notes or {}
    examples = examples or {}
    off = "" if values is not None else "# "
    subtables: list[tuple[str, Table]] = []
    for key, node in spec.fields.items():
        if key in skip:
            continue
        full = f"{path}.{key}" if path else key
        if isinstance(node, Table):
            subtables.append((key, node))
            continue
        lines.append(("#" if off else "") + _comment(node))
        if full in notes:
            lines.append(f"{off}#   {notes[full]}")
        value = None if values is None else values.get(key)
        if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
            lines += [f"{key} = [", *(f"    {_toml(v)}," for v in value), "]"]  # a grid: by row
        elif value is not None:
            lines.append(f"{key} = {_toml(value)}")
        else:
            ex = examples.get(full)
            if ex is None and getattr(node, "choices", None):  # a word: its first choice
                ex = node.choices[0]
            lines.append(f"# {key} = {_toml(ex) if ex is not None else ''}".rstrip())
    for key, node in subtables:
        full = f"{path}.{key}" if path else key
        sub = None if values is None else values.get(key)
        live = sub is not None
        lines.append("")
        lines.append(("" if live else "# ") + f"[{full}]  # {node.doc}".rstrip(" #"))
        if node.values is not None and not node.fields:  # a map: overrides, sources
            for k, v in (sub or {}).items():
                lines.append(f"{_key(k)} = {_toml(v)}")
            for k, v in (examples.get(full) or {}).items():
                lines.append(f"# {_key(k)} = {_toml(v)}")
            continue
        _emit(lines, node, sub if live else None, full, notes=notes, examples=examples)


# ----------------------------------------------------------------- evsim init


def _preset_path(preset: str) -> Path:
    return resolve_vehicle_path(preset, None, key="--from")


def starter_vehicle_toml(preset: str = DEFAULT_PRESET) -> str:
    """A vehicle file for one's own car: every key of the format, the values of ``preset``."""
    path = _preset_path(preset)
    data = load_vehicle_data(path)
    raw = read_toml(path, "vehicle file")
    sources = dict(raw.get("sources") or {})
    title = data["name"]
    data = {**data, "name": "My car", "description": f"Started from evsim's {title} ({preset})"}
    mp = (data.get("motor") or {}).get("map")
    if (
        isinstance(mp, str)
        and mp
        and not is_map_name(mp)
        and not Path(mp).expanduser().is_absolute()
    ):
        # a map path is relative to the file it is written in: from a vehicle file elsewhere
        # (--from path/to/car.toml) it would not be found beside the new one
        data = {**data, "motor": {**data["motor"], "map": str((path.parent / mp).resolve())}}
    lines = [
        "# A vehicle file for your own car (evsim vehicle format; docs/vehicles.md).",
        f"# Written by 'evsim init --from {preset}': the values are those of {title}.",
        "# Change them to your car's; every key is listed with its meaning, unit, bounds and",
        "# default. A commented-out key or table is optional (the default applies).",
        "# Paths in this file (motor.map) are relative to this file; a name without a path",
        "# (e2o_asm) is one of evsim's bundled motor maps ('evsim vehicles' lists them).",
        "",
    ]
    examples = {
        "tyres.diameter_m": 0.6,
        "motor.constant_efficiency": 0.9,
        "vehicle.top_speed_kmh": 150.0,
        "vehicle.acceleration_0_60_s": 5.0,
        "tyres.size": "205/55 R16",
        "motor.map": "e2o_asm",
        "vehicle.coastdown.a_n": 150.0,
        "vehicle.coastdown.b_n_per_mps": 1.0,
        "vehicle.coastdown.c_n_per_mps2": 0.4,
        "motor.loss_model.copper_w_per_nm2": 1.8,
        "motor.loss_model.iron_w_per_radps": 0.003,
        "motor.loss_model.windage_w_per_radps3": 0.0,
        "motor.loss_model.constant_w": 450.0,
        "motor.loss_model.base_speed_rpm": 4000.0,
        "battery.ocv_table.soc": [0.0, 0.5, 1.0],
        "battery.ocv_table.ocv_v": [330.0, 370.0, 400.0],
        "battery.ocv_table.source": "",
        "battery.resistance_table.soc": [0.0, 1.0],
        "battery.resistance_table.temperature_c": [0.0, 25.0],
        "battery.resistance_table.resistance_ohm": [[0.3, 0.1], [0.3, 0.1]],
        "battery.resistance_table.source": "",
        "battery.charge_limit.soc": [0.0, 0.9, 1.0],
        "battery.charge_limit.temperature_c": [0.0, 25.0],
        "battery.charge_limit.max_charge_power_w": [
            [10000.0, 50000.0],
            [10000.0, 50000.0],
            [0.0, 0.0],
        ],
        "battery.charge_limit.source": "",
        "auxiliary.hvac_model.heating_threshold_c": 18.0,
        "auxiliary.hvac_model.heating_w_per_k": 150.0,
        "auxiliary.hvac_model.heating_max_w": 6000.0,
        "auxiliary.hvac_model.cooling_threshold_c": 22.0,
        "auxiliary.hvac_model.cooling_w_per_k": 50.0,
        "auxiliary.hvac_model.cooling_max_w": 2500.0,
        "auxiliary.hvac_model.source": "",
    }
    notes = {
        "motor.map": "exactly one of motor.map, [motor.loss_model], motor.constant_efficiency",
        # the e2o's recuperation is the paper's idealisation: a real car's is limited (a probe
        # took a Leaf's range from the template as it came: 72 % of the traction recovered)
        "regen.fraction": "1 with no limits is the paper's idealisation; the bmw_i3_60ah "
        "preset's fitted recuperation is fraction 0.68, max_power_w 50 kW, a fade below 5 km/h",
    }
    body: list[str] = []
    _emit(body, VEHICLE_SPEC, data, "", notes=notes, examples=examples, skip=("sources",))
    lines += body
    lines += [
        "",
        "[sources]  # where each value comes from (shown in the report): parameter path = text",
        f"# {title}'s sources, for the values it has; replace them with yours:",
    ]
    lines += [f"# {_key(k)} = {_toml(v)}" for k, v in sources.items()]
    return "\n".join(lines) + "\n"


#: The runs of the starter scenario: a type-approval cycle, a city cycle and a steady speed.
_STARTER_RUNS: tuple[dict[str, Any], ...] = (
    {"id": "wltc", "name": "WLTC class 3b", "cycle": "wltc_class3b"},
    {"id": "city", "name": "Artemis urban", "cycle": "artemis_urban"},
    {"id": "const50", "name": "Constant 50 km/h", "constant": {"speed_kmh": 50.0}},
)


def starter_scenario_toml(name: str, vehicle_file: str) -> str:
    """A scenario for one's own car on ``vehicle_file`` (a path relative to the scenario)."""
    spec = scenario_spec()
    values: dict[str, Any] = {
        "scenario": {
            "name": name,
            "title": f"{name}: range and consumption",
            "description": "My car on a type-approval cycle, a city cycle and a steady speed.",
            "reference": "",
        },
        "vehicle": {"preset": vehicle_file, "overrides": {}},
        "road": {"slope_pct": 0.0},
        "loads": {"payload_kg": 0.0, "auxiliary_w": None, "hvac": "auto"},
        "simulation": {"trace_miss": "ignore", "dt_s": None, "tolerance_kmh": 2.0},
        "stop": {"soc": [0.2, 0.0]},
        "performance": {"slopes_pct": [0.0, 5.0, 10.0], "accel_to_kmh": 60.0},
        "claims": False,
        "outputs": {"dir": None, "artefacts": ["results", "parquet", "rrd", "html", "pdf"]},
    }
    examples = {
        "vehicle.overrides": {"vehicle.mass_kg": 1500.0},
        "loads.auxiliary_w": 500.0,
        "simulation.dt_s": 1.0,
        "simulation.memory_budget_gb": 4.0,
        "stop.distance_km": 300.0,
        "stop.time_s": 36000.0,
        "stop.laps": 10,
        "analytic_check.speed_kmh": 50.0,
        "outputs.dir": "reports/my_car",
    }
    lines = [
        "# A scenario for your own car (scenarios/README.md; 'evsim schema' lists every key).",
        "# Run it: evsim THIS_FILE.toml   (outputs in reports/<scenario.name> unless --out)",
        "# Every key is listed with its meaning, unit, bounds and default; commented-out keys",
        "# and tables are optional.",
        "",
    ]
    top = Table(
        fields={k: n for k, n in spec.fields.items() if k not in ("runs", "variations", "studies")}
    )
    body: list[str] = []
    # top-level keys (claims) must come before the first table
    _emit(body, top, values, "", examples=examples)
    lines += body
    run_spec = spec.fields["runs"]
    if not (isinstance(run_spec, List) and isinstance(run_spec.item, Table)):
        raise TypeError("scenario_spec()'s runs is not a list of tables")
    run_examples = {
        "runs.initial_soc": 0.9,
        "runs.trace_miss": "follow",
        "runs.dt_s": 1.0,
        "runs.name": "My run",
        "runs.cycle": "wltc_class3b",
        "runs.events": [{"at_distance_km": 10.0, "set": {"slope_pct": 3.0}, "label": "hill"}],
        "runs.constant.speed_kmh": 50.0,
        "runs.constant.duration_s": 3600.0,
        "runs.constant.distance_km": 50.0,
        "runs.stop.soc": [0.2, 0.0],
        "runs.stop.distance_km": 100.0,
        "runs.stop.time_s": 7200.0,
        "runs.stop.laps": 3,
        "runs.road.slope_pct": 2.0,
        "runs.loads.payload_kg": 75.0,
        "runs.loads.auxiliary_w": 500.0,
        "runs.loads.hvac": "none",
        "runs.overrides": {"drivetrain.gear_ratio": 10.5},
        "runs.reference.energy_wh_per_km": 150.0,
        "runs.reference.source": "my own measurements",
        "runs.reference.range_km": {"80": 250.0, "100": 310.0},
    }
    for i, run in enumerate(_STARTER_RUNS):
        lines += ["", "[[runs]]  # " + run_spec.item.doc]
        if i == 0:
            _emit(lines, run_spec.item, _run_values(run), "runs", examples=run_examples)
        else:
            lines += [f"{k} = {_toml(v)}" for k, v in run.items()]
    lines += [
        "",
        "# Table III style variations (one parameter from -> to on listed runs) and parameter",
        "# studies (oat, grid, random, calibration): see scenarios/README.md, 'evsim schema' and",
        "# scenarios/study_*.toml. A variation looks like this:",
        "# [[variations]]",
        '# parameter = "vehicle.mass_kg"   # any path of evsim schema\'s vehicle.overrides',
        "# to = 1600.0",
        '# runs = ["wltc"]',
    ]
    return "\n".join(lines) + "\n"


def _run_values(run: dict[str, Any]) -> dict[str, Any]:
    """Every key of a run's table, those the run does not set as None (written commented)."""
    return {
        "id": run["id"],
        "name": run.get("name"),
        "cycle": run.get("cycle"),
        "repeat": True,
        "record": True,
        "note": "",
    }


def write_starter(folder: Path, preset: str = DEFAULT_PRESET) -> tuple[Path, Path]:
    """Write ``vehicle.toml`` and ``scenario.toml`` into ``folder``; refuse to overwrite.

    Returns the two paths. Raises :class:`~evsim.errors.InputError` (one line) when
    either file exists or ``preset`` is not a bundled vehicle, writing nothing.
    """
    # lazy: only init writes files; the error class is foundation
    from evsim.errors import OutputError

    vehicle, scenario = folder / "vehicle.toml", folder / "scenario.toml"
    for p in (vehicle, scenario):
        if p.exists() or p.is_symlink():
            raise OutputError(
                "exists; evsim init does not overwrite",
                file=p,
                expected="a folder without vehicle.toml and scenario.toml (evsim init OTHER_FOLDER)",
            )
    name = _folder_name(folder)
    vehicle_text = starter_vehicle_toml(preset)
    scenario_text = starter_scenario_toml(name, "vehicle.toml")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with vehicle.open("x", encoding="utf-8") as f:
            f.write(vehicle_text)
        with scenario.open("x", encoding="utf-8") as f:
            f.write(scenario_text)
    except OSError as e:
        raise OutputError(
            f"cannot write the starter files: {e.strerror or e}",
            file=folder,
            expected="a folder you can write",
        ) from None
    return vehicle, scenario


def _folder_name(folder: Path) -> str:
    """A scenario name from the folder's name (letters, digits, _ - .), else my_car."""
    stem = folder.resolve().name
    clean = "".join(c if c.isalnum() or c in "_-." else "_" for c in stem).strip("._")
    return clean or "my_car"


# ------------------------------------------------------------- evsim CYCLE.csv


def cycle_scenario(cycle_csv: Path, vehicle: str = DEFAULT_PRESET) -> Scenario:
    """A first-look scenario: ``cycle_csv`` repeated on ``vehicle`` until the default stops.

    ``vehicle`` is a bundled name or a vehicle file path (relative to the current
    folder). The scenario's name is the cycle's file stem (so its outputs go to
    ``reports/<stem>``), its file the cycle file (results.json records it).
    Errors in the cycle name the cycle file (it is read here first).
    """
    cycle_csv = Path(cycle_csv)
    read_cycle_csv(cycle_csv)  # its errors name the cycle file, not a generated scenario
    if vehicle not in bundled_vehicle_names():
        vehicle = str(resolve_vehicle_path(vehicle, Path.cwd(), key="--vehicle"))
    name = "".join(c if c.isalnum() or c in "_-." else "_" for c in cycle_csv.stem) or "cycle"
    run_id = name.strip(".") or "cycle"
    text = "\n".join(
        [
            "[scenario]",
            f"name = {_toml(name)}",
            f"title = {_toml(f'{cycle_csv.name}: a first look')}",
            f"description = {_toml(f'The cycle file {cycle_csv.name}, repeated until the default stops.')}",
            "[vehicle]",
            f"preset = {_toml(vehicle)}",
            "[[runs]]",
            f"id = {_toml(run_id)}",
            f"name = {_toml(cycle_csv.stem)}",
            f"cycle = {_toml(str(cycle_csv.resolve()))}",
            "",
        ]
    )
    with tempfile.TemporaryDirectory(prefix="evsim-cycle-") as tmp:
        p = Path(tmp) / f"{name}.toml"
        p.write_text(text, encoding="utf-8")
        sc = load_scenario(p)
    return replace(
        sc,
        file=str(cycle_csv.resolve()),
        sha256=hashlib.sha256(cycle_csv.read_bytes()).hexdigest(),
        base_dir=cycle_csv.resolve().parent,
    )
