"""Vehicle files (TOML): spec, strict loading, parameter paths and overrides.

A vehicle is addressed parameter by parameter with dotted paths that mirror
the file's tables: ``vehicle.mass_kg``, ``drivetrain.gear_ratio``,
``motor.power_max_w``, ``battery.capacity_ah`` ... Scenarios override them and
studies vary them by the same paths.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
import weakref
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evsim.errors import MapError, ScenarioError, did_you_mean
from evsim.inputs.motor_maps import (
    MAX_SPEED_RPM,
    MAX_TORQUE_NM,
    grid_row,
    is_map_name,
    read_map_csv,
    resolve_map,
)
from evsim.inputs.spec import (
    MAX_NESTING,
    Bool,
    List,
    Num,
    Str,
    Table,
    flatten,
    nesting_depth,
    resolve_path,
)
from evsim.model.components import (
    Battery,
    Chassis,
    Coastdown,
    EfficiencyMap,
    Environment,
    Gearbox,
    HvacModel,
    LossModel,
    Motor,
    Regen,
    Table1D,
    Table2D,
    Tyres,
    Vehicle,
)
from evsim.physics.drivetrain import parse_tyre_size, tyre_diameter_m
from evsim.resources import data_dir

INF = math.inf
_pos = {"minimum": 0.0, "exclusive_minimum": True}
_eff = {"minimum": 0.0, "maximum": 1.0, "exclusive_minimum": True}
_soc_axis = List(
    item=Num(doc="SOC (fraction)", minimum=0.0, maximum=1.0),
    min_items=2,
    doc="SOC points (fraction), strictly increasing",
)
_temp_axis = List(
    item=Num(unit="°C", doc="Pack temperature", minimum=-60.0, maximum=100.0),
    min_items=2,
    doc="Pack temperatures, strictly increasing",
)


def _grid(unit: str, doc: str, **bounds: Any) -> List:
    return List(
        item=List(item=Num(unit=unit, **bounds), min_items=2),
        min_items=2,
        doc=f"{doc}: one row per SOC point, one value per temperature",
    )


VEHICLE_SPEC = Table(
    doc="An evsim vehicle file",
    fields={
        "name": Str(doc="Display name", default="vehicle"),
        "description": Str(doc="Free text", default=""),
        "vehicle": Table(
            doc="Body and mass",
            fields={
                "mass_kg": Num(unit="kg", doc="Total mass m, everything carried included", **_pos),
                "frontal_area_m2": Num(unit="m^2", doc="Frontal area A", **_pos),
                "drag_coefficient": Num(doc="Drag coefficient c_w", **_pos),
                "rotating_mass_factor": Num(
                    doc="Rotating-mass factor lambda (>= 1)", minimum=1.0, maximum=3.0, default=1.0
                ),
                "rotating_mass_in_inertia": Bool(
                    doc="Use lambda in the simulated inertia force", default=True
                ),
                "top_speed_kmh": Num(
                    unit="km/h",
                    doc="Maker's top speed (reported; the motor's speed limit binds)",
                    default=None,
                    **_pos,
                ),
                "acceleration_0_60_s": Num(
                    unit="s", doc="Maker's 0-60 km/h time (reported)", default=None, **_pos
                ),
                "coastdown": Table(
                    doc="Road load F = A + B v + C v^2 from a coast-down test (SI units); "
                    "replaces drag, rolling and bearing resistance (eqs. 1-4)",
                    default=None,
                    fields={
                        "a_n": Num(unit="N", doc="A (constant term)", minimum=0.0, maximum=1e5),
                        "b_n_per_mps": Num(
                            unit="N/(m/s)", doc="B (linear term)", minimum=0.0, maximum=1e4
                        ),
                        "c_n_per_mps2": Num(
                            unit="N/(m/s)^2", doc="C (quadratic term)", minimum=0.0, maximum=1e3
                        ),
                    },
                ),
            },
        ),
        "environment": Table(
            doc="Gravity, air, wind",
            fields={
                "gravity_mps2": Num(
                    unit="m/s^2", doc="Gravitational acceleration g", default=9.81, **_pos
                ),
                "air_density_kgpm3": Num(unit="kg/m^3", doc="Air density rho", default=1.2, **_pos),
                "wind_mps": Num(
                    unit="m/s",
                    doc="Head wind (positive against the vehicle)",
                    default=0.0,
                    minimum=-50.0,
                    maximum=50.0,
                ),
                "ambient_temperature_c": Num(
                    unit="°C",
                    doc="Ambient temperature where no input gives it over time (HVAC model)",
                    default=20.0,
                    minimum=-60.0,
                    maximum=60.0,
                ),
                "air_density_from_temperature": Bool(
                    doc="Air density from the ambient temperature (ideal gas at 101325 Pa) "
                    "instead of air_density_kgpm3",
                    default=False,
                ),
                "road_wet": Bool(
                    doc="The road is wet (a run's input, e.g. from a trip's weather notes): "
                    "tyres.rolling_wet_factor applies",
                    default=False,
                ),
            },
        ),
        "tyres": Table(
            doc="Tyres, rolling resistance and bearing friction",
            fields={
                "size": Str(doc="ISO size, e.g. '155/70 R13' (gives the diameter)", default=None),
                "diameter_m": Num(
                    unit="m",
                    doc="Wheel diameter (overrides the size)",
                    default=None,
                    minimum=0.1,
                    maximum=3.0,
                ),
                "rolling_f0": Num(
                    doc="Rolling resistance f_R0 in f_R = f_R0 + f_R1 (v/100 km/h) + f_R4 (v/100 km/h)^4, eq. (3)",
                    minimum=0.0,
                    maximum=0.1,
                ),
                "rolling_f1": Num(
                    doc="f_R1 of eq. (3): the term linear in v/100 km/h",
                    minimum=0.0,
                    maximum=0.1,
                    default=0.0,
                ),
                "rolling_f4": Num(
                    doc="f_R4 of eq. (3): the term in (v/100 km/h)^4",
                    minimum=0.0,
                    maximum=0.1,
                    default=0.0,
                ),
                "bearing_k_b": Num(
                    doc="Bearing/mechanical friction k_B of eq. (4): F_B = m g k_B while moving",
                    minimum=0.0,
                    maximum=0.1,
                    default=0.0,
                ),
                "rolling_temperature_coefficient_per_k": Num(
                    unit="1/K",
                    doc="temperature coefficient K_t (ISO 28580): f_r(T) = f_r e^(K_t (25 °C - T)) "
                    "(0.008 for passenger-car tyres; 0 = none)",
                    default=0.0,
                    minimum=0.0,
                    maximum=0.02,
                ),
                "rolling_wet_factor": Num(
                    doc="Factor on the rolling coefficient on a wet road (environment.road_wet): "
                    "water displaced by the tread; 1 = none",
                    default=1.0,
                    minimum=0.5,
                    maximum=3.0,
                ),
            },
        ),
        "drivetrain": Table(
            doc="Single-speed gearbox",
            fields={
                "gear_ratio": Num(doc="Gear ratio i (motor speed / wheel speed)", **_pos),
                "gearbox_efficiency": Num(doc="Gearbox efficiency eta_g, both directions", **_eff),
            },
        ),
        "motor": Table(
            doc="Motor + inverter: exactly one of map, loss_model, constant_efficiency",
            fields={
                "map": Str(
                    doc="Motor + inverter efficiency map: a bundled map's name (e2o_asm, "
                    "bmw_i3_psm; evsim vehicles lists them) or a CSV path "
                    "(speed_rpm,torque_nm,efficiency) relative to this vehicle file",
                    default=None,
                    path=True,
                ),
                "loss_model": Table(
                    doc="Physical loss model instead of a map",
                    default=None,
                    fields={
                        "copper_w_per_nm2": Num(
                            unit="W/(N m)^2",
                            doc="Copper loss k_cu: k_cu (T max(1, omega/omega_b))^2",
                            minimum=0.0,
                        ),
                        "iron_w_per_radps": Num(
                            unit="W/(rad/s)",
                            doc="Iron and bearing loss k_fe: k_fe omega",
                            minimum=0.0,
                        ),
                        "windage_w_per_radps3": Num(
                            unit="W/(rad/s)^3", doc="Windage loss k_w: k_w omega^3", minimum=0.0
                        ),
                        "constant_w": Num(
                            unit="W",
                            doc="Constant loss P_0 (inverter, control, magnetising)",
                            minimum=0.0,
                        ),
                        "base_speed_rpm": Num(
                            unit="rpm",
                            doc="Start of field weakening (default: power_max / torque_max)",
                            default=None,
                            **_pos,
                        ),
                    },
                ),
                "constant_efficiency": Num(
                    doc="A constant efficiency instead of a map", default=None, **_eff
                ),
                "torque_max_nm": Num(
                    unit="N m",
                    doc="Torque of the constant-torque region",
                    **_pos,
                    maximum=MAX_TORQUE_NM,
                ),
                "power_max_w": Num(unit="W", doc="Power of the constant-power region", **_pos),
                "speed_max_rpm": Num(
                    unit="rpm", doc="Highest motor speed", **_pos, maximum=MAX_SPEED_RPM
                ),
            },
        ),
        "battery": Table(
            doc="Rint battery pack: U_B0 and R_Bi constant, or tables over SOC and temperature",
            fields={
                "open_circuit_voltage_v": Num(unit="V", doc="No-load voltage U_B0", **_pos),
                "resistance_ohm": Num(
                    unit="ohm", doc="Internal resistance R_Bi", minimum=0.0, maximum=100.0
                ),
                "capacity_ah": Num(unit="Ah", doc="Nominal charge Q_N", **_pos),
                "initial_soc": Num(
                    doc="SOC at the start of a run",
                    default=1.0,
                    minimum=0.0,
                    maximum=1.0,
                    exclusive_minimum=True,
                ),
                "soc_max": Num(
                    doc="Upper SOC limit: at or above it the pack takes no charge "
                    "(recuperation goes to the friction brakes, flagged full_pack)",
                    default=1.0,
                    minimum=0.0,
                    maximum=1.0,
                    exclusive_minimum=True,
                ),
                "temperature_c": Num(
                    unit="°C",
                    doc="Pack temperature where no input gives it over time",
                    default=25.0,
                    minimum=-60.0,
                    maximum=100.0,
                ),
                "ocv_table": Table(
                    doc="Open-circuit voltage over SOC (replaces open_circuit_voltage_v): "
                    "piecewise linear, clamped",
                    default=None,
                    fields={
                        "soc": _soc_axis,
                        "ocv_v": List(
                            item=Num(unit="V", **_pos),
                            min_items=2,
                            doc="U_B0 at each SOC point",
                        ),
                        "source": Str(doc="Where the table comes from", default=""),
                    },
                ),
                "resistance_table": Table(
                    doc="Internal resistance over SOC and pack temperature (replaces "
                    "resistance_ohm): bilinear, clamped",
                    default=None,
                    fields={
                        "soc": _soc_axis,
                        "temperature_c": _temp_axis,
                        "resistance_ohm": _grid("ohm", "R_Bi", minimum=0.0, maximum=100.0),
                        "source": Str(doc="Where the table comes from", default=""),
                    },
                ),
                "charge_limit": Table(
                    doc="Largest charging power at the terminals over SOC and pack temperature "
                    "(the battery management's recuperation limit): bilinear, clamped",
                    default=None,
                    fields={
                        "soc": _soc_axis,
                        "temperature_c": _temp_axis,
                        "max_charge_power_w": _grid("W", "P_ch,max", minimum=0.0, maximum=1e7),
                        "source": Str(doc="Where the table comes from", default=""),
                    },
                ),
            },
        ),
        "auxiliary": Table(
            doc="Auxiliary consumption: a base load, and optionally an HVAC model",
            fields={
                "power_w": Num(
                    unit="W", doc="Auxiliary power P_aux", default=0.0, minimum=0.0, maximum=1e6
                ),
                "cold_w_per_k": Num(
                    unit="W/K",
                    doc="Base-load growth in the cold (unlogged seat, window and mirror "
                    "heating, blower, lights), added whether HVAC is measured or modelled: "
                    "cold_w_per_k max(0, cold_threshold_c - T_amb) (evsim.physics.hvac)",
                    default=0.0,
                    minimum=0.0,
                    maximum=1e4,
                ),
                "cold_threshold_c": Num(
                    unit="°C",
                    doc="Ambient below which the base load grows (with cold_w_per_k)",
                    default=20.0,
                    minimum=-60.0,
                    maximum=60.0,
                ),
                "hvac_model": Table(
                    doc="HVAC power from the ambient temperature (evsim.physics.hvac), used by "
                    "runs with hvac = 'model'",
                    default=None,
                    fields={
                        "heating_threshold_c": Num(
                            unit="°C", doc="Heating below this ambient", minimum=-60.0, maximum=60.0
                        ),
                        "heating_w_per_k": Num(
                            unit="W/K",
                            doc="Heating power per kelvin below the threshold",
                            minimum=0.0,
                            maximum=1e4,
                        ),
                        "heating_max_w": Num(
                            unit="W", doc="Largest heating power", minimum=0.0, maximum=1e5
                        ),
                        "cooling_threshold_c": Num(
                            unit="°C", doc="Cooling above this ambient", minimum=-60.0, maximum=60.0
                        ),
                        "cooling_w_per_k": Num(
                            unit="W/K",
                            doc="Cooling power per kelvin above the threshold",
                            minimum=0.0,
                            maximum=1e4,
                        ),
                        "cooling_max_w": Num(
                            unit="W", doc="Largest cooling power", minimum=0.0, maximum=1e5
                        ),
                        "source": Str(doc="Where the model comes from", default=""),
                    },
                ),
            },
        ),
        "regen": Table(
            doc="Recuperation limits and blend",
            fields={
                "fraction": Num(
                    doc="Share of braking demand offered to the motor (rest: friction brakes)",
                    default=1.0,
                    minimum=0.0,
                    maximum=1.0,
                ),
                "max_torque_nm": Num(
                    unit="N m",
                    doc="Largest regenerative motor torque",
                    default=INF,
                    allow_inf=True,
                    **_pos,
                ),
                "max_power_w": Num(
                    unit="W",
                    doc="Largest regenerative motor power",
                    default=INF,
                    allow_inf=True,
                    **_pos,
                ),
                "fade_speed_kmh": Num(
                    unit="km/h",
                    doc="Below this speed recuperation fades linearly to zero",
                    default=0.0,
                    minimum=0.0,
                    maximum=200.0,
                ),
                "limit_to_envelope": Bool(
                    doc="Cap regenerative torque at the motoring envelope", default=False
                ),
            },
        ),
        "sources": Table(doc="Parameter path -> source of the value", values=Str()),
    },
)

#: Sections whose numeric keys are parameters addressable by path.
PARAMETER_SECTIONS = (
    "vehicle",
    "environment",
    "tyres",
    "drivetrain",
    "motor",
    "battery",
    "auxiliary",
    "regen",
)


def parameter_paths() -> dict[str, Num]:
    """Every numeric vehicle parameter: ``{"drivetrain.gear_ratio": Num(...)}``."""
    out: dict[str, Num] = {}
    for sec in PARAMETER_SECTIONS:
        node = VEHICLE_SPEC.fields[sec]
        assert isinstance(node, Table)
        for key, sub in node.fields.items():
            if isinstance(sub, Num):
                out[f"{sec}.{key}"] = sub
            elif isinstance(sub, Table):
                for k2, s2 in sub.fields.items():
                    if isinstance(s2, Num):
                        out[f"{sec}.{key}.{k2}"] = s2
    return out


def override_paths() -> dict[str, Any]:
    """Every vehicle key a scenario may override, by dotted path, with its spec node.

    The numeric parameters (:func:`parameter_paths`) and the other leaves of the
    parameter sections (``motor.map``, ``tyres.size``, the flags, the tables' axes).
    """
    out: dict[str, Any] = {}
    stack: list[tuple[str, Table]] = [
        (sec, node)
        for sec in PARAMETER_SECTIONS
        if isinstance(node := VEHICLE_SPEC.fields[sec], Table)
    ]
    while stack:
        prefix, table = stack.pop(0)
        for key, sub in table.fields.items():
            if isinstance(sub, Table):
                stack.append((f"{prefix}.{key}", sub))
            else:
                out[f"{prefix}.{key}"] = sub
    return out


def bundled_vehicle_names() -> list[str]:
    return sorted(p.stem for p in data_dir("vehicles").glob("*.toml"))


def resolve_vehicle_path(
    spec: str, base_dir: Path | None = None, *, file: str = "", key: str = "vehicle.preset"
) -> Path:
    """A bundled name (``e2o``) or a path to a vehicle TOML."""
    if "/" not in spec and "\\" not in spec and not spec.endswith(".toml"):
        names = bundled_vehicle_names()
        if spec not in names:
            raise ScenarioError(
                f"unknown bundled vehicle{did_you_mean(spec, names)}",
                file=file or None,
                key=key,
                value=spec,
                expected=f"one of {', '.join(names)} or a path to a .toml file",
            )
        return data_dir("vehicles") / f"{spec}.toml"
    p = Path(spec).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    # messages and results name the file without "../" detours
    return resolve_path(p, file=file or None, key=key, expected="an existing vehicle TOML file")


def read_toml(path: Path, what: str = "file") -> dict[str, Any]:
    """Parse a TOML file; every failure is a one-line ScenarioError naming the file."""
    if not path.exists():
        raise ScenarioError(f"{what} not found", file=path, expected="an existing TOML file")
    if path.is_dir():
        raise ScenarioError("is a folder, not a file", file=path, expected=f"a TOML {what}")
    if (
        not path.is_file()
    ):  # a pipe or a device (/dev/zero): its size says nothing, reading may block
        raise ScenarioError(
            "not a regular file (a pipe or a device)", file=path, expected=f"a TOML {what}"
        )
    size = path.stat().st_size
    if size == 0:
        raise ScenarioError(f"{what} is empty", file=path, expected="TOML tables")
    if size > 5_000_000:
        raise ScenarioError(f"{what} is {size} bytes", file=path, expected="a TOML file under 5 MB")
    raw = path.read_bytes()
    if b"\0" in raw:
        raise ScenarioError(f"{what} is binary (NUL bytes)", file=path, expected="a TOML text file")
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0  # Windows Notepad's byte-order mark
    raw = raw[bom:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line_no = raw.count(b"\n", 0, e.start) + 1
        raise ScenarioError(
            f"not UTF-8 text (byte 0x{raw[e.start]:02x} at byte offset {e.start + bom})",
            file=path,
            key=f"line {line_no}",
            expected="a TOML text file saved as UTF-8",
        ) from None
    too_deep = ScenarioError(
        f"tables or arrays nested more than {MAX_NESTING} deep",
        file=path,
        expected=f"a {what} of evsim's format (tables nest a few levels deep)",
    )
    deep = _deep_dotted_key(text)
    if deep is not None:  # tomllib takes quadratic time over such a key: 88 s for 200,000 parts
        raise ScenarioError(
            f"a dotted key of more than {MAX_NESTING - 1} parts (tables nested more than "
            f"{MAX_NESTING} deep)",
            file=path,
            key=f"line {deep}",
            expected=f"a {what} of evsim's format (tables nest a few levels deep)",
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _toml_syntax_error(path, text, e) from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise too_deep from None
    if nesting_depth(data) > MAX_NESTING:  # the checks that walk it recurse too
        raise too_deep
    return data


#: A TOML string on one line (its text is no key); replaced by a placeholder part.
_TOML_STRING = re.compile(r'"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'')
#: A comment, to the end of its line (after the strings, which may hold a '#').
_TOML_COMMENT = re.compile(r"#[^\n]*")
#: A dotted key (or table header) of MAX_NESTING parts or more (below the top table: more
#: than MAX_NESTING levels), strings as parts.
#: (From the start of a part only, each part taken whole: linear in the file's length.)
_DEEP_KEY = re.compile(
    rf"(?<![A-Za-z0-9_-])(?:[A-Za-z0-9_-]++[ \t]*+\.[ \t]*+){{{MAX_NESTING - 1},}}"
)


def _deep_dotted_key(text: str) -> int | None:
    """The line of the first dotted key of :data:`MAX_NESTING` parts or more, or None.

    Each dot of a dotted key is a level of tables, which the nesting check after
    parsing refuses anyway; but tomllib checks every prefix of every such key,
    so one header of 200,000 parts took 88 s to parse. A key's parts may be
    quoted strings: they are read as one placeholder part each; comments are
    left out.
    """
    keys = _TOML_COMMENT.sub("", _TOML_STRING.sub("s", text))
    m = _DEEP_KEY.search(keys)
    if m is None:
        return None
    # the placeholders keep the line breaks: the match's line is the file's
    return keys.count("\n", 0, m.start()) + 1


def _toml_syntax_error(path: Path, text: str, e: tomllib.TOMLDecodeError) -> ScenarioError:
    """One line: the file, ``line L, column C``, tomllib's reason and the offending line."""
    reason = str(e)
    where = re.search(r"\s*\(at line (\d+), column (\d+)\)$", reason)
    if where is None:  # tomllib always gives a position; keep its text if it ever does not
        return ScenarioError(f"TOML syntax error: {reason}", file=path, expected="valid TOML")
    reason = reason[: where.start()]
    line_no, col = int(where[1]), int(where[2])
    if path.suffix.lower() != ".toml":
        # not named as a TOML file of ours (``/etc/shadow`` as a vehicle): locate the
        # error, quote nothing of the file
        return ScenarioError(
            f"TOML syntax error: {reason} (not a .toml file)",
            file=path,
            key=f"line {line_no}, column {col}",
            expected="a TOML file (.toml) of evsim's format",
        )
    lines = text.splitlines()
    source = lines[line_no - 1].strip() if 0 < line_no <= len(lines) else "(end of file)"
    return ScenarioError(
        f"TOML syntax error: {reason}",
        file=path,
        key=f"line {line_no}, column {col}",
        value=source,
        expected="valid TOML: key = value, [table], [[array of tables]] (see https://toml.io)",
    )


def load_vehicle_data(path: Path) -> dict[str, Any]:
    """Read and validate a vehicle file into a complete nested dict (defaults filled)."""
    raw = read_toml(path, "vehicle file")
    return VEHICLE_SPEC.check(raw, "", str(path))


def apply_overrides(
    data: dict[str, Any], overrides: dict[str, Any], *, file: str, key_prefix: str
) -> dict[str, Any]:
    """Return a copy of vehicle data with ``{"section.key": value}`` overrides applied and checked."""
    out = copy.deepcopy(data)
    paths = parameter_paths()
    for path, value in overrides.items():
        parts = path.split(".")
        spec_node: Any = VEHICLE_SPEC
        for part in parts:
            fields = spec_node.fields if isinstance(spec_node, Table) else {}
            if part not in fields:
                valid = [
                    *list(paths),
                    "motor.map",
                    "tyres.size",
                    "vehicle.rotating_mass_in_inertia",
                    "regen.limit_to_envelope",
                ]
                raise ScenarioError(
                    f"unknown vehicle parameter {path!r}{did_you_mean(path, valid)}",
                    file=file,
                    key=f"{key_prefix}.{path}",
                    expected="a parameter path such as drivetrain.gear_ratio",
                )
            spec_node = fields[part]
        checked = spec_node.check(value, f"{key_prefix}.{path}", file)
        target = out
        for part in parts[:-1]:
            if target.get(part) is None:
                target[part] = {}
            target = target[part]
        target[parts[-1]] = checked
    # an override of the motor's efficiency model replaces the file's model: the three are
    # exclusive, so 'motor.constant_efficiency = 0.9' on a car with a map means the constant
    # (a probe: "efficiency given 2 ways", and no way to unset the map)
    chosen = {m for p in overrides for m in _EFFICIENCY_MODELS if p.startswith(f"motor.{m}")}
    if len(chosen) > 1:
        raise ScenarioError(
            f"the overrides give the motor {len(chosen)} efficiency models",
            file=file,
            key=key_prefix,
            value=sorted(f"motor.{m}" for m in chosen),
            expected="one of motor.map, motor.loss_model, motor.constant_efficiency (it "
            "replaces the vehicle file's)",
        )
    if chosen and isinstance(out.get("motor"), dict):
        for m in _EFFICIENCY_MODELS:
            if m not in chosen:
                out["motor"][m] = None
    return out


#: The motor's efficiency models, exactly one per vehicle (motor.map, .loss_model, ...).
_EFFICIENCY_MODELS = ("map", "loss_model", "constant_efficiency")


def _first_out_of_order(a: NDArray[np.float64], *, strict: bool) -> int | None:
    """Index of the first value below the one before it (``strict``: not above it); None."""
    step = np.diff(a)
    bad = np.flatnonzero(step <= 0 if strict else step < 0)
    return int(bad[0]) + 1 if bad.size else None


def _increasing(x: list[float], file: str, key: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    i = _first_out_of_order(a, strict=True)
    if i is not None:
        raise ScenarioError(
            "axis not strictly increasing",
            file=file,
            key=f"{key}[{i}]",
            value=float(a[i]),
            expected=f"a value > {a[i - 1]:g} (the one before it)",
        )
    return a


def _table_1d(d: dict[str, Any] | None, xk: str, yk: str, file: str, key: str) -> Table1D | None:
    if d is None:
        return None
    x = _increasing(d[xk], file, f"{key}.{xk}")
    y = np.asarray(d[yk], dtype=float)
    if y.size != x.size:
        raise ScenarioError(
            f"{y.size} values for {x.size} {xk} points",
            file=file,
            key=f"{key}.{yk}",
            expected=f"one value per point of {key}.{xk} ({x.size})",
        )
    return Table1D(x, y, d.get("source") or "")


def _ocv_rising(t: Table1D | None, file: str, key: str) -> Table1D | None:
    """The OCV table, checked to never fall as the SOC rises (flat stretches are valid).

    Every cell chemistry's open-circuit voltage rises with its state of charge
    (LFP's plateau is flat, not falling); a falling table is one typed in reverse
    or a slip, which the run would price as a pack that gains voltage as it empties.
    """
    if t is None:
        return None
    y = np.asarray(t.y, dtype=float)
    i = _first_out_of_order(y, strict=False)
    if i is not None:
        raise ScenarioError(
            "the open-circuit voltage falls as the SOC rises",
            file=file,
            key=f"{key}.ocv_v[{i}]",
            value=float(y[i]),
            expected=f"a value >= {y[i - 1]:g} V (the one before it): an open-circuit voltage "
            "never falls as the pack charges",
        )
    return t


def _table_2d(d: dict[str, Any] | None, zk: str, file: str, key: str) -> Table2D | None:
    if d is None:
        return None
    x = _increasing(d["soc"], file, f"{key}.soc")
    y = _increasing(d["temperature_c"], file, f"{key}.temperature_c")
    rows = d[zk]
    if len(rows) != x.size or any(len(r) != y.size for r in rows):
        raise ScenarioError(
            f"table of {len(rows)} rows x {[len(r) for r in rows]} values",
            file=file,
            key=f"{key}.{zk}",
            expected=f"{x.size} rows (one per SOC point) of {y.size} values (one per temperature)",
        )
    return Table2D(x, y, np.asarray(rows, dtype=float), d.get("source") or "")


def _sources(sources: dict[str, str], params: dict[str, Any], file: str) -> dict[str, str]:
    """``[sources]``, each key checked to name a parameter or a table of them.

    A key that names neither (a misspelt path) would be a source no report row
    ever shows: an input error with a "did you mean", as every unknown key is.
    """
    valid = set(params)
    for p in params:  # the tables and sections that hold the parameters
        while "." in p:
            p = p.rpartition(".")[0]
            valid.add(p)
    for k in sources:
        if k not in valid:
            raise ScenarioError(
                f"unknown parameter path {k!r}{did_you_mean(k, sorted(valid))}",
                file=file,
                key=f"sources.{k}",
                expected="a parameter path of the vehicle file or one of its tables "
                "(vehicle.mass_kg, battery.ocv_table, ...)",
            )
    return dict(sources)


def _hvac(d: dict[str, Any] | None) -> HvacModel | None:
    if d is None:
        return None
    return HvacModel(
        d["heating_threshold_c"],
        d["heating_w_per_k"],
        d["heating_max_w"],
        d["cooling_threshold_c"],
        d["cooling_w_per_k"],
        d["cooling_max_w"],
    )


def build_vehicle(data: dict[str, Any], *, file: str, base_dir: Path) -> Vehicle:
    """Turn validated vehicle data into components; cross-field checks happen here."""

    v, env, ty, dr, mo, ba, aux, rg = (data[s] for s in PARAMETER_SECTIONS)
    if ty["diameter_m"] is not None:
        diameter = ty["diameter_m"]
        size = ty["size"] or f"D = {diameter} m"
    elif ty["size"] is not None:
        try:
            diameter = tyre_diameter_m(*parse_tyre_size(ty["size"]))
        except ValueError as e:
            raise ScenarioError(
                str(e), file=file, key="tyres.size", value=ty["size"], expected="e.g. '155/70 R13'"
            ) from None
        size = ty["size"]
    else:
        raise ScenarioError(
            "tyres need a size or a diameter",
            file=file,
            key="tyres",
            expected="tyres.size or tyres.diameter_m",
        )
    _check_efficiencies(data, file)
    chosen = [k for k in _EFFICIENCY_MODELS if mo.get(k) is not None]
    if len(chosen) != 1:
        raise ScenarioError(
            f"motor efficiency given {len(chosen)} ways ({', '.join(chosen) or 'none'})",
            file=file,
            key="motor",
            expected="exactly one of motor.map, motor.loss_model, motor.constant_efficiency",
        )
    emap = loss = None
    map_file = None
    if mo["map"] is not None:
        mp = resolve_map(mo["map"], base_dir, file=file)
        try:
            emap = read_map_csv(mp)
        except MapError as e:  # the map's own line, led by the vehicle file and key naming it
            raise MapError(str(e), file=file, key="motor.map") from None
        map_file = str(mp)
    elif mo["loss_model"] is not None:
        lm = mo["loss_model"]
        base = lm["base_speed_rpm"] or mo["power_max_w"] / (mo["torque_max_nm"] * math.pi / 30.0)
        loss = LossModel(
            lm["copper_w_per_nm2"],
            lm["iron_w_per_radps"],
            lm["windage_w_per_radps3"],
            lm["constant_w"],
            base,
        )
    motor = Motor(
        torque_max_nm=mo["torque_max_nm"],
        power_max_w=mo["power_max_w"],
        speed_max_rpm=mo["speed_max_rpm"],
        efficiency_map=emap,
        loss_model=loss,
        constant_efficiency=mo["constant_efficiency"],
        map_file=map_file,
    )
    if emap is not None and map_file is not None:
        try:
            _check_map_efficiency(motor, emap, map_file)
        except ScenarioError as e:  # names the map's row: lead with the vehicle file and key
            raise ScenarioError(str(e), file=file, key="motor.map") from None
    params = {k: val for k, val in flatten({s: data[s] for s in PARAMETER_SECTIONS}).items()}
    return Vehicle(
        name=data["name"],
        chassis=Chassis(
            v["mass_kg"],
            v["frontal_area_m2"],
            v["drag_coefficient"],
            v["rotating_mass_factor"],
            v["rotating_mass_in_inertia"],
        ),
        tyres=Tyres(
            size,
            diameter,
            ty["rolling_f0"],
            ty["rolling_f1"],
            ty["rolling_f4"],
            ty["bearing_k_b"],
            ty["rolling_temperature_coefficient_per_k"],
            ty["rolling_wet_factor"],
        ),
        gearbox=Gearbox(dr["gear_ratio"], dr["gearbox_efficiency"]),
        motor=motor,
        battery=Battery(
            ba["open_circuit_voltage_v"],
            ba["resistance_ohm"],
            ba["capacity_ah"],
            ba["initial_soc"],
            ocv_table=_ocv_rising(
                _table_1d(ba["ocv_table"], "soc", "ocv_v", file, "battery.ocv_table"),
                file,
                "battery.ocv_table",
            ),
            resistance_table=_table_2d(
                ba["resistance_table"], "resistance_ohm", file, "battery.resistance_table"
            ),
            charge_limit=_table_2d(
                ba["charge_limit"], "max_charge_power_w", file, "battery.charge_limit"
            ),
            soc_max=ba["soc_max"],
            temperature_c=ba["temperature_c"],
        ),
        auxiliary_w=aux["power_w"],
        auxiliary_cold_w_per_k=aux["cold_w_per_k"],
        auxiliary_cold_threshold_c=aux["cold_threshold_c"],
        regen=Regen(
            rg["fraction"],
            rg["max_torque_nm"],
            rg["max_power_w"],
            rg["fade_speed_kmh"],
            rg["limit_to_envelope"],
        ),
        environment=Environment(
            env["gravity_mps2"],
            env["air_density_kgpm3"],
            env["wind_mps"],
            env["ambient_temperature_c"],
            env["air_density_from_temperature"],
            env["road_wet"],
        ),
        hvac_model=_hvac(aux["hvac_model"]),
        coastdown=None
        if v["coastdown"] is None
        else Coastdown(
            v["coastdown"]["a_n"], v["coastdown"]["b_n_per_mps"], v["coastdown"]["c_n_per_mps2"]
        ),
        top_speed_kmh=v["top_speed_kmh"],
        acceleration_0_60_s=v["acceleration_0_60_s"],
        sources=_sources(data.get("sources") or {}, params, file),
        parameters=params,
        file=file,
    )


#: Smallest motor or gearbox efficiency where power flows. A motoring step draws
#: ``P_in = P_out / eta``: eta = 0 makes it infinite, and a tiny eta (1e-320)
#: overflows it to inf, so the losses are not finite. No motor, inverter or gearbox
#: turns less than 0.1 % of its input into work (the bundled e2o map's lowest value
#: inside its envelope is 0.096), so a value below this is a typo, not a machine.
MIN_EFFICIENCY = 1e-3


def _check_efficiencies(data: dict[str, Any], file: str) -> None:
    """Refuse a constant motor or gearbox efficiency below :data:`MIN_EFFICIENCY`."""
    for key, value in (
        ("motor.constant_efficiency", data["motor"]["constant_efficiency"]),
        ("drivetrain.gearbox_efficiency", data["drivetrain"]["gearbox_efficiency"]),
    ):
        if value is not None and value < MIN_EFFICIENCY:
            raise ScenarioError(
                "losses are not finite (P_in = P_out / eta)",
                file=file,
                key=key,
                value=value,
                expected=f"an efficiency >= {MIN_EFFICIENCY:g} and <= 1",
            )


#: The torque envelopes (T_max, P_max, n_max) each map has passed
#: :func:`_check_map_efficiency` with: the maps are shared (``read_map_csv``
#: returns an unchanged file's map again), and a scenario's variations of the
#: mass or the gear ratio build the same motor over and over (about 12 ms each).
_MAP_CHECKED: weakref.WeakKeyDictionary[EfficiencyMap, set[tuple[float, float, float]]] = (
    weakref.WeakKeyDictionary()
)


def _check_map_efficiency(motor: Motor, emap: EfficiencyMap, map_file: str) -> None:
    """Refuse a map whose motoring efficiency is 0 (or tiny) where the motor delivers power.

    The electrical power of a motoring step is ``P_elec = P_mech / eta``: an eta of
    0 inside the envelope (speed in (0, speed_max_rpm], torque in (0, T_max(n)])
    makes it infinite, so such a map cannot describe a motor that turns; below
    :data:`MIN_EFFICIENCY` the losses overflow or are not those of a machine. The map
    is interpolated as the kernel does (:meth:`EfficiencyMap.lookup`) on a 40 x 40
    grid over the envelope and at its own grid points inside it; where eta <
    MIN_EFFICIENCY, the message names the nearest
    grid row whose efficiency is that low. At zero speed or zero torque no power flows and any eta
    is allowed (maps often hold 0 there); the recuperation map may hold 0 (nothing
    recovered is a possible answer).
    """
    envelope = (motor.torque_max_nm, motor.power_max_w, motor.speed_max_rpm)
    if envelope in _MAP_CHECKED.get(emap, ()):
        return
    _check_map_on_envelope(motor, emap, map_file)
    _MAP_CHECKED.setdefault(emap, set()).add(envelope)


def _check_map_on_envelope(motor: Motor, emap: EfficiencyMap, map_file: str) -> None:
    """:func:`_check_map_efficiency`'s check itself, on the 40 x 40 grid over the envelope."""
    k = np.arange(1, 41) / 40.0
    n = np.repeat(k * motor.speed_max_rpm, k.size)
    t = np.tile(k, k.size) * motor.max_torque_nm(n)
    # and the map's own grid points inside the envelope: an isolated 0 between the samples
    # passed (a probe's 0 at 4000 rpm, 160 N m raised a city run's energy by 72 %)
    # (only its points below MIN_EFFICIENCY can fail: the envelope, a loop over points,
    # is evaluated at those, not at every point of the grid, on every process's start)
    gi, gj = np.nonzero(~(np.asarray(emap.efficiency) >= MIN_EFFICIENCY))
    gn = np.asarray(emap.speed_rpm, dtype=float)[gi]
    gt = np.asarray(emap.torque_nm, dtype=float)[gj]
    inside = (gn <= motor.speed_max_rpm) & (gt <= motor.max_torque_nm(gn))
    n, t = np.concatenate((n, gn[inside])), np.concatenate((t, gt[inside]))
    flows = (n > 0) & (t > 0)
    if not flows.any():
        return
    n, t = n[flows], t[flows]
    eta, _ = emap.lookup(n, t)
    bad = np.flatnonzero(~(eta >= MIN_EFFICIENCY))
    if not bad.size:
        return
    n0, t0 = float(n[bad[0]]), float(t[bad[0]])
    speeds, torques = np.asarray(emap.speed_rpm), np.asarray(emap.torque_nm)
    table = np.asarray(emap.efficiency)
    zero = [
        (float(speeds[i]), float(torques[j]))
        for i, j in zip(*np.nonzero(~(table >= MIN_EFFICIENCY)), strict=True)
    ]
    span_n = float(np.ptp(speeds)) or 1.0
    span_t = float(np.ptp(torques)) or 1.0
    powered = [p for p in zero if p[0] > 0 and p[1] > 0]  # a 0 where power flows, if any
    sn, st = min(
        powered or zero or [(n0, t0)],
        key=lambda p: ((p[0] - n0) / span_n) ** 2 + ((p[1] - t0) / span_t) ** 2,
    )
    row = grid_row(map_file, sn, st)
    low = float(table[np.searchsorted(speeds, sn), np.searchsorted(torques, st)]) if zero else 0.0
    raise ScenarioError(
        f"efficiency {low:g} at speed_rpm = {sn:g}, torque_nm = {st:g}: inside the motor's envelope "
        f"the map gives eta = {float(eta[bad[0]]):g} (at {n0:.4g} rpm, {t0:.4g} N m), "
        "an infinite electrical power",
        file=map_file,
        key=f"row {row}, column efficiency" if row is not None else "efficiency",
        value=low,
        expected=f"an efficiency >= {MIN_EFFICIENCY:g} wherever the motor delivers power "
        "(speed > 0, torque > 0)",
    )


def _scenario_relative_map(
    overrides: dict[str, Any] | None, base_dir: Path | None
) -> dict[str, Any] | None:
    """Overrides with a relative ``motor.map`` path made absolute from ``base_dir``.

    A map path written in a scenario's overrides is relative to the scenario (the
    file it is written in), as a map path in a vehicle file is relative to that file;
    a bundled map's name stays a name.
    """
    value = (overrides or {}).get("motor.map")
    if base_dir is None or not isinstance(value, str) or not value or is_map_name(value):
        return overrides
    mp = Path(value).expanduser()
    if mp.is_absolute():
        return overrides
    return {**(overrides or {}), "motor.map": str(base_dir / mp)}


def load_vehicle(
    spec: str | Path = "e2o",
    overrides: dict[str, Any] | None = None,
    *,
    base_dir: Path | None = None,
    file: str = "",
    key: str = "vehicle",
) -> Vehicle:
    """Load a bundled vehicle by name or a vehicle file by path, with optional overrides."""
    path = (
        resolve_vehicle_path(str(spec), base_dir, file=file, key=f"{key}.preset")
        if isinstance(spec, str)
        else spec
    )
    data = load_vehicle_data(path)
    overrides = _scenario_relative_map(overrides, base_dir)
    if overrides:
        data = apply_overrides(
            data, overrides, file=file or str(path), key_prefix=f"{key}.overrides"
        )
    return build_vehicle(data, file=str(path), base_dir=path.parent)
