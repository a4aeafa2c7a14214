"""The equations of a pack whose state matters, HVAC and real road load, against hand calculations.

Tables (``lookup_1d``, ``lookup_2d``, ``axis_position``), the battery's OCV,
resistance and charge limit, the HVAC model, coast-down road load, air density
from the temperature and the ISO 28580 rolling-resistance factor (issue 13).

Tolerances:

* ``HAND`` 1e-12 relative: an equation against the same formula typed out here,
  or a table against the linear (bilinear) function it samples (interpolation
  reproduces such a function exactly up to rounding, a few ulps);
* exact equality where the equation only selects a value (a clamped edge, a
  constant without a table, a zero band, a cap);
* ``LITERATURE`` 5e-5 absolute for air densities quoted to four decimals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evsim.physics import battery as bat
from evsim.physics import hvac, tables
from evsim.physics import road_load as rl

HAND = 1e-12
LITERATURE = 5e-5


def linear(x: float) -> float:
    """The line the 1-D table samples."""
    return 5.0 + 2.0 * x


def bilinear(x: float, y: float) -> float:
    """A bilinear function (with its xy term): bilinear interpolation reproduces it exactly."""
    return 3.0 + 2.0 * x - 1.5 * y + 0.25 * x * y


X = np.array([0.0, 0.5, 2.0, 3.5])  # non-uniform
Y = np.array([-10.0, 0.0, 25.0])
Z = np.array([[bilinear(x, y) for y in Y] for x in X])


# --------------------------------------------------------------------------- tables


@pytest.mark.parametrize("x", [0.0, 0.1, 0.5, 1.234, 2.0, 3.0, 3.5])
def test_lookup_1d_is_exact_on_linear_data(x):
    assert tables.lookup_1d(X, linear(X), x) == pytest.approx(linear(x), rel=HAND)


@pytest.mark.parametrize(("x", "edge"), [(-1.0, 0.0), (-1e9, 0.0), (3.5000001, 3.5), (50.0, 3.5)])
def test_lookup_1d_clamps_outside_the_axis(x, edge):
    # the edge value, not the line's extrapolation
    assert tables.lookup_1d(X, linear(X), x) == linear(edge)


def test_lookup_1d_between_knots_of_a_nonlinear_table():
    # y = (0, 10, 40) at x = (0, 1, 3): at 2, halfway between 10 and 40
    g, y = np.array([0.0, 1.0, 3.0]), np.array([0.0, 10.0, 40.0])
    assert tables.lookup_1d(g, y, 2.0) == pytest.approx(25.0, rel=HAND)
    assert tables.lookup_1d(g, y, 0.25) == pytest.approx(2.5, rel=HAND)
    assert tables.lookup_1d(g, y, 1.0) == 10.0  # a knot gives its own value


@pytest.mark.parametrize("x", [0.0, 0.3, 2.0, 3.5])
@pytest.mark.parametrize("y", [-10.0, -3.7, 0.0, 12.5, 25.0])
def test_lookup_2d_is_exact_on_bilinear_data(x, y):
    assert tables.lookup_2d(X, Y, Z, x, y) == pytest.approx(bilinear(x, y), rel=HAND)


@pytest.mark.parametrize(
    ("x", "y", "xc", "yc"),
    [
        (-1.0, 5.0, 0.0, 5.0),  # below x: the x edge, y interpolated
        (9.0, 5.0, 3.5, 5.0),
        (1.0, -40.0, 1.0, -10.0),
        (1.0, 99.0, 1.0, 25.0),
        (-1.0, -40.0, 0.0, -10.0),  # a corner
        (9.0, 99.0, 3.5, 25.0),
    ],
)
def test_lookup_2d_clamps_each_axis_to_its_edge(x, y, xc, yc):
    assert tables.lookup_2d(X, Y, Z, x, y) == pytest.approx(bilinear(xc, yc), rel=HAND)


def test_axis_position_cells_fractions_and_outside_flag():
    # non-uniform axis: binary search
    assert tables.axis_position(X, False, 1.25) == (1, pytest.approx(0.5, rel=HAND), False)
    assert tables.axis_position(X, False, 0.5) == (1, 0.0, False)  # a knot starts its cell
    assert tables.axis_position(X, False, 3.5) == (2, 1.0, False)  # the last edge: last cell
    assert tables.axis_position(X, False, -2.0) == (0, 0.0, True)
    assert tables.axis_position(X, False, 4.0) == (2, 1.0, True)
    # a uniform axis finds the same cells by arithmetic
    u = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    for x in (0.0, 0.25, 1.0, 2.75, 3.999, 4.0, -1.0, 7.0):
        i_u, f_u, o_u = tables.axis_position(u, True, x)
        i_b, f_b, o_b = tables.axis_position(u, False, x)
        assert (i_u, o_u) == (i_b, o_b)
        assert f_u == pytest.approx(f_b, rel=HAND, abs=HAND)
    assert tables.axis_position(u, True, 2.75) == (2, pytest.approx(0.75, rel=HAND), False)


# --------------------------------------------------------------------------- battery

SOC = np.array([0.0, 0.2, 0.6, 1.0])
OCV = np.array([46.0, 50.0, 53.0, 55.0])
T_GRID = np.array([0.0, 40.0])
R_TAB = np.array([[0.020, 0.010], [0.016, 0.008], [0.012, 0.006], [0.010, 0.005]])  # ohm
CH_TAB = np.array([[5000.0, 9000.0], [4000.0, 8000.0], [2000.0, 6000.0], [-100.0, 1000.0]])  # W


def test_open_circuit_voltage_constant_without_a_table():
    for soc in (1.0, 0.5, 0.0, -0.1):
        assert bat.open_circuit_voltage_v(53.6, False, SOC, OCV, soc) == 53.6


@pytest.mark.parametrize(
    ("soc", "u"),
    [
        (1.0, 55.0),
        (0.6, 53.0),
        (0.4, 51.5),  # halfway from 50 V (0.2) to 53 V (0.6)
        (0.1, 48.0),
        (0.8, 54.0),
        (1.05, 55.0),  # clamped above
        (-0.2, 46.0),  # clamped below
    ],
)
def test_open_circuit_voltage_from_the_table(soc, u):
    assert bat.open_circuit_voltage_v(53.6, True, SOC, OCV, soc) == pytest.approx(u, rel=HAND)


def test_internal_resistance_constant_without_a_table():
    assert bat.internal_resistance_ohm(0.008, False, SOC, T_GRID, R_TAB, 0.3, -20.0) == 0.008


def test_internal_resistance_bilinear_over_soc_and_temperature():
    # soc 0.4 (halfway 0.2 -> 0.6), T 10 °C (a quarter 0 -> 40 °C):
    # at 0 °C 0.014, at 40 °C 0.007; a quarter of the way: 0.014 - 0.25 * 0.007 = 0.01225
    r = bat.internal_resistance_ohm(0.008, True, SOC, T_GRID, R_TAB, 0.4, 10.0)
    assert r == pytest.approx(0.01225, rel=HAND)
    # clamped: colder than the table is its 0 °C column, not an extrapolation
    assert bat.internal_resistance_ohm(0.008, True, SOC, T_GRID, R_TAB, 0.2, -30.0) == 0.016


def test_charge_limit_is_zero_at_and_above_soc_max():
    for soc in (0.95, 0.96, 1.0, 1.2):
        assert bat.charge_power_limit_w(soc, 0.95, False, SOC, T_GRID, CH_TAB, 25.0) == 0.0
        assert bat.charge_power_limit_w(soc, 0.95, True, SOC, T_GRID, CH_TAB, 25.0) == 0.0


def test_charge_limit_is_unlimited_below_soc_max_without_a_table():
    assert bat.charge_power_limit_w(0.9499, 0.95, False, SOC, T_GRID, CH_TAB, 25.0) == math.inf
    assert bat.charge_power_limit_w(0.0, 1.0, False, SOC, T_GRID, CH_TAB, -20.0) == math.inf


def test_charge_limit_bilinear_from_the_table_and_never_negative():
    # soc 0.4, T 30 °C: at 0 °C 3000 W, at 40 °C 7000 W; 3/4 of the way: 6000 W
    lim = bat.charge_power_limit_w(0.4, 1.0, True, SOC, T_GRID, CH_TAB, 30.0)
    assert lim == pytest.approx(6000.0, rel=HAND)
    # soc 0.8 (halfway 0.6 -> 1.0), T 0 °C: (2000 + (-100)) / 2 = 950 W
    lim = bat.charge_power_limit_w(0.8, 1.0, True, SOC, T_GRID, CH_TAB, 0.0)
    assert lim == pytest.approx(950.0, rel=HAND)
    # a table value below zero takes no charge rather than a negative limit
    # (soc 0.99 at 0 °C: 2000 + 0.975 * (-2100) = -47.5 W -> 0)
    assert bat.charge_power_limit_w(0.99, 1.0, True, SOC, T_GRID, CH_TAB, 0.0) == 0.0


# --------------------------------------------------------------------------- HVAC

# heating below 18 °C at 200 W/K up to 5 kW; cooling above 24 °C at 100 W/K up to 2 kW
HV = (18.0, 200.0, 5000.0, 24.0, 100.0, 2000.0)


@pytest.mark.parametrize(
    ("ambient", "power"),
    [
        (10.0, 8 * 200.0),  # heating side
        (17.5, 0.5 * 200.0),
        (-7.0, 5000.0),  # 25 K * 200 = 5000: exactly at the cap
        (-40.0, 5000.0),  # 58 K * 200 = 11.6 kW, capped
        (30.0, 6 * 100.0),  # cooling side
        (44.0, 2000.0),  # 20 K * 100: at the cap
        (60.0, 2000.0),  # capped
        (18.0, 0.0),  # the band's edges and inside: no load
        (21.0, 0.0),
        (24.0, 0.0),
    ],
)
def test_hvac_power_on_both_sides_with_caps_and_a_zero_band(ambient, power):
    assert hvac.hvac_power_w(ambient, *HV) == pytest.approx(power, rel=HAND)


def test_hvac_power_overlapping_bands_add_both_sides():
    # heating below 20 °C and cooling above 15 °C: at 17 °C both run (3 K * 150 + 2 K * 40)
    assert hvac.hvac_power_w(17.0, 20.0, 150.0, 7000.0, 15.0, 40.0, 2200.0) == pytest.approx(
        3 * 150.0 + 2 * 40.0, rel=HAND
    )


def test_cold_base_load_linear_below_the_threshold_and_zero_above():
    assert hvac.cold_base_load_w(5.0, 19.75, 7.0) == pytest.approx(14.75 * 7.0, rel=HAND)
    assert hvac.cold_base_load_w(19.75, 19.75, 7.0) == 0.0
    assert hvac.cold_base_load_w(30.0, 19.75, 7.0) == 0.0
    assert hvac.cold_base_load_w(-20.0, 19.75, 0.0) == 0.0


# --------------------------------------------------------------------------- road load

A, B, C = 150.0, 2.0, 0.4  # N, N/(m/s), N/(m/s)^2


def test_coastdown_splits_rolling_and_drag():
    cos_t, _ = rl.slope_angle(5.0)
    roll, drag = rl.coastdown_force_n(20.0, A, B, C, 0.0, cos_t)
    assert roll == pytest.approx((150.0 + 2.0 * 20.0) * cos_t, rel=HAND)  # 190 N cos(theta)
    assert drag == pytest.approx(0.4 * 20.0**2, rel=HAND)  # 160 N
    assert cos_t == pytest.approx(1.0 / math.sqrt(1.0 + 0.05**2), rel=HAND)


def test_coastdown_signs_oppose_motion_and_vanish_at_rest():
    roll, drag = rl.coastdown_force_n(-20.0, A, B, C, 0.0, 1.0)
    assert roll == pytest.approx(-190.0, rel=HAND)
    assert drag == pytest.approx(-160.0, rel=HAND)
    assert rl.coastdown_force_n(0.0, A, B, C, 0.0, 1.0) == (0.0, 0.0)


def test_coastdown_wind_acts_on_the_drag_only():
    roll, drag = rl.coastdown_force_n(20.0, A, B, C, 5.0, 1.0)
    assert roll == pytest.approx(190.0, rel=HAND)
    assert drag == pytest.approx(0.4 * 25.0**2, rel=HAND)  # 250 N at 25 m/s air speed
    # a tail wind faster than the car pushes it
    _, drag = rl.coastdown_force_n(5.0, A, B, C, -10.0, 1.0)
    assert drag == pytest.approx(-0.4 * 25.0, rel=HAND)


@pytest.mark.parametrize("celsius", [-20.0, 0.0, 20.0, 25.0, 40.0])
def test_air_density_is_the_ideal_gas_at_standard_pressure(celsius):
    assert rl.air_density_kgpm3(celsius) == pytest.approx(
        101325.0 / (287.05 * (celsius + 273.15)), rel=HAND
    )


@pytest.mark.parametrize(("celsius", "rho"), [(0.0, 1.2923), (20.0, 1.2041), (25.0, 1.1839)])
def test_air_density_matches_the_tabulated_values(celsius, rho):
    assert rl.air_density_kgpm3(celsius) == pytest.approx(rho, abs=LITERATURE)


def test_rolling_temperature_factor():
    assert rl.rolling_temperature_factor(25.0, 0.008) == 1.0
    # e^{K_t (25 - T)}: e^0.2 = 1.2214 at 0 °C (the inverted linear ISO form: 1.25)
    assert rl.rolling_temperature_factor(0.0, 0.008) == pytest.approx(1.2214027581601699, rel=HAND)
    assert rl.rolling_temperature_factor(35.0, 0.008) == pytest.approx(0.9231163463866358, rel=HAND)
    # to first order it is ISO 28580's correction: near 25 °C the two agree to K_t^2 dT^2 / 2
    assert rl.rolling_temperature_factor(24.0, 0.008) == pytest.approx(1.0 + 0.008, abs=4e-5)
    # finite and positive where the inverted linear form diverges (25 - 1/0.02 = -25 °C) and beyond
    assert rl.rolling_temperature_factor(-25.0, 0.02) == pytest.approx(math.e, rel=HAND)
    assert rl.rolling_temperature_factor(-40.0, 0.02) == pytest.approx(math.exp(1.3), rel=HAND)
    # no coefficient: the rolling coefficient is left as it is at any temperature
    for celsius in (-30.0, 0.0, 50.0):
        assert rl.rolling_temperature_factor(celsius, 0.0) == 1.0


def test_a_nearly_uniform_axis_finds_the_cells_of_the_search():
    # a map's speeds rounded to 4 decimals: not evenly spaced to 1e-12, each node within a
    # hair of its even place; the even guess and one comparison find the search's cell
    g = np.round(np.linspace(0.0, 11400.0, 81), 4)
    assert tables.axis_mode(g, False) == tables.NEARLY_UNIFORM
    assert tables.axis_mode(g, True) == 1
    assert tables.axis_mode(np.array([0.0, 1.0, 5.0, 6.0]), False) == 0
    xs = np.concatenate([g, np.nextafter(g, np.inf), np.nextafter(g, -np.inf)])
    xs = np.concatenate([xs, np.linspace(-100.0, 11500.0, 997)])
    for x in xs:
        assert tables.axis_position(g, tables.NEARLY_UNIFORM, x) == tables.axis_position(g, 0, x)
