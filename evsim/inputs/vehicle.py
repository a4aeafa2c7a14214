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
from pathlib import Path
from typing import Any

from evsim.errors import ScenarioError, did_you_mean
from evsim.inputs.motor_maps import read_map_csv
from evsim.inputs.spec import Bool, Num, Str, Table, flatten
from evsim.model.components import (
    Battery,
    Chassis,
    Environment,
    Gearbox,
    LossModel,
    Motor,
    Regen,
    Tyres,
    Vehicle,
)
from evsim.physics.drivetrain import parse_tyre_size, tyre_diameter_m
from evsim.resources import data_dir

INF = math.inf
_pos = {"minimum": 0.0, "exclusive_minimum": True}
_eff = {"minimum": 0.0, "maximum": 1.0, "exclusive_minimum": True}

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
                "rolling_f0": Num(doc="f_R0 of eq. (3)", minimum=0.0, maximum=0.1),
                "rolling_f1": Num(doc="f_R1 of eq. (3)", minimum=0.0, maximum=0.1, default=0.0),
                "rolling_f4": Num(doc="f_R4 of eq. (3)", minimum=0.0, maximum=0.1, default=0.0),
                "bearing_k_b": Num(
                    doc="Bearing/mechanical friction k_B of eq. (4)",
                    minimum=0.0,
                    maximum=0.1,
                    default=0.0,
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
                    doc="Efficiency map CSV (speed_rpm,torque_nm,efficiency), relative to this file",
                    default=None,
                ),
                "loss_model": Table(
                    doc="Physical loss model instead of a map",
                    default=None,
                    fields={
                        "copper_w_per_nm2": Num(unit="W/(N m)^2", minimum=0.0),
                        "iron_w_per_radps": Num(unit="W/(rad/s)", minimum=0.0),
                        "windage_w_per_radps3": Num(unit="W/(rad/s)^3", minimum=0.0),
                        "constant_w": Num(unit="W", minimum=0.0),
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
                    unit="N m", doc="Torque of the constant-torque region", **_pos
                ),
                "power_max_w": Num(unit="W", doc="Power of the constant-power region", **_pos),
                "speed_max_rpm": Num(unit="rpm", doc="Highest motor speed", **_pos),
            },
        ),
        "battery": Table(
            doc="Rint battery pack, constant U_B0 and R_Bi",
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
            },
        ),
        "auxiliary": Table(
            doc="Constant auxiliary consumption",
            fields={
                "power_w": Num(
                    unit="W", doc="Auxiliary power P_aux", default=0.0, minimum=0.0, maximum=1e6
                )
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
    return p.resolve()  # messages and results name the file without "../" detours


def read_toml(path: Path, what: str = "file") -> dict[str, Any]:
    """Parse a TOML file; every failure is a one-line ScenarioError naming the file."""
    if not path.exists():
        raise ScenarioError(f"{what} not found", file=path, expected="an existing TOML file")
    if path.is_dir():
        raise ScenarioError("is a folder, not a file", file=path, expected=f"a TOML {what}")
    size = path.stat().st_size
    if size == 0:
        raise ScenarioError(f"{what} is empty", file=path, expected="TOML tables")
    if size > 5_000_000:
        raise ScenarioError(f"{what} is {size} bytes", file=path, expected="a TOML file under 5 MB")
    raw = path.read_bytes()
    if b"\0" in raw:
        raise ScenarioError(f"{what} is binary (NUL bytes)", file=path, expected="a TOML text file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line_no = raw.count(b"\n", 0, e.start) + 1
        raise ScenarioError(
            f"not UTF-8 text (byte 0x{raw[e.start]:02x} at byte offset {e.start})",
            file=path,
            key=f"line {line_no}",
            expected="a TOML text file saved as UTF-8",
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _toml_syntax_error(path, text, e) from None


def _toml_syntax_error(path: Path, text: str, e: tomllib.TOMLDecodeError) -> ScenarioError:
    """One line: the file, ``line L, column C``, tomllib's reason and the offending line."""
    reason = str(e)
    where = re.search(r"\s*\(at line (\d+), column (\d+)\)$", reason)
    if where is None:  # tomllib always gives a position; keep its text if it ever does not
        return ScenarioError(f"TOML syntax error: {reason}", file=path, expected="valid TOML")
    reason = reason[: where.start()]
    line_no, col = int(where[1]), int(where[2])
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
    return out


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
    chosen = [k for k in ("map", "loss_model", "constant_efficiency") if mo.get(k) is not None]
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
        mp = Path(mo["map"]).expanduser()
        if not mp.is_absolute():
            mp = (base_dir / mp).resolve()
        emap = read_map_csv(mp)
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
            size, diameter, ty["rolling_f0"], ty["rolling_f1"], ty["rolling_f4"], ty["bearing_k_b"]
        ),
        gearbox=Gearbox(dr["gear_ratio"], dr["gearbox_efficiency"]),
        motor=motor,
        battery=Battery(
            ba["open_circuit_voltage_v"], ba["resistance_ohm"], ba["capacity_ah"], ba["initial_soc"]
        ),
        auxiliary_w=aux["power_w"],
        regen=Regen(
            rg["fraction"],
            rg["max_torque_nm"],
            rg["max_power_w"],
            rg["fade_speed_kmh"],
            rg["limit_to_envelope"],
        ),
        environment=Environment(env["gravity_mps2"], env["air_density_kgpm3"], env["wind_mps"]),
        top_speed_kmh=v["top_speed_kmh"],
        acceleration_0_60_s=v["acceleration_0_60_s"],
        sources=dict(data.get("sources") or {}),
        parameters=params,
        file=file,
    )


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
    if overrides:
        data = apply_overrides(
            data, overrides, file=file or str(path), key_prefix=f"{key}.overrides"
        )
    return build_vehicle(data, file=str(path), base_dir=path.parent)
