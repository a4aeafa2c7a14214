"""Wheel, shaft and gearbox: Bhatt (2016) eqs. (5)-(11), (14)-(16).

Scalar equations in SI units (:mod:`evsim.physics.equation`). Power flows in both directions. Motoring (shaft power > 0): the gearbox
loses on the way to the wheel, so the motor supplies more than the shaft
needs. Recuperation (shaft power < 0): the gearbox loses on the way back, so
the motor receives less than the wheel gives.
"""

from __future__ import annotations

import math
import re

from evsim.constants import INCH_M
from evsim.physics.equation import equation

_TYRE = re.compile(r"^\s*(\d{3})\s*/\s*(\d{2,3})\s*Z?R\s*(\d{2}(?:\.\d)?)\s*$", re.IGNORECASE)


def parse_tyre_size(size: str) -> tuple[float, float, float]:
    """Split an ISO metric tyre size such as ``"155/70 R13"``.

    Returns
    -------
    (section width [mm], aspect ratio [%], rim diameter [inch])

    Raises
    ------
    ValueError if the text is not of the form ``WWW/AA RDD``.
    """
    m = _TYRE.match(size)
    if not m:
        raise ValueError(f"tyre size {size!r} is not of the form 'WWW/AA RDD' (e.g. '155/70 R13')")
    return float(m.group(1)), float(m.group(2)), float(m.group(3))


@equation
def tyre_diameter_m(width_mm: float, aspect_pct: float, rim_in: float) -> float:
    r"""Unloaded wheel diameter from an ISO tyre size (paper's Fig. 2).

    .. math:: D_{wheel} = D_{rim} + 2H,\quad H = w \cdot \mathrm{aspect}/100

    Parameters
    ----------
    width_mm : section width w [mm]
    aspect_pct : sidewall height as a percent of the width [%]
    rim_in : rim diameter [inch]

    Returns
    -------
    Diameter [m]; 155/70 R13 gives 0.3302 + 2 * 0.1085 = 0.5472 m.
    Source: Bhatt (2016), Section I, Fig. 2.
    """
    return rim_in * INCH_M + 2.0 * width_mm * aspect_pct / 100.0 / 1000.0


@equation
def shaft_power_w(force_n: float, speed_mps: float) -> float:
    r"""Shaft (wheel) power, eq. (6): :math:`P_S = F_S v` [W]."""
    return force_n * speed_mps


@equation
def shaft_speed_rpm(speed_mps: float, wheel_diameter_m: float) -> float:
    r"""Wheel/shaft speed, eq. (7): :math:`n_s = 60 v / (\pi D_{wheel})` [rpm].

    Parameters: speed [m/s], wheel diameter [m].
    """
    return 60.0 * speed_mps / (math.pi * wheel_diameter_m)


@equation
def shaft_torque_nm(force_n: float, wheel_radius_m: float) -> float:
    r"""Shaft torque, eq. (8): :math:`M_S = F_S r` [N m]."""
    return force_n * wheel_radius_m


@equation
def motor_speed_rpm(shaft_speed: float, gear_ratio: float) -> float:
    r"""Motor speed, eq. (10): :math:`n_m = n_s i` [rpm]."""
    return shaft_speed * gear_ratio


@equation
def angular_speed_radps(speed_rpm: float) -> float:
    r"""Angular speed of a shaft: :math:`\omega = \pi n / 30` [rad/s] from n [rpm]."""
    return speed_rpm * (math.pi / 30.0)


@equation
def motor_torque_nm(shaft_torque: float, gear_ratio: float, gearbox_efficiency: float) -> float:
    r"""Motor torque through the gearbox, eq. (9), in both directions.

    .. math::
        M_m = \frac{M_S}{\eta_g i}\ (M_S \ge 0),\qquad
        M_m = \frac{M_S \eta_g}{i}\ (M_S < 0)

    Parameters
    ----------
    shaft_torque : M_S [N m], negative in recuperation
    gear_ratio : i [-]
    gearbox_efficiency : eta_g [-]

    Returns
    -------
    Motor torque [N m]. Source: Bhatt (2016) eq. (9); the recuperation branch
    follows the paper's Section III (losses on the way back).
    """
    if shaft_torque >= 0.0:
        return shaft_torque / (gearbox_efficiency * gear_ratio)
    return shaft_torque * gearbox_efficiency / gear_ratio


@equation
def motor_mech_power_w(shaft_power: float, gearbox_efficiency: float) -> float:
    r"""Mechanical power at the motor shaft from the wheel power, in both directions.

    .. math:: P_m = P_S/\eta_g\ (P_S \ge 0),\qquad P_m = P_S \eta_g\ (P_S < 0)

    Equals :math:`\pi n_m M_m / 30`, eq. (11), by construction [W]. The gearbox
    loses in the direction of the flow: eqs. (9)-(11) with the paper's Section III.
    """
    if shaft_power >= 0.0:
        return shaft_power / gearbox_efficiency
    return shaft_power * gearbox_efficiency


@equation
def wheel_power_from_motor_w(motor_power: float, gearbox_efficiency: float) -> float:
    r"""Wheel power a recuperating motor absorbs: :math:`P_S = P_m / \eta_g` for :math:`P_m < 0` [W].

    The inverse of :func:`motor_mech_power_w` in recuperation: what the driveline
    takes from the wheel when the motor receives ``motor_power``.
    """
    return motor_power / gearbox_efficiency


@equation
def torque_from_power_nm(power_w: float, omega_radps: float) -> float:
    r"""Torque of a shaft power: :math:`M = P / \omega` [N m]; 0 at standstill (no torque is needed)."""
    return power_w / omega_radps if omega_radps > 0 else 0.0


@equation
def rotational_power_w(speed_rpm: float, torque_nm: float) -> float:
    r"""Power of a rotating shaft, eq. (11): :math:`P = \pi n M / 30` [W]."""
    return math.pi * speed_rpm * torque_nm / 30.0


@equation
def wheel_torque_from_motor_nm(
    motor_torque: float, gear_ratio: float, gearbox_efficiency: float
) -> float:
    r"""Wheel torque delivered by a motor torque, eq. (15 context): :math:`M_{wheel} = i M_m \eta_g` [N m]."""
    return gear_ratio * motor_torque * gearbox_efficiency


@equation
def acceleration_from_wheel_force_mps2(
    wheel_force_n: float, mass_kg: float, rotating_mass_factor: float
) -> float:
    r"""Acceleration the wheel force gives, eq. (16): :math:`a = F_{wheel}/(m \lambda)` [m/s^2].

    The paper's check neglects the road load at the start (v = 0).
    """
    return wheel_force_n / (mass_kg * rotating_mass_factor)
