"""Wheel, shaft and gearbox: Bhatt (2016) eqs. (5)-(11), (14)-(16).

Power flows in both directions. Motoring (shaft power > 0): the gearbox
loses on the way to the wheel, so the motor supplies more than the shaft
needs. Recuperation (shaft power < 0): the gearbox loses on the way back, so
the motor receives less than the wheel gives.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numpy.typing import ArrayLike, NDArray

from evsim.constants import INCH_M

Array = NDArray[np.float64]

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


def shaft_power_w(force_n: ArrayLike, speed_mps: ArrayLike) -> Array:
    r"""Shaft (wheel) power, eq. (6): :math:`P_S = F_S v` [W]."""
    return np.asarray(force_n, dtype=float) * speed_mps


def shaft_speed_rpm(speed_mps: ArrayLike, wheel_diameter_m: ArrayLike) -> Array:
    r"""Wheel/shaft speed, eq. (7): :math:`n_s = 60 v / (\pi D_{wheel})` [rpm].

    Parameters: speed [m/s], wheel diameter [m].
    """
    return 60.0 * np.asarray(speed_mps, dtype=float) / (math.pi * np.asarray(wheel_diameter_m))


def shaft_torque_nm(force_n: ArrayLike, wheel_radius_m: ArrayLike) -> Array:
    r"""Shaft torque, eq. (8): :math:`M_S = F_S r` [N m]."""
    return np.asarray(force_n, dtype=float) * wheel_radius_m


def motor_speed_rpm(shaft_speed: ArrayLike, gear_ratio: ArrayLike) -> Array:
    r"""Motor speed, eq. (10): :math:`n_m = n_s i` [rpm]."""
    return np.asarray(shaft_speed, dtype=float) * gear_ratio


def motor_torque_nm(
    shaft_torque: ArrayLike, gear_ratio: ArrayLike, gearbox_efficiency: ArrayLike
) -> Array:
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
    m = np.asarray(shaft_torque, dtype=float)
    return np.where(
        m >= 0.0,
        m / (np.asarray(gearbox_efficiency) * gear_ratio),
        m * gearbox_efficiency / gear_ratio,
    )


def motor_mech_power_w(shaft_power: ArrayLike, gearbox_efficiency: ArrayLike) -> Array:
    r"""Mechanical power at the motor shaft from the wheel power, in both directions.

    .. math:: P_m = P_S/\eta_g\ (P_S \ge 0),\qquad P_m = P_S \eta_g\ (P_S < 0)

    Equals :math:`\pi n_m M_m / 30`, eq. (11), by construction [W].
    """
    p = np.asarray(shaft_power, dtype=float)
    return np.where(p >= 0.0, p / gearbox_efficiency, p * gearbox_efficiency)


def rotational_power_w(speed_rpm: ArrayLike, torque_nm: ArrayLike) -> Array:
    r"""Power of a rotating shaft, eq. (11): :math:`P = \pi n M / 30` [W]."""
    return math.pi * np.asarray(speed_rpm, dtype=float) * np.asarray(torque_nm) / 30.0


def wheel_torque_from_motor_nm(
    motor_torque: ArrayLike, gear_ratio: ArrayLike, gearbox_efficiency: ArrayLike
) -> Array:
    r"""Wheel torque delivered by a motor torque, eq. (15 context): :math:`M_{wheel} = i M_m \eta_g` [N m]."""
    return np.asarray(gear_ratio) * np.asarray(motor_torque, dtype=float) * gearbox_efficiency


def acceleration_from_wheel_force_mps2(
    wheel_force_n: ArrayLike, mass_kg: ArrayLike, rotating_mass_factor: ArrayLike
) -> Array:
    r"""Acceleration the wheel force gives, eq. (16): :math:`a = F_{wheel}/(m \lambda)` [m/s^2].

    The paper's check neglects the road load at the start (v = 0).
    """
    return np.asarray(wheel_force_n, dtype=float) / (np.asarray(mass_kg) * rotating_mass_factor)
