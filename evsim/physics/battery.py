"""Battery pack as an internal-resistance (Rint) source: Bhatt (2016) eq. (13).

The pack is an ideal source ``U_B0`` behind a resistance ``R_Bi``, both constant
during a run (the paper's choice). Power ``P_B`` at the terminals fixes the
current by ``P_B = U_B0 I - R_Bi I^2``; the smaller root is the physical one:

.. math:: I_B = \frac{U_{B0}}{2R} - \\sqrt{\\left(\frac{U_{B0}}{2R}\right)^2 - \frac{P_B}{R}}

Discharge (``P_B > 0``) gives ``I > 0``; charge (``P_B < 0``) gives ``I < 0``
and the same formula holds. Past ``P_max = U_B0^2 / (4R)`` the root turns
imaginary: no current can deliver that power (at ``P_max`` the terminal
voltage has fallen to ``U_B0/2`` and half the cell power heats the resistor).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from evsim.errors import PhysicsLimitError

Array = NDArray[np.float64]


def max_discharge_power_w(open_circuit_voltage_v: ArrayLike, resistance_ohm: ArrayLike) -> Array:
    r"""Largest terminal power a Rint pack can deliver: :math:`U_{B0}^2/(4R)` [W]."""
    u = np.asarray(open_circuit_voltage_v, dtype=float)
    return u * u / (4.0 * np.asarray(resistance_ohm))


def battery_current_a(
    power_w: ArrayLike,
    open_circuit_voltage_v: ArrayLike,
    resistance_ohm: ArrayLike,
    over: Literal["raise", "clip"] = "raise",
) -> Array:
    r"""Pack current for a terminal power, eq. (13), discharge and charge.

    Parameters
    ----------
    power_w : terminal power P_B [W]; positive = discharge
    open_circuit_voltage_v : no-load voltage U_B0 [V]
    resistance_ohm : internal resistance R_Bi [ohm] (> 0)
    over : what to do where ``power_w > U_B0^2/(4R)``: ``"raise"`` a
        :class:`~evsim.errors.PhysicsLimitError`, or ``"clip"`` the power to
        that limit (the caller flags it).

    Returns
    -------
    Current I_B [A], positive when discharging.

    Notes
    -----
    Written as ``2P / (U + sqrt(U^2 - 4RP))``, algebraically equal to eq. (13)
    but free of the cancellation that loses digits when R is small.
    Source: Bhatt (2016) eq. (13).
    """
    p = np.asarray(power_w, dtype=float)
    u = np.asarray(open_circuit_voltage_v, dtype=float)
    r = np.asarray(resistance_ohm, dtype=float)
    disc = u * u - 4.0 * r * p
    if np.any(disc < 0.0):
        if over == "raise":
            p_max = float(np.min(max_discharge_power_w(u, r)))
            worst = float(np.max(p))
            raise PhysicsLimitError(
                f"battery power {worst:.1f} W exceeds the pack's limit U_B0^2/(4 R_Bi) = "
                f"{p_max:.1f} W: no current can deliver it"
            )
        disc = np.maximum(disc, 0.0)
        p = np.minimum(p, max_discharge_power_w(u, r))
    return 2.0 * p / (u + np.sqrt(disc))


def terminal_voltage_v(
    open_circuit_voltage_v: ArrayLike, resistance_ohm: ArrayLike, current_a: ArrayLike
) -> Array:
    r"""Terminal voltage :math:`U = U_{B0} - R_{Bi} I` [V] (rises above U_B0 when charging)."""
    return np.asarray(open_circuit_voltage_v, dtype=float) - np.asarray(resistance_ohm) * current_a


def cell_power_w(open_circuit_voltage_v: ArrayLike, current_a: ArrayLike) -> Array:
    r"""Chemical power drawn from the cells, :math:`U_{B0} I` [W] = terminal power + :math:`I^2 R`."""
    return np.asarray(open_circuit_voltage_v, dtype=float) * current_a


def resistive_loss_w(resistance_ohm: ArrayLike, current_a: ArrayLike) -> Array:
    r"""Heat in the internal resistance, :math:`R I^2` [W] (in both directions)."""
    i = np.asarray(current_a, dtype=float)
    return np.asarray(resistance_ohm) * i * i


def soc_from_charge(
    charge_drawn_c: ArrayLike, capacity_c: ArrayLike, initial_soc: ArrayLike = 1.0
) -> Array:
    r"""State of charge by coulomb counting: :math:`SOC = SOC_0 - Q/Q_N` [-] (Section II)."""
    return (
        np.asarray(initial_soc, dtype=float) - np.asarray(charge_drawn_c, dtype=float) / capacity_c
    )
