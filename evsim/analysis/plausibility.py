"""Vehicle values that are possible but no road vehicle has: a warning, not a refusal.

The vehicle reader (:mod:`evsim.inputs.vehicle`) refuses what is impossible (a
negative mass, an efficiency above 1). What it lets through may still be a slip
that makes every number of the run wrong without a word: a mass typed in tonnes
(1.2 for 1200 kg), a pack voltage one decimal off (5.36 V for 53.6 V), a drag
coefficient in per cent. :func:`implausible_values` names each value outside
the range that spans every road vehicle, from a light electric quadricycle to a
heavy truck combination, so the run goes on and says so (``results.json``
``warnings``, the CLI summary and the report).

The bounds (:data:`BOUNDS`) are wide on purpose: a value inside them is not
checked for being right, only for being a road vehicle's. Each bound's reason:

* ``vehicle.mass_kg`` 100 kg - 60 t: an electric moped with its rider is about
  100 kg; the heaviest road combinations allowed in Europe are the Nordic
  modular (EMS) trucks of 60 t (Sweden and Finland allow up to 64-76 t on
  chosen roads; EU Directive 96/53/EC sets 40-44 t elsewhere).
* ``vehicle.frontal_area_m2`` 0.3 - 10.5 m^2: a motorcycle with its rider is
  0.5-0.8 m^2, a streamlined two-wheeler about 0.3 m^2; a truck's is at most
  its legal width times height, 2.55 m x 4 m = 10.2 m^2 (Directive 96/53/EC).
* ``vehicle.drag_coefficient`` 0.15 - 1.2: the most streamlined production
  cars are near 0.20 (Mercedes EQS, Lucid Air), record prototypes near 0.15;
  an upright rider or a truck cab is 0.6-1.0, a flat plate about 1.2
  (Hucho, Aerodynamik des Automobils, 5th ed., 2005).
* rolling coefficient at 50 km/h (eq. 3 with the file's ``rolling_f0``,
  ``rolling_f1``, ``rolling_f4``) 0.003 - 0.04: low-rolling-resistance truck
  tyres are about 0.004, car tyres 0.006-0.015 on asphalt, 0.02-0.03 on gravel
  (Mitschke & Wallentowitz, Dynamik der Kraftfahrzeuge, 2014, sec. 2.2; EU tyre
  label classes A-E: 6.5-12 kg/t for cars, 4-8 kg/t for trucks); a vehicle with
  a coast-down road load does not use eq. 3, nor the frontal area and drag
  coefficient, and they are not checked here.
* ``drivetrain.gearbox_efficiency`` >= 0.80: a single-speed EV reduction is
  0.95-0.98, a multi-stage or worm gear not below 0.80. No upper bound below 1:
  a lossless gearbox is an idealisation, not a slip.
* ``motor.constant_efficiency`` >= 0.50: a motor and inverter run at 0.70-0.97
  over a drive cycle; a hub motor of an e-scooter at least 0.6.
* ``battery.open_circuit_voltage_v`` 24 - 1500 V: small electric vehicles run
  on 24-72 V packs (the e2o's 48 V nominal), cars and trucks on 300-900 V; 1500 V
  DC is the top of the low-voltage range (Directive 2014/35/EU) no traction pack
  exceeds.
* ``battery.capacity_ah`` 2 - 3000 Ah and pack energy (U0 x capacity)
  0.3 - 2000 kWh: an e-scooter pack is 0.3-1 kWh, the largest truck packs are
  about 1 MWh (Tesla Semi, Mercedes eActros 600: 621 kWh).
* A vehicle with ``[battery.ocv_table]`` runs on the table, not on
  ``open_circuit_voltage_v``: each knot of the table is held to the voltage
  range (the one farthest outside is named: a cell's OCV typed for the
  pack's), and the pack energy is the capacity times the table's mean over
  SOC 0..1 (clamped at its ends, as the model reads it).
* ``tyres`` diameter 0.25 - 1.5 m: a small scooter wheel is about 0.3 m, a
  truck tyre about 1.1 m, an agricultural road tractor's rear wheel 1.5 m.

A value outside a bound gives one line naming the parameter path, the value,
the range and a hint at the likely slip.

A motor map that ends short of the motor's own ``speed_max_rpm`` or
``torque_max_nm`` (by more than 1 %) gets one line too
(:func:`map_coverage`): beyond its last row or column every operating point
takes the map's edge efficiency, which a run flags step by step
(``outside_map``), and an axis that ends below a fifth of ``speed_max_rpm`` but would reach half
of it in rad/s is named as likely in rad/s. So does a map whose best efficiency is
below 0.5 (:func:`map_efficiency`): per cent divided by 100 twice, or losses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evsim.model.components import Vehicle
from evsim.physics.motor import EFFICIENCY_FLOOR
from evsim.physics.road_load import rolling_coefficient

__all__ = [
    "BOUNDS",
    "MAP_BEST_EFFICIENCY_LOW",
    "ROLLING_CHECK_SPEED_KMH",
    "Bound",
    "implausible_values",
    "map_coverage",
    "map_efficiency",
]


@dataclass(frozen=True)
class Bound:
    """The range of a vehicle value that road vehicles span: ``low <= value <= high``."""

    path: str
    unit: str
    low: float
    high: float
    #: what a value outside usually is (shown after the range)
    hint: str


#: Speed at which the rolling coefficient of eq. (3) is checked [km/h] (the paper's check speed).
ROLLING_CHECK_SPEED_KMH = 50.0

_INF = float("inf")

#: Every checked value; the reasons are in the module docstring.
BOUNDS: dict[str, Bound] = {
    b.path: b
    for b in (
        Bound("vehicle.mass_kg", "kg", 100.0, 60_000.0, "a mass in tonnes, or in grams?"),
        Bound("vehicle.frontal_area_m2", "m^2", 0.3, 10.5, "an area in cm^2 or a width alone?"),
        Bound("vehicle.drag_coefficient", "", 0.15, 1.2, "a c_w in per cent?"),
        Bound(
            "tyres.rolling_coefficient",
            "",
            0.003,
            0.04,
            "a decimal slip in rolling_f0, rolling_f1 or rolling_f4?",
        ),
        Bound("drivetrain.gearbox_efficiency", "", 0.80, _INF, "an efficiency in per cent?"),
        Bound("motor.constant_efficiency", "", 0.50, _INF, "an efficiency in per cent?"),
        Bound("battery.open_circuit_voltage_v", "V", 24.0, 1500.0, "a decimal slip?"),
        Bound("battery.ocv_table.ocv_v", "V", 24.0, 1500.0, "a decimal slip?"),
        Bound("battery.capacity_ah", "Ah", 2.0, 3000.0, "a capacity in mAh or in kWh?"),
        Bound("battery.energy_kwh", "kWh", 0.3, 2000.0, "a slip in the voltage or the capacity?"),
        Bound("tyres.diameter_m", "m", 0.25, 1.5, "a diameter in mm or inches?"),
    )
}


def _values(veh: Vehicle) -> dict[str, float | None]:
    """The checked values of ``veh`` by :data:`BOUNDS` path (None: not used by this vehicle)."""
    ty, ba = veh.tyres, veh.battery
    f_r = rolling_coefficient(ROLLING_CHECK_SPEED_KMH / 3.6, ty.f_r0, ty.f_r1, ty.f_r4)
    coast = veh.coastdown is not None
    u0: float | None = ba.open_circuit_voltage_v
    knot: float | None = None
    mean_ocv = ba.open_circuit_voltage_v
    if ba.ocv_table is not None:  # the table replaces the constant
        x = np.asarray(ba.ocv_table.x, dtype=float)
        y = np.asarray(ba.ocv_table.y, dtype=float)
        b = BOUNDS["battery.ocv_table.ocv_v"]
        # the knot farthest outside the range (the lowest when all are inside)
        knot = float(y.max()) if y.max() > b.high else float(y.min())
        soc = np.union1d(np.clip(x, 0.0, 1.0), [0.0, 1.0])
        u = np.interp(soc, x, y)
        mean_ocv = float(np.sum((u[1:] + u[:-1]) * np.diff(soc)) / 2.0)
        u0 = None
    return {
        "vehicle.mass_kg": veh.chassis.mass_kg,
        # a coast-down road load replaces the drag and the rolling resistance: not used, not checked
        "vehicle.frontal_area_m2": None if coast else veh.chassis.frontal_area_m2,
        "vehicle.drag_coefficient": None if coast else veh.chassis.drag_coefficient,
        "tyres.rolling_coefficient": None if coast else f_r,
        "drivetrain.gearbox_efficiency": veh.gearbox.efficiency,
        "motor.constant_efficiency": veh.motor.constant_efficiency,
        "battery.open_circuit_voltage_v": u0,
        "battery.ocv_table.ocv_v": knot,
        "battery.capacity_ah": ba.capacity_ah,
        "battery.energy_kwh": mean_ocv * ba.capacity_ah / 1000.0,
        "tyres.diameter_m": ty.diameter_m,
    }


def _range(b: Bound) -> str:
    unit = f" {b.unit}" if b.unit else ""
    if b.high == _INF:
        return f">= {b.low:g}{unit}"
    return f"{b.low:g}-{b.high:g}{unit}"


def implausible_values(veh: Vehicle) -> list[str]:
    """One line per value of ``veh`` outside what road vehicles have (:data:`BOUNDS`).

    Each line names the parameter path, the value, the range of road vehicles and
    the slip it may be, e.g. ``vehicle.mass_kg = 1.2 kg is outside what road
    vehicles have (100-60000 kg): a mass in tonnes, or in grams? The run goes on
    with it.`` An empty list: every checked value is a road vehicle's.
    """
    out: list[str] = []
    for path, value in _values(veh).items():
        if value is None:
            continue
        b = BOUNDS[path]
        if b.low <= value <= b.high:
            continue
        unit = f" {b.unit}" if b.unit else ""
        what = path
        if path == "tyres.rolling_coefficient":
            what = f"the rolling coefficient at {ROLLING_CHECK_SPEED_KMH:g} km/h (eq. 3)"
        elif path == "battery.energy_kwh":
            what = (
                "the pack energy (open_circuit_voltage_v x capacity_ah)"
                if veh.battery.ocv_table is None
                else "the pack energy (capacity_ah x the OCV table's mean over SOC)"
            )
        out.append(
            f"{what} = {value:.4g}{unit} is outside what road vehicles have ({_range(b)}): "
            f"{b.hint} The run goes on with it."
        )
    return out + map_coverage(veh) + map_efficiency(veh)


#: The best efficiency a motor map must reach somewhere before it is named: motor-inverter
#: drives reach 0.85 (a small induction drive) to 0.97 (a permanent-magnet machine).
MAP_BEST_EFFICIENCY_LOW = 0.5


def map_efficiency(veh: Vehicle) -> list[str]:
    """One line when no point of ``veh``'s motor map reaches :data:`MAP_BEST_EFFICIENCY_LOW`,
    and one for a 0 rpm row (0 N m column) of zeros beside a coarse first step.

    A map whose efficiencies were divided by 100 once too often (0.0092 for 92 %), or
    written as losses, is read as given; every step then draws some ten times the
    energy, and the range comes out a tenth. A measured map often holds 0 at 0 rpm
    (no mechanical power there); with its next speed at 2000 rpm of 10,000 every step
    below 2000 rpm is interpolated towards 0 (a probe: +72 % energy in a city cycle).
    """
    mo = veh.motor
    m = mo.efficiency_map
    if m is None or mo.constant_efficiency is not None:
        return []
    name = mo.map_file or "the efficiency map"
    out = []
    best = float(np.max(m.efficiency))
    if best < MAP_BEST_EFFICIENCY_LOW:
        out.append(
            f"motor.map ({name}) reaches an efficiency of {best:.3g} at best, where "
            "motor-inverter drives reach 0.85-0.97: efficiencies divided by 100 twice, or "
            "losses instead of efficiencies? The run goes on with it."
        )
    speeds, torques = np.asarray(m.speed_rpm), np.asarray(m.torque_nm)
    eta = np.asarray(m.efficiency)
    for axis, values, limit, unit, key, edge in (
        ("speed", speeds, mo.speed_max_rpm, "rpm", "speed_max_rpm", eta[0, torques > 0]),
        ("torque", torques, mo.torque_max_nm, "N m", "torque_max_nm", eta[speeds > 0, 0]),
    ):
        zeros = edge.size and np.all(edge < EFFICIENCY_FLOOR)  # read as no efficiency
        if not (values.size > 1 and values[0] == 0.0 and zeros):
            continue
        if values[1] <= MAP_ZERO_EDGE_SHARE * limit:
            continue
        out.append(
            f"motor.map ({name}) reads 0 at 0 {unit} and its next {axis} is {values[1]:g} "
            f"{unit} ({values[1] / limit:.0%} of {key}): the efficiency below it is "
            "interpolated towards 0, so every step there is priced with large losses; a "
            f"finer grid near 0 {unit}, or the next {axis}'s efficiency repeated at 0, "
            "avoids it. The run goes on with it."
        )
    return out


#: A map's first speed (torque) step may span this share of the motor's range when its
#: 0 rpm row (0 N m column) reads 0: the bundled maps' steps are 1-1.5 %.
MAP_ZERO_EDGE_SHARE = 0.05


#: A motor map may end this far short of the motor's limits before it is named (rounding
#: of a measured grid's last row).
MAP_SHORT_SHARE = 0.01
_RPM_PER_RADPS = 30.0 / np.pi


def map_coverage(veh: Vehicle) -> list[str]:
    """One line when ``veh``'s motor map ends short of its ``speed_max_rpm`` or ``torque_max_nm``.

    Beyond the map's last speed or torque the kernel takes the edge value (and flags
    the step ``outside_map``): a map whose speeds were written in rad/s under
    ``speed_rpm`` (838 for 8000 rpm) prices nearly every step at its top row.
    """
    mo = veh.motor
    m = mo.efficiency_map
    if m is None or mo.constant_efficiency is not None:
        return []
    short = []
    n_top = float(np.max(m.speed_rpm))
    t_top = float(np.max(m.torque_nm))
    if n_top < (1.0 - MAP_SHORT_SHARE) * mo.speed_max_rpm:
        hint = ""
        if n_top < 0.2 * mo.speed_max_rpm <= 0.4 * n_top * _RPM_PER_RADPS:
            hint = f" (speeds in rad/s? {n_top:g} rad/s is {n_top * _RPM_PER_RADPS:.0f} rpm)"
        short.append(
            f"speeds up to {n_top:g} rpm, short of speed_max_rpm = {mo.speed_max_rpm:g}{hint}"
        )
    if t_top < (1.0 - MAP_SHORT_SHARE) * mo.torque_max_nm:
        short.append(f"torques up to {t_top:g} N m, short of torque_max_nm = {mo.torque_max_nm:g}")
    if not short:
        return []
    return [
        f"motor.map ({mo.map_file or 'the efficiency map'}) covers {' and '.join(short)}: "
        "beyond it every operating point takes the map's edge efficiency (flagged outside_map). "
        "The run goes on with it."
    ]
