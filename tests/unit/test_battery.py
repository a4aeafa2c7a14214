"""Rint battery, eq. (13): discharge, charge, terminal voltage, the power limit, SOC.

Tolerances: ``HAND`` 1e-9 relative against eq. (13) typed out as printed (the
printed form loses about three digits to cancellation at 8 mOhm, the library's
form does not); ``EXACT`` 0.1 % against PAPER.md's "exact" column; ``PAPER``
0.5 % against the printed values (except where the F_L slip is inherited).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from evsim.model.components import Battery
from evsim.physics import battery as bat
from evsim.physics.equation import elementwise
from evsim.sim.engine import LIMITED, STANDSTILL, run_steps

HAND = 1e-9
EXACT = 1e-3
PAPER = 5e-3
U0, R = 53.6, 0.008  # 16 x 3.35 V, 16 x 0.5 mOhm (PAPER.md)
P_MAX = U0 * U0 / (4 * R)  # 89 780 W


def eq13(p: float, u: float = U0, r: float = R) -> float:
    """Eq. (13) exactly as the paper prints it."""
    return u / (2 * r) - math.sqrt((u / (2 * r)) ** 2 - p / r)


def test_discharge_current_at_the_papers_battery_power():
    i = float(bat.battery_current_a(4123.0, U0, R))
    assert i == pytest.approx(eq13(4123.0), rel=HAND)
    assert i == pytest.approx(77.83, rel=EXACT)
    # the paper's P_B = 4130 W (inherits the F_L slip) gives its printed 77.96 A
    assert float(bat.battery_current_a(4130.0, U0, R)) == pytest.approx(77.96, rel=PAPER)


def test_charge_negative_power_gives_negative_current_and_the_same_root():
    i = float(bat.battery_current_a(-3000.0, U0, R))
    assert i < 0
    assert i == pytest.approx(eq13(-3000.0), rel=HAND)
    # power balance at the terminals: P = U0 I - R I^2, in both directions
    assert U0 * i - R * i * i == pytest.approx(-3000.0, rel=1e-12)


def test_current_on_arrays_and_broadcast_parameters():
    p = np.array([-5000.0, 0.0, 350.0, 4123.0, 40000.0, P_MAX])
    i = elementwise(bat.battery_current_a, p, U0, R)
    assert i.shape == p.shape
    np.testing.assert_allclose(i, [eq13(x) for x in p], rtol=HAND)
    assert i[1] == 0.0
    np.testing.assert_allclose(U0 * i - R * i * i, p, rtol=1e-12, atol=1e-9)
    assert i[-1] == pytest.approx(U0 / (2 * R), rel=1e-12)  # 3350 A at the limit
    # two packs x three powers
    ii = elementwise(
        bat.battery_current_a, np.array([1000.0, 2000.0, 3000.0]), np.array([[53.6], [48.0]]), R
    )
    assert ii.shape == (2, 3)
    assert ii[1, 2] == pytest.approx(eq13(3000.0, 48.0), rel=HAND)


def test_power_limit_value():
    assert float(bat.max_discharge_power_w(U0, R)) == pytest.approx(89780.0, rel=HAND)
    np.testing.assert_allclose(
        elementwise(bat.max_discharge_power_w, np.array([53.6, 48.0]), R),
        [89780.0, 72000.0],
        rtol=HAND,
    )
    # an ideal pack (R = 0) has no limit
    assert bat.max_discharge_power_w(U0, 0.0) == math.inf


def test_ideal_pack_current_is_power_over_voltage():
    # R = 0: eq. (13) degenerates to I = P / U0, exactly (the library's form has no 1/R)
    i = elementwise(bat.battery_current_a, np.array([-3000.0, 0.0, 4123.0, 1e6]), U0, 0.0)
    np.testing.assert_allclose(i, [-3000.0 / U0, 0.0, 4123.0 / U0, 1e6 / U0], rtol=1e-15)


def test_power_beyond_the_limit_neither_raises_nor_clips_in_the_equation():
    # the equation's contract ends at P_max (the caller clips, see the next test): beyond
    # it the discriminant U0^2 - 4RP is floored at 0, giving I = 2P/U0 without raising;
    # that current does not deliver P (no current can), hence the caller's clip and flag
    for p in (95_000.0, 1e7):
        i = float(bat.battery_current_a(p, U0, R))
        assert i == pytest.approx(2.0 * p / U0, rel=1e-15)
        assert i > U0 / (2 * R)
        assert U0 * i - R * i * i < P_MAX
    # at the limit itself the root is 0: U0 / (2R) = 3350 A, terminal voltage U0 / 2
    i_max = float(bat.battery_current_a(P_MAX, U0, R))
    assert i_max == pytest.approx(U0 / (2 * R), rel=1e-12)
    assert float(bat.terminal_voltage_v(U0, R, i_max)) == pytest.approx(U0 / 2, rel=1e-12)


def standstill_steps(veh, n, auxiliary_w):  # type: ignore[no-untyped-def]
    """``n`` one-second standstill steps of the compiled kernel: the demand is the auxiliary load."""
    k, *_ = run_steps(veh, np.zeros(n), np.zeros(n), np.ones(n), 0.0, 0.0, float(auxiliary_w))
    return k


def test_kernel_clips_a_demand_beyond_the_limit_at_u0_squared_over_4r(e2o):
    veh = e2o.with_(battery=replace(e2o.battery, open_circuit_voltage_v=U0, resistance_ohm=R))
    # below the limit: untouched, eq. (13)
    k = standstill_steps(veh, 2, 1000.0)
    np.testing.assert_array_equal(k["mode"], STANDSTILL)
    np.testing.assert_array_equal(k["over_battery"], False)
    np.testing.assert_allclose(k["battery_power_w"], 1000.0, rtol=HAND)
    np.testing.assert_allclose(k["battery_current_a"], eq13(1000.0), rtol=HAND)
    np.testing.assert_array_equal(k["battery_unmet_w"], 0.0)
    for demand in (95_000.0, 1e7):
        k = standstill_steps(veh, 2, demand)
        np.testing.assert_array_equal(k["over_battery"], True)
        np.testing.assert_array_equal(k["limited"], True)
        # clipped: P_max is delivered, at U0 / (2R) = 3350 A and terminal voltage U0 / 2
        np.testing.assert_allclose(k["battery_power_w"], P_MAX, rtol=1e-12)
        np.testing.assert_allclose(k["battery_current_a"], U0 / (2 * R), rtol=1e-12)
        np.testing.assert_allclose(k["battery_voltage_v"], U0 / 2, rtol=1e-12)
        # the rest is booked as unmet: 95 000 - 89 780 = 5220 W
        np.testing.assert_allclose(k["battery_unmet_w"], demand - P_MAX, rtol=1e-12)
    assert float(k["battery_current_a"][0]) == pytest.approx(3350.0, rel=1e-12)


def test_kernel_clips_the_drive_demand_too_and_books_the_rest_unmet(e2o):
    # the e2o at a constant 50 km/h with a constant 0.9 drive efficiency (hand-computable):
    # drive 227.378 N x 13.89 m/s / 0.98 / 0.9 = 3580.4 W on top of an 88 000 W auxiliary load
    veh = e2o.with_(
        motor=replace(e2o.motor, efficiency_map=None, constant_efficiency=0.9),
        battery=replace(e2o.battery, open_circuit_voltage_v=U0, resistance_ohm=R),
    )
    v50 = 50.0 / 3.6
    f_r = 0.009 + 0.0015 * 0.5 + 0.0012 * 0.5**4
    f_s = 0.5 * 1.2 * 2.36 * v50**2 * 0.3 + 1000 * 9.81 * f_r + 1000 * 9.81 * 0.005  # Table I
    demand = 88_000.0 + f_s * v50 / 0.98 / 0.9
    assert demand > P_MAX
    k, *_ = run_steps(veh, np.array([v50]), np.array([v50]), np.ones(1), 0.0, 0.0, 88_000.0)
    assert k["mode"][0] == LIMITED
    assert k["over_battery"][0]
    assert not k["over_torque"][0]
    assert k["battery_power_w"][0] == pytest.approx(P_MAX, rel=1e-12)
    assert k["battery_current_a"][0] == pytest.approx(U0 / (2 * R), rel=1e-12)
    assert k["battery_unmet_w"][0] == pytest.approx(demand - P_MAX, rel=HAND)  # 1800.4 W


def test_terminal_voltage_sags_on_discharge_and_rises_on_charge():
    i = np.array([77.83, 0.0, -50.0])
    u = elementwise(bat.terminal_voltage_v, U0, R, i)
    np.testing.assert_allclose(u, [53.6 - 0.008 * 77.83, 53.6, 53.6 + 0.4], rtol=HAND)
    assert float(bat.terminal_voltage_v(U0, R, 77.83)) == pytest.approx(52.97736, rel=HAND)


def test_cell_power_is_terminal_power_plus_resistive_loss():
    p = np.array([-4000.0, 350.0, 4123.0, 60000.0])
    i = elementwise(bat.battery_current_a, p, U0, R)
    cell = elementwise(bat.cell_power_w, U0, i)
    loss = elementwise(bat.resistive_loss_w, R, i)
    np.testing.assert_allclose(cell, p + loss, rtol=1e-12)
    assert np.all(loss >= 0.0)  # heat in both directions
    assert float(bat.resistive_loss_w(R, -50.0)) == pytest.approx(20.0, rel=HAND)


def test_soc_by_coulomb_counting():
    q_n = 200.0 * 3600.0  # 720 000 C
    # PAPER.md: Q = 280 198 C in one hour at 50 km/h gives SOC 61.08 %
    assert float(bat.soc_from_charge(280198.0, q_n, 1.0)) == pytest.approx(0.6108, rel=EXACT)
    assert float(bat.soc_from_charge(280654.0, q_n, 1.0)) == pytest.approx(0.6102, rel=PAPER)
    socs = elementwise(bat.soc_from_charge, np.array([0.0, 144000.0, 720000.0, -72000.0]), q_n, 0.9)
    np.testing.assert_allclose(socs, [0.9, 0.7, -0.1, 1.0], rtol=HAND)


def test_battery_component():
    b = Battery(U0, R, 200.0)
    assert b.capacity_c == 720000.0
    assert b.energy_wh == pytest.approx(10720.0, rel=HAND)
    assert b.initial_soc == 1.0
