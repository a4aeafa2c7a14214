r"""Vehicle performance: acceleration time, top speed and gradeability.

Forward model: the largest tractive force the drive gives at a speed, from
the motor's torque envelope through the gearbox,

.. math:: F_{tr}(v) = T_{max}(n_m)\, i\, \eta_g / r,\qquad n_m = 60 v i / (\pi D)

against the road load of :mod:`evsim.physics.road_load`. Battery power
limits the electrical input as well (Rint, eq. 13).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from evsim.model.components import Vehicle
from evsim.physics import battery as bat
from evsim.physics import drivetrain as drv
from evsim.physics import road_load as rl
from evsim.physics.equation import elementwise


def tractive_force_max_n(
    veh: Vehicle, speed_mps: np.ndarray | float, auxiliary_w: float = 0.0
) -> np.ndarray:
    """Largest wheel force the drive delivers at ``speed_mps`` [N] (0 past the motor's speed limit).

    The same steps as :func:`_tractive_force_max` at each speed, with the
    motor's efficiency looked up for all the speeds in one compiled call.
    """
    n_m, t_max = elementwise(lambda v: _envelope(veh, v), speed_mps, outputs=2)
    eta = _efficiency_at_envelope(veh, n_m, t_max)
    return elementwise(lambda n, t, e: _tractive_from(veh, n, t, e, auxiliary_w), n_m, t_max, eta)


def _envelope(veh: Vehicle, v: float) -> tuple[float, float]:
    """Motor speed [rpm] at road speed ``v`` [m/s] and the torque envelope there [N m]."""
    n_m = drv.motor_speed_rpm(drv.shaft_speed_rpm(v, veh.tyres.diameter_m), veh.gearbox.ratio)
    return n_m, float(veh.motor.max_torque_nm(n_m))


def _efficiency_at_envelope(veh: Vehicle, n_m: ArrayLike, t_max: ArrayLike) -> np.ndarray:
    """The motor's efficiency at full torque (only the battery limit needs it; NaN without one)."""
    if veh.battery.resistance_ohm > 0:
        return veh.motor.efficiency(n_m, t_max)[0]
    return np.full(np.shape(n_m), np.nan)


def _tractive_from(veh: Vehicle, n_m: float, t_max: float, eta: float, auxiliary_w: float) -> float:
    """Wheel force [N] from the envelope's torque at ``n_m`` and the battery limit there.

    The battery delivers at most ``U^2/(4R)`` (eq. 13) less the auxiliary load, through the
    motor's efficiency ``eta`` at that point."""
    gb, ba = veh.gearbox, veh.battery
    if ba.resistance_ohm > 0:
        p_el_max = bat.max_discharge_power_w(ba.open_circuit_voltage_v, ba.resistance_ohm)
        p_el_max -= auxiliary_w
        omega = drv.angular_speed_radps(n_m)
        t_batt = p_el_max * eta / omega if omega > 0 else math.inf
        t_max = min(t_max, t_batt)
    return drv.wheel_torque_from_motor_nm(t_max, gb.ratio, gb.efficiency) / veh.tyres.radius_m


def _tractive_force_max(veh: Vehicle, v: float, auxiliary_w: float) -> float:
    """:func:`tractive_force_max_n` at one speed (the integrators' and bisections' steps)."""
    n_m, t_max = _envelope(veh, v)
    eta = float(_efficiency_at_envelope(veh, n_m, t_max))
    return _tractive_from(veh, n_m, t_max, eta, auxiliary_w)


def _surplus(veh: Vehicle, v: float, slope_pct: float) -> float:
    """Tractive force left over the road load at steady speed ``v`` on ``slope_pct`` [N]."""
    return _tractive_force_max(veh, v, 0.0) - _resistance(veh, v, slope_pct)


def resistance_n(veh: Vehicle, speed_mps: np.ndarray | float, slope_pct: float) -> np.ndarray:
    """Road load at steady speed: drag + rolling + bearing + grade [N]."""
    return elementwise(lambda v: _resistance(veh, v, slope_pct), speed_mps)


def _resistance(veh: Vehicle, v: float, slope_pct: float) -> float:
    ch, ty, env = veh.chassis, veh.tyres, veh.environment
    vv = max(v, 1e-9)  # just moving: the resistive forces act
    m, g = ch.mass_kg, env.gravity_mps2
    cos_theta, sin_theta = rl.slope_angle(slope_pct)
    f_r = rl.rolling_coefficient(vv, ty.f_r0, ty.f_r1, ty.f_r4)
    return (
        rl.aero_drag_n(
            vv, env.air_density_kgpm3, ch.frontal_area_m2, ch.drag_coefficient, env.wind_mps
        )
        + rl.rolling_resistance_n(vv, m, g, f_r, cos_theta)
        + rl.bearing_friction_n(vv, m, g, ty.k_b)
        + rl.grade_force_n(m, g, sin_theta)
    )


def acceleration_time_s(
    veh: Vehicle, to_kmh: float = 60.0, slope_pct: float = 0.0, dt_s: float = 0.01
) -> float | None:
    """Time from rest to ``to_kmh`` at full torque [s]; None if the vehicle cannot reach it.

    Integrates :math:`\\lambda m\\, dv/dt = F_{tr}(v) - F_{res}(v)` with the
    midpoint rule at ``dt_s``.
    """
    m_eff = veh.chassis.rotating_mass_factor * veh.chassis.mass_kg
    target = to_kmh / 3.6
    v, t = 0.0, 0.0
    while v < target:

        def acc(x: float) -> float:
            return _surplus(veh, x, slope_pct) / m_eff

        a1 = acc(v)
        a2 = acc(v + 0.5 * dt_s * a1)
        if a2 <= 1e-6:
            return None
        v_new = v + dt_s * a2
        if v_new >= target:
            return t + dt_s * (target - v) / (v_new - v)
        v, t = v_new, t + dt_s
        if t > 600:
            return None
    return t


def _top_speed_grid(veh: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """The speeds a top speed is bracketed on [m/s] and the tractive force at each [N]."""
    vs = np.linspace(0.05, veh.top_speed_from_motor_mps, 4000)
    return vs, tractive_force_max_n(veh, vs)


def top_speed_kmh(
    veh: Vehicle, slope_pct: float = 0.0, grid: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[float, str]:
    """Highest steady speed on a slope [km/h] and what limits it ("motor speed" or "power").

    ``grid``: :func:`_top_speed_grid` of ``veh``, for several slopes of one vehicle
    (the tractive force does not depend on the slope).
    """
    v_lim = veh.top_speed_from_motor_mps
    vs, f_tr = _top_speed_grid(veh) if grid is None else grid
    surplus = f_tr - resistance_n(veh, vs, slope_pct)
    if surplus[-1] >= 0:
        return v_lim * 3.6, "motor speed limit"
    ok = np.flatnonzero(surplus >= 0)
    if ok.size == 0:
        return 0.0, "cannot climb"
    lo, hi = vs[ok[-1]], vs[min(ok[-1] + 1, vs.size - 1)]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _surplus(veh, mid, slope_pct) >= 0:
            lo = mid
        else:
            hi = mid
    return lo * 3.6, "power (torque envelope)"


def max_gradeability_pct(veh: Vehicle, speed_kmh: float = 1.0) -> float:
    """Steepest slope the vehicle can hold a crawl speed on [%] (bisection on the slope)."""
    v = speed_kmh / 3.6
    lo, hi = 0.0, 200.0
    if _surplus(veh, v, 0.0) < 0:
        return 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _surplus(veh, v, mid) >= 0:
            lo = mid
        else:
            hi = mid
    return lo


def performance(
    veh: Vehicle, slopes_pct: list[float], accel_to_kmh: float = 60.0
) -> dict[str, Any]:
    t_acc = acceleration_time_s(veh, accel_to_kmh)
    tops = []
    grid = _top_speed_grid(veh)
    for s in slopes_pct:
        v, why = top_speed_kmh(veh, s, grid)
        tops.append({"slope_pct": s, "top_speed_kmh": v, "limited_by": why})
    return {
        "accel_to_kmh": accel_to_kmh,
        "accel_time_s": t_acc,
        "maker_accel_time_s": veh.acceleration_0_60_s if abs(accel_to_kmh - 60) < 1e-9 else None,
        "maker_top_speed_kmh": veh.top_speed_kmh,
        "top_speed": tops,
        "max_gradeability_pct": max_gradeability_pct(veh),
        "base_speed_kmh": veh.motor.base_speed_rpm
        / veh.gearbox.ratio
        * math.pi
        * veh.tyres.diameter_m
        / 60
        * 3.6,
    }
