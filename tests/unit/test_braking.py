"""Braking: the share offered to the motor and its recuperation cap, against hand calculations.

Tolerance: ``HAND`` 1e-12 relative, the function against the same arithmetic
typed out (only floating-point rounding differs); limits and zeros exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evsim.physics import braking as brk
from evsim.physics.equation import elementwise

HAND = 1e-12
INF = math.inf

# --------------------------------------------------------------------------- share


def test_share_is_the_fraction_above_the_fade_speed():
    # fade below 18 km/h = 5 m/s; at and above it the whole fraction
    share = elementwise(brk.recuperation_share, 0.8, 18.0, np.array([5.0, 5.0001, 13.89, 40.0]))
    np.testing.assert_array_equal(share, 0.8)


def test_share_fades_linearly_below_the_fade_speed_and_is_zero_at_rest():
    v = np.array([0.0, 1.0, 2.5, 4.0])
    share = elementwise(brk.recuperation_share, 0.8, 18.0, v)
    # 0.8 x v / 5 m/s: 0, 0.16, 0.4, 0.64
    np.testing.assert_allclose(share, [0.0, 0.16, 0.4, 0.64], rtol=HAND, atol=0.0)
    assert share[0] == 0.0
    # a full fraction fades the same way: half the fade speed, half the share
    assert float(brk.recuperation_share(1.0, 36.0, 5.0)) == pytest.approx(0.5, rel=HAND)
    # the ratio is clipped: never negative (reverse) and never above the fraction
    assert float(brk.recuperation_share(0.8, 18.0, -3.0)) == 0.0
    assert float(brk.recuperation_share(0.8, 18.0, 1e9)) == 0.8


def test_share_without_fade_is_the_fraction_at_every_speed():
    v = np.array([0.0, 0.1, 13.89, 30.0])
    np.testing.assert_array_equal(elementwise(brk.recuperation_share, 0.6, 0.0, v), 0.6)
    # the paper's model: all braking power offered to the motor, no fade
    np.testing.assert_array_equal(elementwise(brk.recuperation_share, 1.0, 0.0, v), 1.0)
    assert float(brk.recuperation_share(0.0, 18.0, 13.89)) == 0.0  # friction brakes only


# --------------------------------------------------------------------------- cap

OMEGA = 4164.0 * math.pi / 30.0  # the e2o motor at 50 km/h: 436.05 rad/s


def test_cap_is_the_power_limit_when_it_binds():
    assert brk.recuperation_power_cap_w(2000.0, INF, 53.0, 0.0, OMEGA) == 2000.0
    # 20 N m x 436.05 rad/s = 8721 W > 2000 W: the power limit binds
    assert brk.recuperation_power_cap_w(2000.0, 20.0, 53.0, 0.0, OMEGA) == 2000.0


def test_cap_is_the_torque_limit_times_omega_when_it_binds():
    cap = brk.recuperation_power_cap_w(INF, 20.0, 53.0, 0.0, OMEGA)
    assert cap == pytest.approx(20.0 * OMEGA, rel=HAND)
    assert cap == pytest.approx(8721.06, abs=0.01)
    assert brk.recuperation_power_cap_w(10_000.0, 20.0, 53.0, 0.0, OMEGA) == pytest.approx(
        20.0 * OMEGA, rel=HAND
    )
    # torque times omega: the cap scales with speed and is 0 at standstill
    caps = elementwise(brk.recuperation_power_cap_w, INF, 20.0, 53.0, 0.0, np.array([0.0, 100.0]))
    np.testing.assert_allclose(caps, [0.0, 2000.0], rtol=HAND, atol=0.0)


def test_cap_with_the_envelope_limit_on_and_off():
    # torque limit 50 N m, envelope 30 N m at this speed (constant-power region)
    on = brk.recuperation_power_cap_w(INF, 50.0, 30.0, 1.0, OMEGA)
    off = brk.recuperation_power_cap_w(INF, 50.0, 30.0, 0.0, OMEGA)
    assert on == pytest.approx(30.0 * OMEGA, rel=HAND)
    assert off == pytest.approx(50.0 * OMEGA, rel=HAND)
    # an envelope above the torque limit changes nothing
    assert brk.recuperation_power_cap_w(INF, 20.0, 53.0, 1.0, OMEGA) == pytest.approx(
        20.0 * OMEGA, rel=HAND
    )
    # with no torque limit the envelope alone caps (here 26.92 N m at 6746 rpm: 19 015 W)
    omega_max = 6746.0 * math.pi / 30.0
    env = 19015.0 / omega_max
    assert brk.recuperation_power_cap_w(INF, INF, env, 1.0, omega_max) == pytest.approx(
        19015.0, rel=HAND
    )
    # above the speed limit the envelope is 0: no recuperation when limited to it
    assert brk.recuperation_power_cap_w(INF, INF, 0.0, 1.0, omega_max) == 0.0
    # the power limit still applies on top of the envelope
    assert brk.recuperation_power_cap_w(5000.0, 50.0, 30.0, 1.0, OMEGA) == 5000.0


def test_cap_without_limits_is_infinite():
    # the paper's model: no limits, whatever the speed (the envelope is ignored when off)
    for omega in (0.0, OMEGA, 1e4):
        assert brk.recuperation_power_cap_w(INF, INF, 53.0, 0.0, omega) == INF
        assert brk.recuperation_power_cap_w(INF, INF, 0.0, 0.0, omega) == INF
    # only a power limit: the cap is that power even at standstill (no torque term)
    assert brk.recuperation_power_cap_w(3000.0, INF, 53.0, 0.0, 0.0) == 3000.0
