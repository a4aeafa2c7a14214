"""Motor + inverter: efficiency map lookup, torque/power envelope, loss model.

The drive is characterised by its efficiency eta(T, n) from the DC input of the
inverter to the motor shaft (Bhatt 2016, Fig. 4: "ASM-inverter system").
Motoring: ``P_elec = P_mech / eta``. Recuperation with the paper's choice (the
same map): ``P_elec = P_mech * eta(|T|, n)``, both negative.

A map is a rectangular grid over speed [rpm] and torque [N m], looked up by
bilinear interpolation. Outside the grid the lookup clamps to the nearest edge
value and reports that the point was outside, so the engine can flag it; it
never extrapolates (an extrapolated efficiency can exceed 1 or fall below 0).

Scalar equations in SI units (:mod:`evsim.physics.equation`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from evsim.constants import RPM_TO_RADPS
from evsim.physics.equation import compiled, equation
from evsim.physics.tables import axis_position

Array = NDArray[np.float64]

__all__ = [
    "EFFICIENCY_FLOOR",
    "axis_position",
    "efficiency_from_loss",
    "electrical_power_w",
    "induction_drive_loss_w",
    "is_uniform",
    "map_efficiency",
    "map_efficiency_at",
    "max_torque_nm",
    "nearest_map_efficiency",
]

#: The lowest efficiency a motoring drive is priced at [-]: the vehicle reader's floor
#: (``evsim.inputs.vehicle.MIN_EFFICIENCY``), below which it refuses a constant efficiency
#: or a map inside its envelope. No machine turns less than 0.1 % of its input into work.
EFFICIENCY_FLOOR = 1e-3


def is_uniform(grid: Array) -> bool:
    """Whether an axis is evenly spaced (to 1e-12): its cells then follow from arithmetic."""
    step = (grid[-1] - grid[0]) / (grid.size - 1)
    return bool(np.allclose(np.diff(grid), step, rtol=1e-12, atol=0.0))


@equation
def map_efficiency(
    speed_grid_rpm: Array,
    torque_grid_nm: Array,
    efficiency: Array,
    speed_uniform: bool,
    torque_uniform: bool,
    speed_rpm: float,
    torque_nm: float,
) -> tuple[float, bool]:
    r"""Motor-inverter efficiency at (|n|, |T|) from a map, bilinear, clamped at the edges.

    .. math:: \eta = (1-f_y)\left[(1-f_x)\eta_{00} + f_x \eta_{10}\right]
                   + f_y \left[(1-f_x)\eta_{01} + f_x \eta_{11}\right]

    Parameters
    ----------
    speed_grid_rpm, torque_grid_nm : the map's axes (strictly increasing) [rpm], [N m]
    efficiency : table of shape (speeds, torques) [-]
    speed_uniform, torque_uniform : how each axis finds its cell
        (:func:`evsim.physics.tables.axis_mode`: 1 evenly spaced, 0 any)
    speed_rpm, torque_nm : the operating point (magnitudes are used: recuperation
        reads the map at |T|, the paper's choice)

    Returns
    -------
    (efficiency [-], whether the point lay outside the grid on either axis)
    """
    ix, fx, ox = axis_position(speed_grid_rpm, speed_uniform, abs(speed_rpm))
    iy, fy, oy = axis_position(torque_grid_nm, torque_uniform, abs(torque_nm))
    eta = (efficiency[ix, iy] * (1 - fx) + efficiency[ix + 1, iy] * fx) * (1 - fy) + (
        efficiency[ix, iy + 1] * (1 - fx) + efficiency[ix + 1, iy + 1] * fx
    ) * fy
    return eta, ox or oy


@compiled(
    "Tuple((float64[::1], boolean[::1]))(float64[::1], float64[::1], float64[:, ::1], "
    "int64, int64, float64[::1], float64[::1])"
)
def map_efficiency_at(
    speed_grid_rpm: Array,
    torque_grid_nm: Array,
    efficiency: Array,
    speed_mode: int,
    torque_mode: int,
    speed_rpm: Array,
    torque_nm: Array,
) -> tuple[Array, NDArray[np.bool_]]:
    """:func:`map_efficiency` at each point ``(speed_rpm[k], torque_nm[k])``, in one compiled loop.

    For Python's arrays (:meth:`evsim.model.components.EfficiencyMap.lookup`:
    the vehicle reader's check of a map, the performance figures, the
    recording's map view), where one call per point costs tens of microseconds.
    The axis modes are :func:`map_efficiency`'s (1 evenly spaced, 0 any).
    """
    n = speed_rpm.size
    eta = np.empty(n)
    outside = np.empty(n, dtype=np.bool_)
    for k in range(n):
        eta[k], outside[k] = map_efficiency(
            speed_grid_rpm,
            torque_grid_nm,
            efficiency,
            speed_mode,
            torque_mode,
            speed_rpm[k],
            torque_nm[k],
        )
    return eta, outside


@equation
def electrical_power_w(mech_power_w: float, efficiency: float) -> float:
    r"""Inverter DC power for a shaft power, in both directions.

    .. math:: P_{el} = P_m/\eta\ (P_m \ge 0),\qquad P_{el} = P_m \eta\ (P_m < 0)

    Motoring needs ``eta > 0``: the readers refuse a constant or a map inside
    its envelope below :data:`EFFICIENCY_FLOOR`, and the kernel reads a map's 0
    at a motoring point at the nearest point with data
    (:func:`nearest_map_efficiency`). Should an efficiency of 0 reach this
    equation anyway (a loss model whose loss overflows), the power is priced at
    the floor, ``P_m / EFFICIENCY_FLOOR``, the dearest a machine can be; never
    as a lossless drive. No shaft power costs nothing whatever the efficiency;
    recuperation at eta = 0 returns nothing.
    Source: Bhatt (2016) eq. (12) (motoring) and Section III (recuperation).
    """
    if mech_power_w >= 0.0:
        return mech_power_w / (efficiency if efficiency > 0 else EFFICIENCY_FLOOR)
    return mech_power_w * efficiency


@equation
def nearest_map_efficiency(
    speed_grid_rpm: Array,
    torque_grid_nm: Array,
    efficiency: Array,
    speed_uniform: bool,
    torque_uniform: bool,
    speed_rpm: float,
    torque_nm: float,
    torque_max_nm: float,
    power_max_w: float,
    speed_max_rpm: float,
) -> float:
    r"""Motoring efficiency where the map reads 0 [-]: the map's value at the nearest point it describes.

    A map's 0 at a motoring point is no efficiency data, not a lossless drive:
    maps fill the region beyond the torque envelope, which no motor reaches,
    with 0, and under ``trace_miss = "ignore"`` the backward model prices
    demand beyond the envelope anyway. The operating point is clamped to the
    envelope, where the vehicle reader holds the map to an efficiency of at
    least :data:`EFFICIENCY_FLOOR`:

    .. math:: n_c = \min(|n|, n_{max}),\qquad T_c = \min(|T|, T_{max}(n_c))

    and the map read there (:func:`map_efficiency`). The kernel flags the step
    ``outside_map``. Where the map reads 0 even there (a 0 between the points
    the reader samples), :data:`EFFICIENCY_FLOOR` is returned.

    Parameters
    ----------
    speed_grid_rpm, torque_grid_nm, efficiency, speed_uniform, torque_uniform :
        the map, as :func:`map_efficiency`
    speed_rpm, torque_nm : the operating point [rpm], [N m] (magnitudes are used)
    torque_max_nm, power_max_w, speed_max_rpm : the envelope, as :func:`max_torque_nm`
    """
    n_c = min(abs(speed_rpm), speed_max_rpm)
    t_c = min(abs(torque_nm), max_torque_nm(n_c, torque_max_nm, power_max_w, speed_max_rpm))
    eta, _ = map_efficiency(
        speed_grid_rpm, torque_grid_nm, efficiency, speed_uniform, torque_uniform, n_c, t_c
    )
    return eta if eta > 0.0 else EFFICIENCY_FLOOR


@equation
def max_torque_nm(
    speed_rpm: float, torque_max_nm: float, power_max_w: float, speed_max_rpm: float
) -> float:
    r"""Torque envelope of a drive with a constant-torque and a constant-power region.

    .. math::
        T_{max}(n) = \min\left(T_0, \frac{P_{max}}{\omega}\right)\ (|n| \le n_{max}),
        \qquad 0\ (|n| > n_{max})

    Parameters
    ----------
    speed_rpm : motor speed [rpm] (magnitude used)
    torque_max_nm : T_0, torque of the constant-torque region [N m]
    power_max_w : P_max of the constant-power region [W]
    speed_max_rpm : n_max, highest allowed speed [rpm]

    Returns
    -------
    Largest shaft torque available [N m]. The base speed is
    :math:`n_b = 30 P_{max} / (\pi T_0)`.
    """
    n_abs = abs(speed_rpm)
    om_abs = n_abs * RPM_TO_RADPS
    t_env = min(torque_max_nm, power_max_w / om_abs if om_abs > 0 else math.inf)
    if not n_abs <= speed_max_rpm:
        t_env = 0.0
    return t_env


@equation
def induction_drive_loss_w(
    torque_nm: float,
    speed_rpm: float,
    copper_w_per_nm2: float,
    iron_w_per_radps: float,
    windage_w_per_radps3: float,
    constant_w: float,
    base_speed_rpm: float,
) -> float:
    r"""Loss power of an induction motor + inverter, a physical loss model.

    .. math::
        P_{loss} = k_{cu} \left(T \max(1, \omega/\omega_b)\right)^2
                 + k_{fe}\, \omega + k_w\, \omega^3 + P_0

    * copper (stator + rotor I^2 R, with inverter conduction, which also
      scales with current squared): current is proportional to torque in the
      constant-flux region; above base speed the flux falls as
      ``omega_b/omega`` so the current for a given torque grows as
      ``omega/omega_b``;
    * iron (hysteresis, proportional to frequency at constant flux; eddy
      currents folded in) and bearing friction: ``k_fe * omega``;
    * windage and ventilation: ``k_w * omega^3``;
    * a constant ``P_0``: inverter gate drive, control electronics, magnetising
      current at no load.

    Parameters
    ----------
    torque_nm : shaft torque T [N m] (magnitude used)
    speed_rpm : shaft speed n [rpm] (magnitude used)
    copper_w_per_nm2 : k_cu [W/(N m)^2]
    iron_w_per_radps : k_fe [W/(rad/s)]
    windage_w_per_radps3 : k_w [W/(rad/s)^3]
    constant_w : P_0 [W]
    base_speed_rpm : n_b, start of field weakening [rpm]

    Returns
    -------
    Loss [W] (>= 0).

    Source: the loss structure of J. Larminie and J. Lowry, *Electric Vehicle
    Technology Explained*, 2nd ed., Wiley 2012, section 7.4 (eq. 7.13), with
    field weakening added for the induction machine.
    """
    t_abs = abs(torque_nm)
    om = abs(speed_rpm) * RPM_TO_RADPS
    weakening = max(1.0, om / (base_speed_rpm * RPM_TO_RADPS))
    return (
        copper_w_per_nm2 * (t_abs * weakening) ** 2
        + iron_w_per_radps * om
        + windage_w_per_radps3 * om**3.0
        + constant_w
    )


@equation
def efficiency_from_loss(torque_nm: float, speed_rpm: float, loss_w: float) -> float:
    r"""Motoring efficiency :math:`\eta = P_m / (P_m + P_{loss})`, with :math:`P_m = |T\omega|` [-].

    0 where no power flows at all (no torque and no loss).
    """
    pm = abs(torque_nm) * abs(speed_rpm) * RPM_TO_RADPS
    total = pm + loss_w
    return pm / total if total > 0 else 0.0
