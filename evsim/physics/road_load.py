"""Road-load forces at the wheel: Bhatt (2016) eqs. (1)-(4), grade and inertia.

Scalar equations in SI units (:mod:`evsim.physics.equation`): the compiled
step kernel calls them per step, and :func:`~evsim.physics.equation.elementwise`
applies them to arrays.

Resistive forces oppose motion: they carry the sign of the speed and are zero
at standstill (a vehicle at rest needs no tractive force; the brakes hold it).
The kernel applies that rule to the drag and the grade force, whose equations
alone would give a force at rest (head wind, slope).
"""

from __future__ import annotations

import math

from evsim.constants import ROLLING_REFERENCE_SPEED_MPS
from evsim.physics.equation import equation


@equation
def aero_drag_n(
    speed_mps: float,
    air_density_kgpm3: float,
    frontal_area_m2: float,
    drag_coefficient: float,
    wind_mps: float,
) -> float:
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
    v_air = speed_mps + wind_mps
    return 0.5 * air_density_kgpm3 * frontal_area_m2 * drag_coefficient * v_air * abs(v_air)


@equation
def rolling_coefficient(speed_mps: float, f_r0: float, f_r1: float, f_r4: float) -> float:
    r"""Speed-dependent rolling-resistance coefficient, eq. (3) (Mitschke).

    .. math:: f_r = f_{R0} + f_{R1} \frac{|v|}{v_{ref}} + f_{R4} \left(\frac{|v|}{v_{ref}}\right)^4

    Parameters
    ----------
    speed_mps : speed [m/s] (its magnitude is used)
    f_r0, f_r1, f_r4 : polynomial coefficients [-]

    Returns
    -------
    f_r [-], with v_ref = 100 km/h (the paper prints 27.78 m/s).
    Source: Bhatt (2016) eq. (3), after Mitschke & Wallentowitz.
    """
    x = abs(speed_mps) / ROLLING_REFERENCE_SPEED_MPS
    x2 = x * x
    return f_r0 + f_r1 * x + f_r4 * (x2 * x2)


@equation
def motion_sign(speed_mps: float) -> float:
    """+1 moving forward, -1 backward, 0 at standstill: the direction resistive forces oppose."""
    return 1.0 if speed_mps > 0.0 else (-1.0 if speed_mps < 0.0 else 0.0)


@equation
def slope_angle(slope_pct: float) -> tuple[float, float]:
    r"""(cos, sin) of the road angle of a slope in percent: :math:`\theta = \arctan(\alpha/100)`.

    alpha = 100 * rise/run [%], negative downhill (the paper's Table III gives 2 %).
    """
    theta = math.atan(slope_pct / 100.0)
    return math.cos(theta), math.sin(theta)


@equation
def rolling_resistance_n(
    speed_mps: float, mass_kg: float, gravity_mps2: float, coefficient: float, cos_theta: float
) -> float:
    r"""Rolling resistance, eq. (2), on the normal force of a slope.

    .. math:: F_R = m g f_r \cos\theta\,\mathrm{sign}(v)

    Parameters
    ----------
    speed_mps : speed [m/s]; the force is zero at standstill
    mass_kg : vehicle mass m [kg]
    gravity_mps2 : g [m/s^2]
    coefficient : rolling coefficient f_r [-], e.g. from :func:`rolling_coefficient`
    cos_theta : cosine of the road angle (:func:`slope_angle`; 1 on the flat)

    Returns
    -------
    Force [N]. Source: Bhatt (2016) eq. (2); the cosine (normal force on a
    slope) is evsim's, 0.9998 at 2 %.
    """
    return mass_kg * gravity_mps2 * coefficient * cos_theta * motion_sign(speed_mps)


@equation
def bearing_friction_n(speed_mps: float, mass_kg: float, gravity_mps2: float, k_b: float) -> float:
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
    return mass_kg * gravity_mps2 * k_b * motion_sign(speed_mps)


@equation
def grade_force_n(mass_kg: float, gravity_mps2: float, sin_theta: float) -> float:
    r"""Climbing force on a slope.

    .. math:: F_S = m g \sin\theta

    Parameters
    ----------
    mass_kg : m [kg]
    gravity_mps2 : g [m/s^2]
    sin_theta : sine of the road angle (:func:`slope_angle`), negative downhill

    Returns
    -------
    Force [N], positive uphill. Source: textbook statics (Bhatt 2016 uses a
    slope input in percent, Table III).
    """
    return mass_kg * gravity_mps2 * sin_theta


