"""Tables of measured or fitted characteristics: piecewise-linear lookups, clamped at the edges.

A table's axes are strictly increasing. Between points the value is linear
(bilinear over two axes); outside the axes the lookup clamps to the edge and
never extrapolates (an extrapolated voltage, resistance or efficiency can turn
unphysical). Scalar equations (:mod:`evsim.physics.equation`); the motor map
(:func:`evsim.physics.motor.map_efficiency`) is the same bilinear lookup.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from evsim.physics.equation import equation

Array = NDArray[np.float64]


#: :func:`axis_position`'s mode of an axis whose cells follow from an even guess, give or take one
NEARLY_UNIFORM = 2


def axis_mode(grid: Array, uniform: bool) -> int:
    """How :func:`axis_position` finds a cell on ``grid`` (once per table, not per lookup).

    1 where ``uniform`` (evenly spaced, :func:`evsim.physics.motor.is_uniform`);
    :data:`NEARLY_UNIFORM` where every node lies within a quarter of a cell of its
    even place, so that the even guess of any point's cell is off by at most one
    (half a cell would still do; the quarter keeps a margin for the rounding);
    0 (binary search) otherwise.
    """
    if uniform:
        return 1
    g = np.asarray(grid, dtype=float)
    n = g.size
    even = (g - g[0]) * (n - 1) / (g[n - 1] - g[0])
    if n >= 2 and bool(np.all(np.abs(even - np.arange(n)) < 0.25)):
        return NEARLY_UNIFORM
    return 0


@equation
def axis_position(grid: Array, uniform: int, x: float) -> tuple[int, float, bool]:
    """Cell index, fractional position inside the cell and outside flag of ``x`` along an axis.

    ``grid`` is strictly increasing (length >= 2); ``x`` outside it is clamped
    to the edge (fraction 0 or 1) and flagged. ``uniform`` (:func:`axis_mode`)
    says how the cell is found: 1 (or True), an evenly spaced axis, by
    arithmetic; :data:`NEARLY_UNIFORM`, an axis whose every node lies within
    a quarter of a cell of its even place (a map whose speeds are rounded to 4
    decimals), from the even guess and one comparison either way, the very
    cell (and fraction) of the binary search, without its branches; 0 (False),
    any other, by binary search.
    """
    n = grid.size
    lo_edge = grid[0]
    hi_edge = grid[n - 1]
    outside = x < lo_edge or x > hi_edge
    xc = min(max(x, lo_edge), hi_edge)
    if uniform == 1:
        step = (hi_edge - lo_edge) / (n - 1)
        pos = (xc - lo_edge) / step
        idx = min(int(pos), n - 2)
        return idx, pos - idx, outside
    if uniform == NEARLY_UNIFORM:
        # (clamped below too: a NaN's guess is no index; its fraction is NaN whatever the cell)
        idx = max(min(int((xc - lo_edge) * (n - 1) / (hi_edge - lo_edge)), n - 2), 0)
        idx -= int(grid[idx] > xc)
        idx = min(idx + int(grid[idx + 1] <= xc), n - 2)
    else:
        idx = np.searchsorted(grid, xc, side="right") - 1
        idx = min(max(idx, 0), n - 2)
    lo = grid[idx]
    return idx, (xc - lo) / (grid[idx + 1] - lo), outside


@equation
def lookup_1d(grid: Array, values: Array, x: float) -> float:
    r"""Piecewise-linear :math:`y(x)` through the points ``(grid[i], values[i])``, clamped.

    .. math:: y = (1 - f)\,y_i + f\,y_{i+1},\qquad f = \frac{x - x_i}{x_{i+1} - x_i}
    """
    i, f, _ = axis_position(grid, False, x)
    return values[i] * (1 - f) + values[i + 1] * f


@equation
def lookup_2d(x_grid: Array, y_grid: Array, table: Array, x: float, y: float) -> float:
    r"""Bilinear :math:`z(x, y)` on a table of shape (len(x_grid), len(y_grid)), clamped.

    .. math:: z = (1-f_y)\left[(1-f_x) z_{00} + f_x z_{10}\right] + f_y\left[(1-f_x) z_{01} + f_x z_{11}\right]
    """
    ix, fx, _ = axis_position(x_grid, False, x)
    iy, fy, _ = axis_position(y_grid, False, y)
    return (table[ix, iy] * (1 - fx) + table[ix + 1, iy] * fx) * (1 - fy) + (
        table[ix, iy + 1] * (1 - fx) + table[ix + 1, iy + 1] * fx
    ) * fy
