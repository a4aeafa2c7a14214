"""Rint battery, eq. (13): discharge, charge, terminal voltage, the power limit, SOC.

Tolerances: ``HAND`` 1e-9 relative against eq. (13) typed out as printed (the
printed form loses about three digits to cancellation at 8 mOhm, the library's
form does not); ``EXACT`` 0.1 % against PAPER.md's "exact" column; ``PAPER``
0.5 % against the printed values (except where the F_L slip is inherited).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evsim.errors import EvsimError, PhysicsLimitError
from evsim.model.components import Battery
from evsim.physics import battery as bat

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
    i = bat.battery_current_a(p, U0, R)
    assert i.shape == p.shape
    np.testing.assert_allclose(i, [eq13(x) for x in p], rtol=HAND)
    assert i[1] == 0.0
    np.testing.assert_allclose(U0 * i - R * i * i, p, rtol=1e-12, atol=1e-9)
    assert i[-1] == pytest.approx(U0 / (2 * R), rel=1e-12)  # 3350 A at the limit
    # two packs x three powers
    ii = bat.battery_current_a(np.array([1000.0, 2000.0, 3000.0]), np.array([[53.6], [48.0]]), R)
    assert ii.shape == (2, 3)
    assert ii[1, 2] == pytest.approx(eq13(3000.0, 48.0), rel=HAND)


def test_power_limit_value():
    assert float(bat.max_discharge_power_w(U0, R)) == pytest.approx(89780.0, rel=HAND)
    np.testing.assert_allclose(
        bat.max_discharge_power_w(np.array([53.6, 48.0]), R), [89780.0, 72000.0], rtol=HAND
    )


def test_power_beyond_the_limit_raises_by_default():
    with pytest.raises(PhysicsLimitError, match="exceeds the pack's limit") as e:
        bat.battery_current_a(100_000.0, U0, R)
    assert isinstance(e.value, EvsimError)
    assert "89780" in str(e.value)
    with pytest.raises(PhysicsLimitError):
        bat.battery_current_a(np.array([1000.0, 95_000.0]), U0, R, over="raise")


def test_power_beyond_the_limit_clips_at_u0_squared_over_4r():
    p = np.array([1000.0, 95_000.0, 1e7])
    i = bat.battery_current_a(p, U0, R, over="clip")
    assert i[0] == pytest.approx(eq13(1000.0), rel=HAND)  # untouched below the limit
    # clipped: the current at P_max, U0 / (2R) = 3350 A; terminal voltage U0 / 2
    np.testing.assert_allclose(i[1:], U0 / (2 * R), rtol=1e-12)
    np.testing.assert_allclose(bat.terminal_voltage_v(U0, R, i[1:]), U0 / 2, rtol=1e-12)
    assert float(bat.battery_current_a(1e6, U0, R, over="clip")) == pytest.approx(3350.0)


def test_terminal_voltage_sags_on_discharge_and_rises_on_charge():
    i = np.array([77.83, 0.0, -50.0])
    u = bat.terminal_voltage_v(U0, R, i)
    np.testing.assert_allclose(u, [53.6 - 0.008 * 77.83, 53.6, 53.6 + 0.4], rtol=HAND)
    assert float(bat.terminal_voltage_v(U0, R, 77.83)) == pytest.approx(52.97736, rel=HAND)


def test_cell_power_is_terminal_power_plus_resistive_loss():
    p = np.array([-4000.0, 350.0, 4123.0, 60000.0])
    i = bat.battery_current_a(p, U0, R)
    cell = bat.cell_power_w(U0, i)
    loss = bat.resistive_loss_w(R, i)
    np.testing.assert_allclose(cell, p + loss, rtol=1e-12)
    assert np.all(loss >= 0.0)  # heat in both directions
    assert float(bat.resistive_loss_w(R, -50.0)) == pytest.approx(20.0, rel=HAND)


def test_soc_by_coulomb_counting():
    q_n = 200.0 * 3600.0  # 720 000 C
    # PAPER.md: Q = 280 198 C in one hour at 50 km/h gives SOC 61.08 %
    assert float(bat.soc_from_charge(280198.0, q_n)) == pytest.approx(0.6108, rel=EXACT)
    assert float(bat.soc_from_charge(280654.0, q_n)) == pytest.approx(0.6102, rel=PAPER)
    socs = bat.soc_from_charge(np.array([0.0, 144000.0, 720000.0, -72000.0]), q_n, 0.9)
    np.testing.assert_allclose(socs, [0.9, 0.7, -0.1, 1.0], rtol=HAND)


def test_battery_component():
    b = Battery(U0, R, 200.0)
    assert b.capacity_c == 720000.0
    assert b.energy_wh == pytest.approx(10720.0, rel=HAND)
    assert b.initial_soc == 1.0