@equation
def inertia_force_n(mass_kg: float, acceleration_mps2: float, rotating_mass_factor: float) -> float:
    r"""Force to accelerate the vehicle, with rotating masses.

    .. math:: F_a = \lambda m a

    Parameters
    ----------
    mass_kg : m [kg]
    acceleration_mps2 : a [m/s^2], negative when decelerating
    rotating_mass_factor : lambda [-] (1.1 in the paper's acceleration check; 1 leaves it out)

    Returns
    -------
    Force [N]. Source: Bhatt (2016) eq. (16) uses lambda; whether its Simulink
    model does is not stated (PAPER.md).
    """
    return rotating_mass_factor * mass_kg * acceleration_mps2


@equation
def coastdown_force_n(
    speed_mps: float,
    a_n: float,
    b_n_per_mps: float,
    c_n_per_mps2: float,
    wind_mps: float,
    cos_theta: float,
) -> tuple[float, float]:
    r"""Road load from coast-down coefficients: (rolling-like part, drag-like part) [N].

    .. math:: F = \left(A + B|v|\right)\cos\theta\,\mathrm{sign}(v) + C (v + v_w)|v + v_w|

    A coast-down test (SAE J2263, UN R154 annex 4) fits the decelerating force
    of the vehicle on a flat road as :math:`A + B v + C v^2`: it lumps rolling
    resistance, bearing and driveline drag (A, B) and aerodynamic drag (C). It
    replaces eqs. (1)-(4) when a vehicle gives it. The A + B v part is booked as
    rolling (on the normal force of a slope), C v^2 as drag (against the air).
    Coefficients in SI: A [N], B [N/(m/s)], C [N/(m/s)^2] (EPA publishes target
    coefficients in lbf, lbf/mph and lbf/mph^2: 1 lbf = 4.44822 N, 1 mph = 0.44704 m/s).
    """
    v_air = speed_mps + wind_mps
    rolling = (a_n + b_n_per_mps * abs(speed_mps)) * cos_theta * motion_sign(speed_mps)
    return rolling, c_n_per_mps2 * v_air * abs(v_air)


#: Specific gas constant of dry air [J/(kg K)] (ISO 2533 standard atmosphere).
R_AIR_J_PER_KGK = 287.05
#: Standard sea-level pressure [Pa] (ISO 2533).
P_STANDARD_PA = 101325.0


@equation
def air_density_kgpm3(ambient_c: float) -> float:
    r"""Density of dry air at standard pressure and the ambient temperature, ideal gas.

    .. math:: \rho = \frac{p_0}{R_{air}\,(\vartheta_a + 273.15)}

    1.293 kg/m^3 at 0 °C, 1.204 at 20 °C, 1.184 at 25 °C: cold air is denser
    and raises the drag of eq. (1) by about 0.35 %/K. p_0 = 101325 Pa and
    R_air = 287.05 J/(kg K) (ISO 2533); humidity and altitude are neglected.
    """
    return P_STANDARD_PA / (R_AIR_J_PER_KGK * (ambient_c + 273.15))


@equation
def rolling_temperature_factor(ambient_c: float, coefficient_per_k: float) -> float:
    r"""Factor on the rolling coefficient at the ambient temperature (ISO 28580 correction).

    .. math:: \frac{f_r(\vartheta_a)}{f_r(25\,°C)} = e^{K_t (25\,°C - \vartheta_a)}

    ISO 28580 (and SAE J1269) correct a tyre's measured rolling resistance to
    25 °C with :math:`F_{r,25} = F_r [1 + K_t(\vartheta - 25)]`, K_t = 0.008 /K
    for passenger-car tyres: a cold tyre rolls harder. The exponential is that
    law to first order about 25 °C (+22 % at 0 °C for 0.008, where inverting the
    linear form gives +25 %), and it stays finite and positive at any
    temperature: the inverted linear form diverges at 25 °C - 1/K_t, which is
    -25 °C for the schema's largest K_t of 0.02. The standard covers drum tests
    between 20 and 30 °C; below that either law is an extrapolation, and a K_t
    fitted to road data (the BMW i3 preset) lumps in what else a cold drive
    loses (thicker gear oil and bearing grease). ``coefficient_per_k`` = 0 gives
    exactly 1.
    """
    return math.exp(coefficient_per_k * (25.0 - ambient_c))


@equation
def rolling_coefficient_wet(f_r: float, wet_factor: float) -> float:
    r"""The rolling coefficient on a wet road [-].

    .. math:: f_{r,wet} = k_{wet}\, f_r

    The tread displaces the water film, which costs rolling work on top of the
    dry road's. ``wet_factor`` is ``tyres.rolling_wet_factor`` on a run with
    ``environment.road_wet`` and 1 on a dry road. No standard gives it; the BMW
    i3 preset's 1.42 is fitted to its two rain trips (``docs/bmw_i3.md``).
    """
    return wet_factor * f_r
