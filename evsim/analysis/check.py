"""The paper's Section II analytic check, computed by the model's own functions.

Nothing here is a second formula sheet: forces, torques and powers come from
:func:`evsim.sim.engine.run_steps` at a constant speed, charge, SOC and distance
after one hour from :func:`evsim.sim.engine.simulate`, the acceleration check from
the drivetrain functions. Only the paper's printed values are typed in, so
they can be shown beside evsim's with the deviation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from evsim.model.components import Vehicle
from evsim.physics import drivetrain as drv
from evsim.sim.engine import RunSettings, StepParams, Trace, run_steps, simulate

#: Bhatt (2016) Section II, as printed (PAPER.md "paper" column); v = 50 km/h.
PAPER_SECTION_II: dict[str, float] = {
    "F_L": 81.6,
    "f_r": 0.0098,
    "F_R": 96.38,
    "F_B": 49.05,
    "F_S": 227.03,
    "P_S": 3150.0,
    "n_s": 485.0,
    "M_S": 62.12,
    "M_m": 7.4,
    "n_m": 4166.0,
    "P_m": 3230.0,
    "eta_m": 0.854,
    "P_B": 4130.0,
    "I_B": 77.96,
    "Q": 280654.0,
    "SOC": 0.6102,
    "distance": 50.004,
    "M_wheel": 446.16,
    "F_wheel": 1631.0,
    "a_calc": 1.48,
    "a_provided": 1.45,
}
#: The same formulas evaluated without the paper's intermediate rounding (PAPER.md "exact" column).
EXACT_SECTION_II: dict[str, float] = {
    "F_L": 81.94,
    "f_r": 0.009825,
    "F_R": 96.38,
    "F_B": 49.05,
    "F_S": 227.38,
    "P_S": 3158.0,
    "n_s": 484.8,
    "M_S": 62.21,
    "M_m": 7.39,
    "n_m": 4164.0,
    "P_m": 3222.0,
    "eta_m": 0.854,
    "P_B": 4123.0,
    "I_B": 77.83,
    "Q": 280198.0,
    "SOC": 0.6108,
    "distance": 50.0,
    "M_wheel": 446.16,
    "F_wheel": 1630.7,
    "a_calc": 1.482,
    "a_provided": 1.450,
}
#: The paper's arithmetic slip and the values that inherit it.
SLIPS: dict[str, str] = {
    "F_L": "paper's arithmetic slip: 0.5*1.2*2.36*13.89^2*0.3 = 81.94 N, printed 81.6 N",
    **{
        s: "inherits the paper's F_L slip"
        for s in ("F_S", "P_S", "M_S", "M_m", "P_m", "P_B", "I_B", "Q", "SOC")
    },
    "n_m": "paper rounds n_s to 485 rpm before multiplying by i",
    "f_r": "paper rounds to 0.0098 (exact 0.009825)",
}

ROWS: list[tuple[str, str, str, str]] = [
    ("F_L", "aerodynamic drag", "N", "1"),
    ("f_r", "rolling coefficient", "-", "3"),
    ("F_R", "rolling resistance", "N", "2"),
    ("F_B", "bearing friction", "N", "4"),
    ("F_S", "shaft force", "N", "5"),
    ("P_S", "shaft power", "W", "6"),
    ("n_s", "shaft speed", "rpm", "7"),
    ("M_S", "shaft torque", "N m", "8"),
    ("M_m", "motor torque", "N m", "9"),
    ("n_m", "motor speed", "rpm", "10"),
    ("P_m", "motor power", "W", "11"),
    ("eta_m", "motor-inverter efficiency (map)", "-", "map"),
    ("P_B", "battery power", "W", "12"),
    ("I_B", "battery current", "A", "13"),
    ("Q", "charge drawn in 1 h", "C", "-"),
    ("SOC", "SOC after 1 h", "-", "-"),
    ("distance", "distance in 1 h", "km", "14"),
    ("M_wheel", "wheel torque at rated motor torque", "N m", "-"),
    ("F_wheel", "wheel force at rated motor torque", "N", "15"),
    ("a_calc", "acceleration from rest (calculated)", "m/s^2", "16"),
    ("a_provided", "acceleration 0-60 km/h (maker)", "m/s^2", "17"),
]


#: The vehicle values Section II's numbers rest on (the paper's Table I car, the bundled
#: ``e2o``): a vehicle that differs in one of them is not the car the paper's values are
#: for. The motor's efficiency is not among them (the paper reads eta_m off its own map;
#: the calibrated preset's loss model gives another, compared as the paper's).
PAPER_VEHICLE_PATHS = (
    "vehicle.mass_kg",
    "vehicle.frontal_area_m2",
    "vehicle.drag_coefficient",
    "vehicle.rotating_mass_factor",
    "vehicle.acceleration_0_60_s",
    "vehicle.coastdown",
    "environment.gravity_mps2",
    "environment.air_density_kgpm3",
    "environment.air_density_from_temperature",
    "environment.wind_mps",
    "environment.road_wet",
    "tyres.size",
    "tyres.rolling_f0",
    "tyres.rolling_f1",
    "tyres.rolling_f4",
    "tyres.bearing_k_b",
    "tyres.rolling_temperature_coefficient_per_k",
    "drivetrain.gear_ratio",
    "drivetrain.gearbox_efficiency",
    "motor.torque_max_nm",
    "battery.open_circuit_voltage_v",
    "battery.resistance_ohm",
    "battery.capacity_ah",
    "battery.initial_soc",
    "battery.ocv_table",
    "battery.resistance_table",
    "auxiliary.power_w",
    "auxiliary.cold_w_per_k",
)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12) or (math.isinf(a) and a == b)
    return bool(a == b)


def paper_vehicle_differences(veh: Vehicle, auxiliary_w: float | None = None) -> list[str]:
    """The :data:`PAPER_VEHICLE_PATHS` in which ``veh`` is not the paper's e2o (empty: it is).

    The tyre counts by its diameter (a ``diameter_m`` equal to the 155/70 R13's is the
    same tyre); a table counts by every value in it.
    """
    # lazy: the bundled e2o is read only where a check asks whose values it may print
    from evsim.inputs.vehicle import load_vehicle

    paper = load_vehicle("e2o")
    mine, ref = veh.parameters, paper.parameters
    out = []
    for path in PAPER_VEHICLE_PATHS:
        if path == "tyres.size":
            same = _same(veh.tyres.diameter_m, paper.tyres.diameter_m)
        elif path == "auxiliary.power_w":
            aux = veh.auxiliary_w if auxiliary_w is None else auxiliary_w
            same = _same(float(aux), float(paper.auxiliary_w))
        else:
            keys = {k for k in (*mine, *ref) if k == path or k.startswith(path + ".")}
            same = all(_same(mine.get(k), ref.get(k)) for k in keys)
        if not same:
            out.append(path)
    return out


def analytic_check(
    veh: Vehicle, speed_kmh: float = 50.0, auxiliary_w: float | None = None
) -> list[dict[str, Any]]:
    """Every Section II quantity at ``speed_kmh``: symbol, quantity, unit, value, paper, exact, deviation, flag.

    Paper values are given only at 50 km/h (``None`` otherwise), and only for the
    paper's car (:func:`paper_vehicle_differences`: another vehicle's numbers are
    not the paper's to compare, nor its slips theirs). ``SOC`` is a fraction, ``Q``
    in C, ``distance`` in km, speeds in rpm.
    """
    aux = veh.auxiliary_w if auxiliary_w is None else auxiliary_w
    papers_car = not paper_vehicle_differences(veh, auxiliary_w)
    v = speed_kmh / 3.6
    one = np.array([v])
    k, *_ = run_steps(veh, one, one.copy(), np.array([1.0]), 0.0, 0.0, aux)
    t = np.arange(0.0, 3601.0)
    hour = simulate(
        veh,
        Trace(t, np.full(t.size, v), name="check"),
        RunSettings(
            params=StepParams(auxiliary_w=aux),
            soc_thresholds=(),
            repeat=False,
            keep_series=False,
            record_mode_events=False,
        ),
    )
    m_wheel = float(
        drv.wheel_torque_from_motor_nm(
            veh.motor.torque_max_nm, veh.gearbox.ratio, veh.gearbox.efficiency
        )
    )
    f_wheel = m_wheel / veh.tyres.radius_m
    lam = veh.chassis.rotating_mass_factor
    a_calc = float(drv.acceleration_from_wheel_force_mps2(f_wheel, veh.chassis.mass_kg, lam))
    t060 = veh.acceleration_0_60_s
    a_prov = (60.0 / 3.6) / t060 if t060 else math.nan
    values = {
        "F_L": k["force_aero_n"][0],
        "f_r": k["rolling_coefficient"][0],
        "F_R": k["force_rolling_n"][0],
        "F_B": k["force_bearing_n"][0],
        "F_S": k["force_shaft_n"][0],
        "P_S": k["shaft_power_w"][0],
        "n_s": k["shaft_speed_rpm"][0],
        "M_S": k["shaft_torque_nm"][0],
        "M_m": k["motor_torque_nm"][0],
        "n_m": k["motor_speed_rpm"][0],
        "P_m": k["motor_mech_power_w"][0],
        "eta_m": k["motor_efficiency"][0],
        "P_B": k["battery_power_w"][0],
        "I_B": k["battery_current_a"][0],
        "Q": hour.charge_c,
        "SOC": hour.final_soc,
        "distance": hour.distance_m / 1000.0,
        "M_wheel": m_wheel,
        "F_wheel": f_wheel,
        "a_calc": a_calc,
        "a_provided": a_prov,
    }
    at_paper_speed = abs(speed_kmh - 50.0) < 1e-9
    rows = []
    for sym, quantity, unit, eq in ROWS:
        val = float(values[sym])
        paper = PAPER_SECTION_II[sym] if at_paper_speed else None
        exact = EXACT_SECTION_II[sym] if at_paper_speed else None
        if sym in ("M_wheel", "F_wheel", "a_calc", "a_provided"):
            paper, exact = PAPER_SECTION_II[sym], EXACT_SECTION_II[sym]  # independent of speed
        if not papers_car:
            paper = exact = None
        dev = (val / paper - 1.0) * 100.0 if paper else None
        dev_exact = (val / exact - 1.0) * 100.0 if exact else None
        rows.append(
            {
                "symbol": sym,
                "quantity": quantity,
                "unit": unit,
                "equation": eq,
                "value": val,
                "paper": paper,
                "exact": exact,
                "deviation_pct": dev,
                "deviation_exact_pct": dev_exact,
                "flag": SLIPS.get(sym, "") if paper is not None else "",
            }
        )
    return rows


def check_warnings(veh: Vehicle, speed_kmh: float) -> list[str]:
    """Why the check at ``speed_kmh`` describes a speed the vehicle cannot drive (empty: it can).

    The motor turns at ``n_m = 60 v i / (pi D)`` [rpm] (eqs. 7 and 10); beyond the
    motor's ``speed_max_rpm`` the vehicle's top speed (``Vehicle.top_speed_from_motor_mps``)
    is passed, and the check's forces and powers are those of a speed the drive
    cannot reach (its torque envelope is 0 there). One line naming the speed, the
    motor speed and the limit.
    """
    v = speed_kmh / 3.6
    n_m = float(
        drv.motor_speed_rpm(drv.shaft_speed_rpm(v, veh.tyres.diameter_m), veh.gearbox.ratio)
    )
    limit = veh.motor.speed_max_rpm
    out = []
    if n_m > limit * (1.0 + 1e-9):
        out.append(
            f"at {speed_kmh:g} km/h the motor would turn at {n_m:,.0f} rpm, beyond its "
            f"speed_max_rpm of {limit:,.0f} rpm (the vehicle's top speed is "
            f"{veh.top_speed_from_motor_mps * 3.6:.1f} km/h): the check's values are those of a "
            "speed the vehicle cannot drive"
        )
    return out + _pack_warnings(veh, speed_kmh)


def _pack_warnings(veh: Vehicle, speed_kmh: float) -> list[str]:
    """The pack's limits the check's values run into: its power (P_B and I_B are then the
    limit's, below the motor's input) and its charge (the hour's Q, SOC and distance are
    then to the moment it is empty). A probe's 200 km/h showed P_m 94 kW beside P_B 90 kW
    and "SOC after 1 h 0" with no word of either."""
    v = np.array([speed_kmh / 3.6])
    k, *_ = run_steps(veh, v, v.copy(), np.array([1.0]), 0.0, 0.0, veh.auxiliary_w)
    out = []
    if bool(k["over_battery"][0]):
        out.append(
            f"at {speed_kmh:g} km/h the drive asks more than the pack can deliver (U0^2 / 4R): "
            f"P_B and I_B are that limit's, {k['battery_power_w'][0] / 1000.0:.4g} kW, below "
            "what the motor takes"
        )
    i_b = float(k["battery_current_a"][0])
    if i_b > 0.0:
        hours = veh.battery.initial_soc * veh.battery.capacity_c / i_b / 3600.0  # eq. (14)
        if hours < 1.0:
            out.append(
                f"the pack is empty after about {60.0 * hours:.0f} min at {speed_kmh:g} km/h: "
                "the charge, SOC and distance 'in 1 h' are to that moment"
            )
    return out


def check_json(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ``evsim check --json`` form: exactly symbol, quantity, unit, value, paper."""
    return [{k: r[k] for k in ("symbol", "quantity", "unit", "value", "paper")} for r in rows]
