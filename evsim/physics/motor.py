"""Motor + inverter: efficiency map lookup, torque/power envelope, loss model.

The drive is characterised by its efficiency eta(T, n) from the DC input of the
inverter to the motor shaft (Bhatt 2016, Fig. 4: "ASM-inverter system").
Motoring: ``P_elec = P_mech / eta``. Recuperation with the paper's choice (the
same map): ``P_elec = P_mech * eta(|T|, n)``, both negative.

A map is a rectangular grid over speed [rpm] and torque [N m], looked up by
bilinear interpolation. Outside the grid the lookup clamps to the nearest edge
value and reports which points were outside, so the engine can flag them; it
never extrapolates (an extrapolated efficiency can exceed 1 or fall below 0).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from evsim.constants import RPM_TO_RADPS

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def is_uniform(grid: Array) -> bool:
    """Whether an axis is evenly spaced (to 1e-12): its cells then follow from arithmetic."""
    step = (grid[-1] - grid[0]) / (grid.size - 1)
    return bool(np.allclose(np.diff(grid), step, rtol=1e-12, atol=0.0))


def _axis_position(
    grid: Array, x: Array, uniform: bool | None = None
) -> tuple[NDArray[np.intp], Array, BoolArray]:
    """Cell index, fractional position inside the cell and outside-mask along one axis."""
    n = grid.size
    lo_edge, hi_edge = grid[0], grid[-1]
    outside = (x < lo_edge) | (x > hi_edge)
    xc = np.clip(x, lo_edge, hi_edge)
    step = (hi_edge - lo_edge) / (n - 1)
    if is_uniform(grid) if uniform is None else uniform:
        # uniform axis: the cell follows from arithmetic (no search)
        pos = (xc - lo_edge) / step
        idx = np.minimum(pos.astype(np.intp), n - 2)
        return idx, pos - idx, outside
    idx = np.searchsorted(grid, xc, side="right") - 1
    idx = np.clip(idx, 0, n - 2)
    lo = grid[idx]
    frac = (xc - lo) / (grid[idx + 1] - lo)
    return idx, frac, outside


def bilinear(
    x_grid: Array,
    y_grid: Array,
    values: Array,
    x: ArrayLike,
    y: ArrayLike,
    uniform: tuple[bool, bool] | None = None,
) -> tuple[Array, BoolArray]:
    r"""Bilinear interpolation on a rectangular grid, clamped at the edges.

    Parameters
    ----------
    x_grid : strictly increasing axis of length nx (>= 2)
    y_grid : strictly increasing axis of length ny (>= 2)
    values : table of shape (nx, ny)
    x, y : query points, broadcast together (any shape)
    uniform : whether each axis is evenly spaced (:func:`is_uniform`), if known

    Returns
    -------
    (interpolated values, mask of points outside the grid on either axis)
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    xa, ya = np.broadcast_arrays(xa, ya)
    ux, uy = (None, None) if uniform is None else uniform
    ix, fx, ox = _axis_position(x_grid, xa, ux)
    iy, fy, oy = _axis_position(y_grid, ya, uy)
    v00 = values[ix, iy]
    v10 = values[ix + 1, iy]
    v01 = values[ix, iy + 1]
    v11 = values[ix + 1, iy + 1]
    out = (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy
    return out, ox | oy


def map_efficiency(
    speed_grid_rpm: Array,
    torque_grid_nm: Array,
    efficiency: Array,
    speed_rpm: ArrayLike,
    torque_nm: ArrayLike,
    uniform: tuple[bool, bool] | None = None,
) -> tuple[Array, BoolArray]:
    """Motor-inverter efficiency at (|T|, |n|) from a map; see :func:`bilinear`.

    The map covers the motoring quadrant; recuperation reads it at |T| (the
    paper's choice: the same map in both directions).

    Returns (efficiency [-], outside-grid mask).
    """
    return bilinear(
        speed_grid_rpm,
        torque_grid_nm,
        efficiency,
        np.abs(speed_rpm),
        np.abs(torque_nm),
        uniform,
    )


def electrical_power_w(mech_power_w: ArrayLike, efficiency: ArrayLike) -> Array:
    r"""Inverter DC power for a shaft power, in both directions.

    .. math:: P_{el} = P_m/\eta\ (P_m \ge 0),\qquad P_{el} = P_m \eta\ (P_m < 0)

    Source: Bhatt (2016) eq. (12) (motoring) and Section III (recuperation).
    """
    p = np.asarray(mech_power_w, dtype=float)
    eta = np.asarray(efficiency, dtype=float)
    return np.where(p >= 0.0, p / np.where(eta > 0, eta, 1.0), p * eta)


def max_torque_nm(
    speed_rpm: ArrayLike, torque_max_nm: ArrayLike, power_max_w: ArrayLike, speed_max_rpm: ArrayLike
) -> Array:
    r"""Torque envelope of a drive with a constant-torque and a constant-power region.

    .. math::
        T_{max}(n) = \min\left(T_0, \frac{P_{max}}{\omega}\right)\ (n \le n_{max}),
        \qquad 0\ (n > n_{max})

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
    n = np.abs(np.asarray(speed_rpm, dtype=float))
    omega = n * RPM_TO_RADPS
    with np.errstate(divide="ignore"):
        t_power = np.where(
            omega > 0, np.asarray(power_max_w) / np.where(omega > 0, omega, 1.0), np.inf
        )
    t = np.minimum(torque_max_nm, t_power)
    return np.where(n <= speed_max_rpm, t, 0.0)


def induction_drive_loss_w(
    torque_nm: ArrayLike,
    speed_rpm: ArrayLike,
    *,
    copper_w_per_nm2: float,
    iron_w_per_radps: float,
    windage_w_per_radps3: float,
    constant_w: float,
    base_speed_rpm: float,
) -> Array:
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
    t = np.abs(np.asarray(torque_nm, dtype=float))
    omega = np.abs(np.asarray(speed_rpm, dtype=float)) * RPM_TO_RADPS
    omega_b = base_speed_rpm * RPM_TO_RADPS
    weakening = np.maximum(1.0, omega / omega_b)
    return (
        copper_w_per_nm2 * (t * weakening) ** 2
        + iron_w_per_radps * omega
        + windage_w_per_radps3 * omega**3
        + constant_w
    )


def efficiency_from_loss(torque_nm: ArrayLike, speed_rpm: ArrayLike, loss_w: ArrayLike) -> Array:
    r"""Motoring efficiency :math:`\eta = P_m / (P_m + P_{loss})`, with :math:`P_m = T\omega` [-]."""
    p = np.abs(np.asarray(torque_nm, dtype=float)) * np.abs(np.asarray(speed_rpm)) * RPM_TO_RADPS
    total = p + np.asarray(loss_w)
    return np.where(total > 0, p / np.where(total > 0, total, 1.0), 0.0)
