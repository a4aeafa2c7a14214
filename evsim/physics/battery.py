"""Battery pack as an internal-resistance (Rint) source: Bhatt (2016) eq. (13).

The pack is an ideal source ``U_B0`` behind a resistance ``R_Bi``: constant
during a run (the paper's choice), or tables over the state of charge and the
pack temperature (:func:`open_circuit_voltage_v`, :func:`internal_resistance_ohm`),
evaluated at each step's start. Charging is limited by :func:`charge_power_limit_w`. Power ``P_B`` at the terminals fixes the
current by ``P_B = U_B0 I - R_Bi I^2``; the smaller root is the physical one:

.. math:: I_B = \frac{U_{B0}}{2R} - \\sqrt{\\left(\frac{U_{B0}}{2R}\right)^2 - \frac{P_B}{R}}

Discharge (``P_B > 0``) gives ``I > 0``; charge (``P_B < 0``) gives ``I < 0``
and the same formula holds. Past ``P_max = U_B0^2 / (4R)`` the root turns
imaginary: no current can deliver that power (at ``P_max`` the terminal
voltage has fallen to ``U_B0/2`` and half the cell power heats the resistor).

Scalar equations in SI units (:mod:`evsim.physics.equation`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from evsim.physics.equation import equation
from evsim.physics.tables import lookup_1d, lookup_2d

Array = NDArray[np.float64]


@equation
def max_discharge_power_w(open_circuit_voltage_v: float, resistance_ohm: float) -> float:
    r"""Largest terminal power a Rint pack can deliver: :math:`U_{B0}^2/(4R)` [W]; inf for R = 0."""
    u = open_circuit_voltage_v
    return u * u / (4.0 * resistance_ohm) if resistance_ohm > 0 else math.inf


@equation
def battery_current_a(
    power_w: float, open_circuit_voltage_v: float, resistance_ohm: float
) -> float:
    r"""Pack current for a terminal power, eq. (13), discharge and charge.

    Parameters
    ----------
    power_w : terminal power P_B [W]; positive = discharge, at most
        :func:`max_discharge_power_w` (the caller clips and flags a demand beyond it;
        at the limit the root is 0 and the current is U_B0 / 2R)
    open_circuit_voltage_v : no-load voltage U_B0 [V]
    resistance_ohm : internal resistance R_Bi [ohm] (>= 0)

    Returns
    -------
    Current I_B [A], positive when discharging.

    Notes
    -----
    Written as ``2P / (U + sqrt(U^2 - 4RP))``, algebraically equal to eq. (13)
    but free of the cancellation that loses digits when R is small (and exact
    for R = 0: I = P/U). Source: Bhatt (2016) eq. (13).
    """
    u = open_circuit_voltage_v
    disc = max(u * u - 4.0 * resistance_ohm * power_w, 0.0)
    return 2.0 * power_w / (u + math.sqrt(disc))


@equation
def terminal_voltage_v(
    open_circuit_voltage_v: float, resistance_ohm: float, current_a: float
) -> float:
    r"""Terminal voltage :math:`U = U_{B0} - R_{Bi} I` [V] (rises above U_B0 when charging)."""
    return open_circuit_voltage_v - resistance_ohm * current_a


@equation
def cell_power_w(open_circuit_voltage_v: float, current_a: float) -> float:
    r"""Chemical power drawn from the cells, :math:`U_{B0} I` [W] = terminal power + :math:`I^2 R`."""
    return open_circuit_voltage_v * current_a


@equation
def resistive_loss_w(resistance_ohm: float, current_a: float) -> float:
    r"""Heat in the internal resistance, :math:`R I^2` [W] (in both directions)."""
    return resistance_ohm * current_a * current_a


@equation
def soc_from_charge(charge_drawn_c: float, capacity_c: float, initial_soc: float) -> float:
    r"""State of charge by coulomb counting: :math:`SOC = SOC_0 - Q/Q_N` [-] (Section II, eq. 14)."""
    return initial_soc - charge_drawn_c / capacity_c


@equation
def charge_power_limit_w(
    soc: float,
    soc_max: float,
    has_table: bool,
    soc_grid: Array,
    temperature_grid_c: Array,
    max_charge_power_w: Array,
    temperature_c: float,
) -> float:
    r"""Largest power the pack may take in at its terminals [W] (a magnitude, >= 0).

    .. math:: P_{ch,max} = 0\ (SOC \ge SOC_{max}),\qquad
              P_{ch,max} = P_{table}(SOC, \vartheta_B)\ \text{(bilinear, clamped), else}\ \infty

    A full pack takes no charge: at or above ``soc_max`` recuperation stops and
    the friction brakes take the braking power (flagged ``full_pack``). Below it,
    the battery management's charge limit over SOC and pack temperature (cold
    cells may not be charged fast: lithium plating) caps recuperation, when the
    vehicle has such a table.

    Parameters
    ----------
    soc : state of charge at the step's start [-]
    soc_max : upper SOC limit [-] (1 by default)
    has_table : whether the next three arguments hold a table
    soc_grid, temperature_grid_c, max_charge_power_w : the table, shape (soc, temperature) [W]
    temperature_c : pack temperature [°C]

    Source: the limit's existence and shape, M. Steinstraeter, T. Heinrich, M. Lienkamp,
    "Effect of Low Temperature on Electric Vehicle Range", WEVJ 12(3):115, 2021.
    """
    if soc >= soc_max:
        return 0.0
    if not has_table:
        return math.inf
    return max(lookup_2d(soc_grid, temperature_grid_c, max_charge_power_w, soc, temperature_c), 0.0)


@equation
def open_circuit_voltage_v(
    constant_v: float, has_table: bool, soc_grid: Array, ocv_v: Array, soc: float
) -> float:
    r"""Open-circuit voltage U_B0 [V]: constant (the paper), or a table over SOC.

    .. math:: U_{B0} = U_{OCV}(SOC)\ \text{(piecewise linear, clamped)}

    With a table the pack's energy per ampere-hour falls as it discharges (the
    BMW i3's pack rests at about 390 V full and 350 V at a third).
    """
    if not has_table:
        return constant_v
    return lookup_1d(soc_grid, ocv_v, soc)


@equation
def internal_resistance_ohm(
    constant_ohm: float,
    has_table: bool,
    soc_grid: Array,
    temperature_grid_c: Array,
    resistance: Array,
    soc: float,
    temperature_c: float,
) -> float:
    r"""Internal resistance R_Bi [ohm]: constant (the paper), or a table over SOC and temperature.

    .. math:: R_{Bi} = R(SOC, \vartheta_B)\ \text{(bilinear, clamped)}

    Cold cells conduct ions more slowly: the resistance roughly doubles from 25 °C
    to 5 °C (Arrhenius), which lowers the terminal voltage under load.
    """
    if not has_table:
        return constant_ohm
    return lookup_2d(soc_grid, temperature_grid_c, resistance, soc, temperature_c)


@equation
def charge_to_full_power_w(
    soc: float,
    soc_max: float,
    capacity_c: float,
    dt_s: float,
    open_circuit_voltage_v: float,
    resistance_ohm: float,
) -> float:
    r"""Charging power at the terminals that fills the pack to ``soc_max`` in exactly ``dt_s`` [W] (>= 0).

    .. math:: I_{max} = \frac{(SOC_{max} - SOC)\,Q_N}{\Delta t},\qquad
              P = U_{B0} I_{max} + R_{Bi} I_{max}^2

    The step's charge is capped at what the pack can still take: with this
    power at the terminals, eq. (13) gives the current :math:`-I_{max}` and the
    step ends exactly at :math:`SOC_{max}` (eq. 14). 0 for a pack already full.
    """
    if soc >= soc_max:
        return 0.0
    i_max = (soc_max - soc) * capacity_c / dt_s
    return open_circuit_voltage_v * i_max + resistance_ohm * i_max * i_max
