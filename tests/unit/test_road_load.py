"""Road-load forces, eqs. (1)-(4), grade and inertia, against hand calculations and PAPER.md.

Tolerances used here:

* ``HAND`` 1e-12 relative: the function against the same formula typed out
  (only floating-point rounding differs).
* ``EXACT`` 0.1 %: against PAPER.md's "exact" column, which is rounded to 4-5
  significant figures.
* ``PAPER`` 0.5 %: against the paper's printed values, which it rounds as it goes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evsim.constants import ROLLING_REFERENCE_SPEED_MPS
from evsim.physics import road_load as rl
from evsim.physics.equation import elementwise

HAND = 1e-12
EXACT = 1e-3
PAPER = 5e-3

# Table I of the paper (PAPER.md), typed in here, not read from evsim.
M_KG, G, RHO, A_M2, CW = 1000.0, 9.81, 1.2, 2.36, 0.3
F_R0, F_R1, F_R4, K_B, LAMBDA = 0.9e-2, 0.15e-2, 0.12e-2, 0.005, 1.1
V50 = 50.0 / 3.6  # the paper's 13.89 m/s


def hand_drag(v: np.ndarray | float) -> np.ndarray:
    return 0.5 * RHO * A_M2 * np.asarray(v) ** 2 * CW


def hand_fr(v: np.ndarray | float) -> np.ndarray:
    x = np.abs(np.asarray(v)) / 27.777777777777778
    return F_R0 + F_R1 * x + F_R4 * x**4


# --------------------------------------------------------------------------- eq. (1)


def test_aero_drag_at_50_kmh_matches_exact_column_and_shows_the_paper_slip():
    f_l = float(rl.aero_drag_n(V50, RHO, A_M2, CW, 0.0))
    assert f_l == pytest.approx(float(hand_drag(V50)), rel=HAND)
    assert f_l == pytest.approx(81.94, rel=EXACT)
    # the paper prints 81.6 N, an arithmetic slip (PAPER.md): evsim must NOT agree to 0.3 %
    assert abs(f_l / 81.6 - 1.0) > 3e-3


def test_aero_drag_array_sign_and_wind():
    v = np.array([0.0, 5.0, V50, 22.5, -10.0])
    f = elementwise(rl.aero_drag_n, v, RHO, A_M2, CW, 0.0)
    assert f.shape == v.shape
    np.testing.assert_allclose(f, np.sign(v) * hand_drag(v), rtol=HAND)
    assert f[-1] < 0  # opposes reverse motion
    # 5 m/s head wind at 10 m/s ground speed = drag of 15 m/s air speed
    assert float(rl.aero_drag_n(10.0, RHO, A_M2, CW, 5.0)) == pytest.approx(
        float(hand_drag(15.0)), rel=HAND
    )


def test_aero_drag_broadcasts_over_variants():
    v = np.array([5.0, 10.0, 20.0])
    cw = np.array([[0.3], [0.26]])  # two variants x three speeds
    f = elementwise(rl.aero_drag_n, v, RHO, A_M2, cw, 0.0)
    assert f.shape == (2, 3)
    np.testing.assert_allclose(f[1] / f[0], 0.26 / 0.3, rtol=HAND)


# --------------------------------------------------------------------------- eq. (3), (2)


def test_reference_speed_is_100_kmh():
    assert math.isclose(ROLLING_REFERENCE_SPEED_MPS, 100.0 / 3.6, rel_tol=1e-15)


def test_rolling_coefficient_at_50_kmh():
    f_r = float(rl.rolling_coefficient(V50, F_R0, F_R1, F_R4))
    # v/v_ref = 1/2 exactly: 0.009 + 0.0015/2 + 0.0012/16 = 0.009825
    assert f_r == pytest.approx(0.009825, rel=HAND)
    assert f_r == pytest.approx(0.0098, rel=PAPER)  # paper rounds to 0.0098


def test_rolling_coefficient_array_uses_speed_magnitude():
    v = np.array([0.0, 10.0, 27.777777777777778, -10.0])
    f_r = elementwise(rl.rolling_coefficient, v, F_R0, F_R1, F_R4)
    np.testing.assert_allclose(f_r, hand_fr(v), rtol=HAND)
    assert f_r[0] == F_R0
    assert f_r[2] == pytest.approx(F_R0 + F_R1 + F_R4, rel=HAND)  # at v_ref
    assert f_r[1] == f_r[3]


def test_rolling_resistance_at_50_kmh():
    f_r = rl.rolling_coefficient(V50, F_R0, F_R1, F_R4)
    f = float(rl.rolling_resistance_n(V50, M_KG, G, f_r, 1.0))
    assert f == pytest.approx(M_KG * G * 0.009825, rel=HAND)  # 96.38325 N
    assert f == pytest.approx(96.38, rel=EXACT)
    assert f == pytest.approx(96.38, rel=PAPER)


def test_rolling_resistance_array_standstill_reverse_and_slope():
    v = np.array([0.0, 10.0, -10.0, 10.0])
    slope = np.array([0.0, 0.0, 0.0, 2.0])
    cos_theta, _ = elementwise(rl.slope_angle, slope, outputs=2)
    f = elementwise(rl.rolling_resistance_n, v, M_KG, G, 0.01, cos_theta)
    cos2 = 1.0 / math.sqrt(1.0 + 0.02**2)  # cos(atan(2 %))
    expected = np.array([0.0, 98.1, -98.1, 98.1 * cos2])
    np.testing.assert_allclose(f, expected, rtol=HAND, atol=0.0)


# --------------------------------------------------------------------------- eq. (4)


def test_bearing_friction_scalar_and_array():
    assert float(rl.bearing_friction_n(V50, M_KG, G, K_B)) == pytest.approx(49.05, rel=HAND)
    f = elementwise(rl.bearing_friction_n, np.array([0.0, 1.0, -3.0]), M_KG, G, K_B)
    np.testing.assert_allclose(f, [0.0, 49.05, -49.05], rtol=HAND)


def test_shaft_force_at_50_kmh_sum_of_eqs_1_to_4():
    f_s = float(
        rl.aero_drag_n(V50, RHO, A_M2, CW, 0.0)
        + rl.rolling_resistance_n(V50, M_KG, G, rl.rolling_coefficient(V50, F_R0, F_R1, F_R4), 1.0)
        + rl.bearing_friction_n(V50, M_KG, G, K_B)
    )
    assert f_s == pytest.approx(227.38, rel=EXACT)
    # the paper's 227.03 N inherits its F_L slip (0.35 N low): still within 0.5 %
    assert f_s == pytest.approx(227.03, rel=PAPER)


# --------------------------------------------------------------------------- slope, grade, inertia


def test_slope_angle_of_percent_slopes():
    # theta = atan(alpha / 100): cos = 1 / sqrt(1 + x^2), sin = x / sqrt(1 + x^2), x = alpha / 100
    cos2, sin2 = rl.slope_angle(2.0)
    assert cos2 == pytest.approx(1.0 / math.sqrt(1.0004), rel=HAND)  # 0.99980
    assert sin2 == pytest.approx(0.02 / math.sqrt(1.0004), rel=HAND)  # 0.019996
    assert rl.slope_angle(0.0) == (1.0, 0.0)
    c, s = elementwise(rl.slope_angle, np.array([-2.0, 100.0]), outputs=2)
    np.testing.assert_allclose(c, [cos2, 1.0 / math.sqrt(2.0)], rtol=HAND)
    np.testing.assert_allclose(s, [-sin2, 1.0 / math.sqrt(2.0)], rtol=HAND)  # 100 % = 45 deg


def test_motion_sign_is_zero_at_standstill():
    signs = elementwise(rl.motion_sign, np.array([-3.0, -1e-300, 0.0, -0.0, 1e-300, 13.9]))
    np.testing.assert_array_equal(signs, [-1.0, -1.0, 0.0, 0.0, 1.0, 1.0])


def test_grade_force_scalar_and_array():
    assert float(rl.grade_force_n(M_KG, G, 0.0)) == 0.0
    slopes = np.array([-2.0, 0.0, 2.0, 100.0])
    _, sin_theta = elementwise(rl.slope_angle, slopes, outputs=2)
    f = elementwise(rl.grade_force_n, M_KG, G, sin_theta)
    x = slopes / 100.0
    np.testing.assert_allclose(f, M_KG * G * x / np.sqrt(1.0 + x * x), rtol=HAND, atol=1e-9)
    assert f[2] == pytest.approx(196.16, rel=1e-4)  # 9810 N x sin(atan 0.02) = 196.161 N
    assert f[3] == pytest.approx(M_KG * G / math.sqrt(2.0), rel=HAND)  # 100 % = 45 degrees
    assert f[0] == -f[2]


def test_inertia_force_with_rotating_mass_factor():
    assert float(rl.inertia_force_n(M_KG, 1.0, LAMBDA)) == pytest.approx(1100.0, rel=HAND)
    assert float(rl.inertia_force_n(M_KG, 1.0, 1.0)) == pytest.approx(1000.0, rel=HAND)  # lambda 1
    a = np.array([-1.5, 0.0, 0.5])
    np.testing.assert_allclose(
        elementwise(rl.inertia_force_n, M_KG, a, LAMBDA), 1100.0 * a, rtol=HAND
    )
