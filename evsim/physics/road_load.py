"""Road-load forces at the wheel: Bhatt (2016) eqs. (1)-(4), grade and inertia.

All functions take and return numpy arrays (or scalars) in SI units and
broadcast over any shape, so one call serves a time series, a batch of
variants ``(n_variants, n_steps)`` or a single operating point.

Resistive forces oppose motion: they are zero at standstill (a vehicle at
rest needs no tractive force; the brakes hold it) and carry the sign of the
speed otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from evsim.constants import ROLLING_REFERENCE_SPEED_MPS

Array = NDArray[np.float64]


def aero_drag_n(
    speed_mps: ArrayLike,
    air_density_kgpm3: ArrayLike,
    frontal_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    wind_mps: ArrayLike = 0.0,
) -> Array:
    r"""Aerodynamic drag, eq. (1).

    .. math:: F_L = \tfrac12 \rho A c_w (v + v_w) |v + v_w|

    Parameters
    ----------
    speed_mps : vehicle speed over ground [m/s]
    air_density_kgpm3 : air density rho [kg/m^3]
    frontal_area_m2 : frontal area A [m^2]
    drag_coefficient : c_w [-]
    wind_mps : head-wind speed (positive against the vehicle) [m/s]

    Returns
    -------
    Drag force [N], positive against forward motion.

    Source: Bhatt (2016) eq. (1); the wind term is evsim's extension (zero in the paper).
    """
    v_air = np.asarray(speed_mps, dtype=float) + wind_mps
    return (
        0.5
        * np.asarray(air_density_kgpm3)
        * frontal_area_m2
        * drag_coefficient
        * v_air
        * np.abs(v_air)
    )


def rolling_coefficient(
    speed_mps: ArrayLike,
    f_r0: ArrayLike,
    f_r1: ArrayLike,
    f_r4: ArrayLike,
    reference_speed_mps: float = ROLLING_REFERENCE_SPEED_MPS,
) -> Array:
    r"""Speed-dependent rolling-resistance coefficient, eq. (3) (Mitschke).

    .. math:: f_r = f_{R0} + f_{R1} \frac{v}{v_{ref}} + f_{R4} \left(\frac{v}{v_{ref}}\right)^4

    Parameters
    ----------
    speed_mps : speed [m/s] (its magnitude is used)
    f_r0, f_r1, f_r4 : polynomial coefficients [-]
    reference_speed_mps : v_ref, 100 km/h = 27.78 m/s in the paper [m/s]

    Returns
    -------
    f_r [-]. Source: Bhatt (2016) eq. (3), after Mitschke & Wallentowitz.
    """
    x = np.abs(np.asarray(speed_mps, dtype=float)) / reference_speed_mps
    return f_r0 + f_r1 * x + f_r4 * x**4


def _motion_sign(speed_mps: ArrayLike) -> Array:
    return np.sign(np.asarray(speed_mps, dtype=float))


def rolling_resistance_n(
    speed_mps: ArrayLike,
    mass_kg: ArrayLike,
    gravity_mps2: ArrayLike,
    coefficient: ArrayLike,
    slope_pct: ArrayLike = 0.0,
) -> Array:
    r"""Rolling resistance, eq. (2), on the normal force of a slope.

    .. math:: F_R = m g f_r \cos(\arctan(\alpha/100))\,\mathrm{sign}(v)

    Parameters
    ----------
    speed_mps : speed [m/s]; the force is zero at standstill
    mass_kg : vehicle mass m [kg]
    gravity_mps2 : g [m/s^2]
    coefficient : rolling coefficient f_r [-], e.g. from :func:`rolling_coefficient`
    slope_pct : road slope alpha [%] (the paper's Table I: 0 %)

    Returns
    -------
    Force [N]. Source: Bhatt (2016) eq. (2); the cosine (normal force on a
    slope) is evsim's, 0.9998 at 2 %.
    """
    cos_theta = np.cos(np.arctan(np.asarray(slope_pct, dtype=float) / 100.0))
    return np.asarray(mass_kg) * gravity_mps2 * coefficient * cos_theta * _motion_sign(speed_mps)


def bearing_friction_n(
    speed_mps: ArrayLike, mass_kg: ArrayLike, gravity_mps2: ArrayLike, k_b: ArrayLike
) -> Array:
    r"""Bearing and mechanical friction, eq. (4).

    .. math:: F_B = m g k_B\,\mathrm{sign}(v)

    Parameters
    ----------
    speed_mps : speed [m/s]; the force is zero at standstill
    mass_kg : m [kg]
    gravity_mps2 : g [m/s^2]
    k_b : bearing/mechanical friction constant k_B [-] (0.005 in the paper)

    Returns
    -------
    Force [N]. Source: Bhatt (2016) eq. (4).
    """
    return np.asarray(mass_kg) * gravity_mps2 * k_b * _motion_sign(speed_mps)


def grade_force_n(mass_kg: ArrayLike, gravity_mps2: ArrayLike, slope_pct: ArrayLike) -> Array:
    r"""Climbing force on a slope given in percent.

    .. math:: F_S = m g \sin(\arctan(\alpha/100))

    Parameters
    ----------
    mass_kg : m [kg]
    gravity_mps2 : g [m/s^2]
    slope_pct : alpha = 100 * rise/run [%]; negative downhill

    Returns
    -------
    Force [N], positive uphill. Source: textbook statics (Bhatt 2016 uses a
    slope input in percent, Table III).
    """
    theta = np.arctan(np.asarray(slope_pct, dtype=float) / 100.0)
    return np.asarray(mass_kg) * gravity_mps2 * np.sin(theta)


def inertia_force_n(
    mass_kg: ArrayLike, acceleration_mps2: ArrayLike, rotating_mass_factor: ArrayLike = 1.0
) -> Array:
    r"""Force to accelerate the vehicle, with rotating masses.

    .. math:: F_a = \lambda m a

    Parameters
    ----------
    mass_kg : m [kg]
    acceleration_mps2 : a [m/s^2], negative when decelerating
    rotating_mass_factor : lambda [-] (1.1 in the paper's acceleration check)

    Returns
    -------
    Force [N]. Source: Bhatt (2016) eq. (16) uses lambda; whether its Simulink
    model does is not stated (PAPER.md).
    """
    return np.asarray(rotating_mass_factor) * mass_kg * np.asarray(acceleration_mps2, dtype=float)
