"""Battery pack as an internal-resistance (Rint) source: Bhatt (2016) eq. (13).

The pack is an ideal source ``U_B0`` behind a resistance ``R_Bi``, both constant
during a run (the paper's choice). Power ``P_B`` at the terminals fixes the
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

from evsim.physics.equation import equation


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
