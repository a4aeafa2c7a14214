"""Wheel, shaft and gearbox, eqs. (5)-(11) and (14)-(16), against hand calculations and PAPER.md.

Tolerances: ``HAND`` 1e-12 relative (same formula typed out, rounding only);
``EXACT`` 0.1 % against PAPER.md's "exact" column (rounded to 4-5 figures);
``PAPER`` 0.5 % against the paper's printed values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evsim.physics import drivetrain as drv
from evsim.physics.equation import elementwise

HAND = 1e-12
EXACT = 1e-3
PAPER = 5e-3

V50 = 50.0 / 3.6
D_WHEEL = 0.5472  # 155/70 R13: 13 in x 25.4 mm + 2 x 155 mm x 70 % (PAPER.md)
R_WHEEL = D_WHEEL / 2.0
I_GEAR, ETA_G = 8.59, 0.98
F_S = 227.37769444444444  # eq. (5) at 50 km/h without rounding: 81.9444 + 96.38325 + 49.05 N


# --------------------------------------------------------------------------- tyre


def test_tyre_155_70_r13_gives_0_5472_m():
    w, aspect, rim = drv.parse_tyre_size("155/70 R13")
    assert (w, aspect, rim) == (155.0, 70.0, 13.0)
    d = drv.tyre_diameter_m(w, aspect, rim)
    # 13 x 0.0254 = 0.3302 m rim, 2 x 0.155 x 0.70 = 0.2170 m of sidewalls
    assert d == pytest.approx(0.5472, rel=HAND)
    assert d / 2 == pytest.approx(0.2736, rel=HAND)


@pytest.mark.parametrize(
    ("size", "expected"),
    [("175/65R14", (175.0, 65.0, 14.0)), (" 205 / 55 zr 16 ", (205.0, 55.0, 16.0))],
)
def test_parse_tyre_size_variants(size, expected):
    assert drv.parse_tyre_size(size) == expected


@pytest.mark.parametrize("size", ["155/70", "R13", "155-70 R13", "", "15/70 R13"])
def test_parse_tyre_size_rejects_malformed(size):
    with pytest.raises(ValueError, match="WWW/AA RDD"):
        drv.parse_tyre_size(size)


# --------------------------------------------------------------------------- eqs. (6)-(8), (10)


def test_shaft_power_speed_torque_at_50_kmh():
    p_s = float(drv.shaft_power_w(F_S, V50))
    assert p_s == pytest.approx(F_S * V50, rel=HAND)
    assert p_s == pytest.approx(3158.0, rel=EXACT)
    assert p_s == pytest.approx(3150.0, rel=PAPER)  # inherits the F_L slip

    n_s = float(drv.shaft_speed_rpm(V50, D_WHEEL))
    assert n_s == pytest.approx(60.0 * V50 / (math.pi * D_WHEEL), rel=HAND)
    assert n_s == pytest.approx(484.8, rel=EXACT)
    assert n_s == pytest.approx(485.0, rel=PAPER)

    m_s = float(drv.shaft_torque_nm(F_S, R_WHEEL))
    assert m_s == pytest.approx(62.21, rel=EXACT)
    assert m_s == pytest.approx(62.12, rel=PAPER)  # inherits the F_L slip

    n_m = float(drv.motor_speed_rpm(n_s, I_GEAR))
    assert n_m == pytest.approx(4164.0, rel=EXACT)
    assert n_m == pytest.approx(4166.0, rel=PAPER)  # paper rounds n_s to 485 first


def test_shaft_functions_on_arrays():
    v = np.array([0.0, 5.0, V50, 22.5])
    f = np.array([0.0, 150.0, F_S, 400.0])
    np.testing.assert_allclose(elementwise(drv.shaft_power_w, f, v), f * v, rtol=HAND)
    n = elementwise(drv.shaft_speed_rpm, v, D_WHEEL)
    np.testing.assert_allclose(n, 60.0 * v / (math.pi * D_WHEEL), rtol=HAND)
    np.testing.assert_allclose(elementwise(drv.shaft_torque_nm, f, R_WHEEL), f * R_WHEEL, rtol=HAND)
    np.testing.assert_allclose(elementwise(drv.motor_speed_rpm, n, I_GEAR), n * I_GEAR, rtol=HAND)
    # variants x time: two gear ratios
    nm = elementwise(drv.motor_speed_rpm, n, np.array([[8.59], [10.5]]))
    assert nm.shape == (2, 4)
    np.testing.assert_allclose(nm[1], nm[0] * 10.5 / 8.59, rtol=HAND)


# --------------------------------------------------------------------------- gearbox, eqs. (9), (11)


def test_motor_torque_motoring_at_50_kmh():
    m_m = float(drv.motor_torque_nm(F_S * R_WHEEL, I_GEAR, ETA_G))
    assert m_m == pytest.approx(F_S * R_WHEEL / (ETA_G * I_GEAR), rel=HAND)
    assert m_m == pytest.approx(7.39, rel=EXACT)
    assert m_m == pytest.approx(7.4, rel=PAPER)


def test_gearbox_both_directions_torque():
    m_s = np.array([62.21, 0.0, -62.21])
    m_m = elementwise(drv.motor_torque_nm, m_s, I_GEAR, ETA_G)
    # motoring: the motor supplies more than the wheel needs; recuperation: it gets less back
    np.testing.assert_allclose(
        m_m, [62.21 / (ETA_G * I_GEAR), 0.0, -62.21 * ETA_G / I_GEAR], rtol=HAND
    )
    assert abs(m_m[2]) < abs(m_m[0])


def test_gearbox_both_directions_power_and_loss():
    p_s = np.array([3158.0, 0.0, -5000.0])
    p_m = elementwise(drv.motor_mech_power_w, p_s, ETA_G)
    np.testing.assert_allclose(p_m, [3158.0 / ETA_G, 0.0, -5000.0 * ETA_G], rtol=HAND)
    loss = p_m - p_s  # gearbox loss, >= 0 whichever way the power flows
    assert np.all(loss >= 0.0)
    np.testing.assert_allclose(
        loss, [3158.0 * (1 / ETA_G - 1), 0.0, 5000.0 * (1 - ETA_G)], rtol=1e-9
    )


def test_motor_power_eq_11_at_50_kmh_and_consistency_with_gearbox_power():
    n_m = float(drv.motor_speed_rpm(drv.shaft_speed_rpm(V50, D_WHEEL), I_GEAR))
    m_m = float(drv.motor_torque_nm(F_S * R_WHEEL, I_GEAR, ETA_G))
    p_m = float(drv.rotational_power_w(n_m, m_m))
    assert p_m == pytest.approx(math.pi * n_m * m_m / 30.0, rel=HAND)
    assert p_m == pytest.approx(3222.0, rel=EXACT)
    assert p_m == pytest.approx(3230.0, rel=PAPER)  # inherits the F_L slip
    # eq. (11) on the motor side equals P_S / eta_g: the docstring's "by construction"
    assert p_m == pytest.approx(float(drv.motor_mech_power_w(F_S * V50, ETA_G)), rel=1e-12)


def test_rotational_power_equals_gearbox_power_in_both_directions():
    v = np.array([5.0, 13.0, 20.0, 20.0, 8.0])
    f = np.array([300.0, 227.0, 500.0, -900.0, -200.0])
    n_m = elementwise(drv.motor_speed_rpm, elementwise(drv.shaft_speed_rpm, v, D_WHEEL), I_GEAR)
    m_s = elementwise(drv.shaft_torque_nm, f, R_WHEEL)
    m_m = elementwise(drv.motor_torque_nm, m_s, I_GEAR, ETA_G)
    np.testing.assert_allclose(
        elementwise(drv.rotational_power_w, n_m, m_m),
        elementwise(drv.motor_mech_power_w, elementwise(drv.shaft_power_w, f, v), ETA_G),
        rtol=1e-12,
    )


def test_angular_speed_torque_from_power_and_wheel_power_from_motor():
    # the paper's 4164 rpm motor speed at 50 km/h: omega = pi n / 30 = 436.05 rad/s
    omega = float(drv.angular_speed_radps(4164.0))
    assert omega == pytest.approx(4164.0 * math.pi / 30.0, rel=HAND)
    assert omega == pytest.approx(436.05, rel=EXACT)
    # 3222 W at that speed is the paper's 7.39 N m motor torque (eq. 11 solved for M)
    assert float(drv.torque_from_power_nm(3222.0, omega)) == pytest.approx(7.39, rel=EXACT)
    assert float(drv.torque_from_power_nm(-3222.0, omega)) == pytest.approx(
        -3222.0 / omega, rel=HAND
    )
    # at standstill no torque is needed, whatever the power (no division by zero)
    np.testing.assert_array_equal(
        elementwise(drv.torque_from_power_nm, np.array([3222.0, -3222.0, 0.0]), 0.0), 0.0
    )
    # recuperation: the wheel gives P_m / eta_g, the inverse of motor_mech_power_w
    p_m = float(drv.motor_mech_power_w(-5000.0, ETA_G))
    assert float(drv.wheel_power_from_motor_w(p_m, ETA_G)) == pytest.approx(-5000.0, rel=HAND)
    assert float(drv.wheel_power_from_motor_w(-4900.0, ETA_G)) == pytest.approx(-5000.0, rel=HAND)


# --------------------------------------------------------------------------- eqs. (15)-(17)


def test_wheel_torque_force_and_acceleration_check():
    m_wheel = float(drv.wheel_torque_from_motor_nm(53.0, I_GEAR, ETA_G))
    assert m_wheel == pytest.approx(8.59 * 53.0 * 0.98, rel=HAND)  # 446.1646 N m
    assert m_wheel == pytest.approx(446.16, rel=EXACT)
    f_wheel = m_wheel / R_WHEEL
    assert f_wheel == pytest.approx(1630.7, rel=EXACT)
    assert f_wheel == pytest.approx(1631.0, rel=PAPER)
    a = float(drv.acceleration_from_wheel_force_mps2(f_wheel, 1000.0, 1.1))
    assert a == pytest.approx(f_wheel / 1100.0, rel=HAND)
    assert a == pytest.approx(1.482, rel=EXACT)
    assert a == pytest.approx(1.48, rel=PAPER)


def test_wheel_torque_and_acceleration_on_arrays():
    t = np.array([0.0, 26.5, 53.0])
    np.testing.assert_allclose(
        elementwise(drv.wheel_torque_from_motor_nm, t, I_GEAR, ETA_G),
        t * I_GEAR * ETA_G,
        rtol=HAND,
    )
    masses = np.array([1000.0, 1140.0])
    np.testing.assert_allclose(
        elementwise(drv.acceleration_from_wheel_force_mps2, 1630.7, masses, 1.1),
        1630.7 / (1.1 * masses),
        rtol=HAND,
    )
