"""Cabin heating and air conditioning: electric power from the ambient temperature.

For runs without a measured heater and compressor power, the HVAC draw is
modelled as proportional to the distance of the ambient temperature from a
comfort band, each side capped by its unit's maximum:

.. math::
    P_{HVAC} = \\min\\left(P_{h,max},\\ k_h \\max(0, \vartheta_h - \vartheta_a)\right)
             + \\min\\left(P_{c,max},\\ k_c \\max(0, \vartheta_a - \vartheta_c)\right)

A steady-state cabin heat balance: the losses through the body and the fresh
air grow with the temperature difference, and a heater (resistive, COP 1) or
a compressor supplies them.

The comfort loads that no heater or compressor signal logs -- seat, steering
wheel, mirror and rear-window heating, the blower, and the lights of a dark
winter day -- grow in the cold too. They are an addition to the base auxiliary
load, linear below a threshold, and apply whether the HVAC power is measured
or modelled:

.. math::
    P_{aux,cold} = k_{cold} \\max(0, \\vartheta_{cold} - \\vartheta_a)

The coefficients of the bundled BMW i3 are fitted to its measured trips
(``docs/bmw_i3.md``). Scalar equations (:mod:`evsim.physics.equation`).
"""

from __future__ import annotations

from evsim.physics.equation import equation


@equation
def hvac_power_w(
    ambient_c: float,
    heating_threshold_c: float,
    heating_w_per_k: float,
    heating_max_w: float,
    cooling_threshold_c: float,
    cooling_w_per_k: float,
    cooling_max_w: float,
) -> float:
    """HVAC electric power [W] at the ambient temperature ``ambient_c`` [°C] (equation above).

    Parameters: heating below ``heating_threshold_c`` [°C] at ``heating_w_per_k``
    [W/K] up to ``heating_max_w`` [W]; cooling above ``cooling_threshold_c`` [°C]
    at ``cooling_w_per_k`` [W/K] up to ``cooling_max_w`` [W].
    """
    heat = min(heating_max_w, heating_w_per_k * max(0.0, heating_threshold_c - ambient_c))
    cool = min(cooling_max_w, cooling_w_per_k * max(0.0, ambient_c - cooling_threshold_c))
    return heat + cool


@equation
def cold_base_load_w(ambient_c: float, threshold_c: float, w_per_k: float) -> float:
    """Base auxiliary load added in the cold [W] at the ambient ``ambient_c`` [°C] (equation above).

    ``w_per_k`` [W/K] for each kelvin below ``threshold_c`` [°C]; 0 at or above it.
    """
    return w_per_k * max(0.0, threshold_c - ambient_c)
