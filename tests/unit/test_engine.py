"""The engine: the step kernel against hand calculations, the energy balance, SOC thresholds, stops.

Tolerances:

* ``HAND`` 1e-12 relative: kernel against the same chain of formulas typed out;
* ``BALANCE`` 1e-9 relative: the energy balance (issue 3's acceptance);
* ``CROSSING`` 1e-6 relative: a SOC threshold against its closed form (issue 3's acceptance);
* distances and times of exact stops: 1e-12 relative (they are cut, not sampled).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from evsim.analysis.check import analytic_check
from evsim.errors import InputError
from evsim.inputs.cycles import load_bundled
from evsim.sim.engine import (
    BRAKING,
    ENERGY_KINDS,
    LIMITED,
    MOTORING,
    RECUPERATION,
    STANDSTILL,
    RunSettings,
    StepParams,
    Trace,
    run_steps,
    simulate,
    step_energies_j,
    threshold_label,
)

HAND = 1e-12


def step_kernel(veh, v0, v1, dt, slope_pct, payload_kg, auxiliary_w):  # type: ignore[no-untyped-def]
    """The step columns of the compiled kernel (what simulate runs) for 1-D steps."""
    f = lambda x: np.array(np.broadcast_to(np.asarray(x, dtype=float), np.shape(v0)))  # noqa: E731
    # q0: the pack below full, as inside a run (a full pack refuses recuperation: its own tests)
    k, *_ = run_steps(
        veh, f(v0), f(v1), f(dt), slope_pct, float(payload_kg), float(auxiliary_w), q0=1e5
    )
    return k


BALANCE = 1e-9
CROSSING = 1e-6
U0, R, Q_N = 53.6, 0.008, 720000.0
V50 = 50.0 / 3.6


def eq13(p: float) -> float:
    return U0 / (2 * R) - math.sqrt((U0 / (2 * R)) ** 2 - p / R)


def road_load_50() -> float:
    """Eqs. (1)-(4) at 50 km/h with Table I, typed out: 227.378 N."""
    f_r = 0.009 + 0.0015 * 0.5 + 0.0012 * 0.5**4
    return 0.5 * 1.2 * 2.36 * V50**2 * 0.3 + 1000 * 9.81 * f_r + 1000 * 9.81 * 0.005


@pytest.fixture(scope="module")
def e2o_const(e2o):
    """The e2o with a constant 0.9 motor-inverter efficiency: everything computable by hand."""
    return e2o.with_(motor=replace(e2o.motor, efficiency_map=None, constant_efficiency=0.9))


def settings(**kw) -> RunSettings:
    kw.setdefault("params", StepParams(auxiliary_w=350.0))
    return RunSettings(**kw)


def const_trace(v: float = V50, duration: float = 3600.0) -> Trace:
    t = np.arange(0.0, duration + 0.5)
    return Trace(t, np.full(t.size, v), name="const")


def nedc_trace() -> Trace:
    c = load_bundled("nedc")
    return Trace(c.time_s, c.speed_mps, None, "nedc")


# --------------------------------------------------------------------------- kernel


def test_kernel_at_constant_50_kmh_by_hand(e2o_const):
    k = step_kernel(e2o_const, np.array([V50]), np.array([V50]), np.array([1.0]), 0.0, 0.0, 350.0)
    f_s = road_load_50()
    p_s = f_s * V50
    p_b = 350.0 + p_s / 0.98 / 0.9
    assert k["force_shaft_n"][0] == pytest.approx(f_s, rel=HAND)
    assert k["shaft_power_w"][0] == pytest.approx(p_s, rel=HAND)
    assert k["motor_mech_power_w"][0] == pytest.approx(p_s / 0.98, rel=HAND)
    assert k["battery_power_w"][0] == pytest.approx(p_b, rel=HAND)
    assert k["battery_current_a"][0] == pytest.approx(eq13(p_b), rel=1e-9)
    assert k["force_inertia_n"][0] == 0.0
    assert k["mode"][0] == MOTORING


def test_kernel_with_the_e2o_map_uses_the_map_at_its_operating_point(e2o):
    k = step_kernel(e2o, np.array([V50]), np.array([V50]), np.array([1.0]), 0.0, 0.0, 350.0)
    eta, _ = e2o.motor.efficiency(k["motor_speed_rpm"], k["motor_torque_nm"])
    assert k["motor_efficiency"][0] == pytest.approx(float(eta[0]), rel=HAND)
    p_b = 350.0 + road_load_50() * V50 / 0.98 / float(eta[0])
    assert k["battery_power_w"][0] == pytest.approx(p_b, rel=HAND)


def test_kernel_standstill_draws_only_the_auxiliary_load(e2o):
    k = step_kernel(e2o, np.zeros(3), np.zeros(3), np.ones(3), 2.0, 100.0, 350.0)
    for name in ("force_aero_n", "force_rolling_n", "force_bearing_n", "force_grade_n"):
        np.testing.assert_array_equal(k[name], 0.0)
    np.testing.assert_array_equal(k["mode"], STANDSTILL)
    np.testing.assert_allclose(k["battery_power_w"], 350.0, rtol=HAND)
    np.testing.assert_allclose(k["battery_current_a"], eq13(350.0), rtol=1e-9)


def test_kernel_inertia_uses_lambda_and_mean_speed(e2o):
    # 0 -> 2 m/s in 2 s: a = 1 m/s^2 at a mean speed of 1 m/s
    k = step_kernel(e2o, np.array([0.0]), np.array([2.0]), np.array([2.0]), 0.0, 0.0, 0.0)
    assert k["acceleration_mps2"][0] == 1.0
    assert k["speed_mean_mps"][0] == 1.0
    assert k["force_inertia_n"][0] == pytest.approx(1.1 * 1000.0, rel=HAND)
    no_lambda = e2o.with_(chassis=replace(e2o.chassis, rotating_mass_in_inertia=False))
    k2 = step_kernel(no_lambda, np.array([0.0]), np.array([2.0]), np.array([2.0]), 0.0, 0.0, 0.0)
    assert k2["force_inertia_n"][0] == pytest.approx(1000.0, rel=HAND)


V0 = np.array([0.0, 0.0, 5.0, 10.0, 10.0, 20.0])
V1 = np.array([0.0, 2.0, 10.0, 10.0, 4.0, 10.0])


@pytest.mark.parametrize(
    "regen",
    [
        {},
        {"fraction": 0.5},
        {"max_power_w": 2000.0},
        {"max_torque_nm": 10.0},
        {"fade_speed_kmh": 30.0},
        {"limit_to_envelope": True},
    ],
)
def test_kernel_energy_balance_per_step_every_regen_option(e2o, regen):
    veh = e2o.with_(regen=replace(e2o.regen, **regen))
    dt = np.ones(V0.size)
    k = step_kernel(veh, V0, V1, dt, 0.0, 0.0, 350.0)
    en = step_energies_j(k)
    total = sum(en[kind] for kind in ENERGY_KINDS)
    np.testing.assert_allclose(total, k["cell_power_w"] * dt, rtol=BALANCE, atol=1e-9)
    assert np.all(k["brake_power_w"] >= 0.0)
    assert np.all(k["gearbox_loss_w"] >= -1e-9)
    assert np.all(k["motor_loss_w"] >= -1e-9)


def test_kernel_regen_limits(e2o):
    dt = np.ones(V0.size)
    base = step_kernel(e2o, V0, V1, dt, 0.0, 0.0, 0.0)
    braking = base["shaft_power_w"] < 0
    assert braking[[4, 5]].all()
    np.testing.assert_array_equal(base["mode"][braking], RECUPERATION)
    np.testing.assert_array_equal(base["brake_power_w"], 0.0)  # the paper: full recuperation
    # motor side of a full recuperation: P_S x eta_g
    np.testing.assert_allclose(
        base["motor_mech_power_w"][braking], base["shaft_power_w"][braking] * 0.98, rtol=HAND
    )
    half = step_kernel(e2o.with_(regen=replace(e2o.regen, fraction=0.5)), V0, V1, dt, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(
        half["brake_power_w"][braking], -0.5 * base["shaft_power_w"][braking], rtol=1e-12
    )
    capped = step_kernel(
        e2o.with_(regen=replace(e2o.regen, max_power_w=2000.0)), V0, V1, dt, 0.0, 0.0, 0.0
    )
    np.testing.assert_allclose(capped["motor_mech_power_w"][braking], -2000.0, rtol=HAND)
    none = step_kernel(e2o.with_(regen=replace(e2o.regen, fraction=0.0)), V0, V1, dt, 0, 0, 0)
    np.testing.assert_array_equal(none["mode"][braking], BRAKING)
    np.testing.assert_array_equal(none["motor_mech_power_w"][braking], 0.0)


def test_kernel_flags_the_limits(e2o):
    dt = np.ones(3)
    # 0 -> 5 m/s in 1 s needs far more than 53 N m; 25 m/s is above the 22.5 m/s top speed
    k = step_kernel(e2o, np.array([0.0, 10.0, 25.0]), np.array([5.0, 10.0, 25.0]), dt, 0, 0, 0)
    # above the speed limit the envelope is 0 N m, so any driving torque is over it too
    np.testing.assert_array_equal(k["over_torque"], [True, False, True])
    np.testing.assert_array_equal(k["over_speed"], [False, False, True])
    np.testing.assert_array_equal(k["mode"], [LIMITED, MOTORING, LIMITED])
    # a pack with 0.2 ohm can give only 53.6^2 / 0.8 = 3591.2 W
    weak = e2o.with_(battery=replace(e2o.battery, resistance_ohm=0.2))
    kb = step_kernel(weak, np.array([V50]), np.array([V50]), np.array([1.0]), 0.0, 0.0, 350.0)
    assert kb["over_battery"][0]
    assert kb["battery_power_w"][0] == pytest.approx(3591.2, rel=HAND)
    assert kb["battery_current_a"][0] == pytest.approx(53.6 / 0.4, rel=1e-9)
    assert kb["battery_unmet_w"][0] > 0
    en = step_energies_j(kb)
    assert sum(float(en[x][0]) for x in ENERGY_KINDS) == pytest.approx(
        float(kb["cell_power_w"][0]), rel=BALANCE
    )


def test_threshold_labels():
    assert threshold_label(0.2) == "80"
    assert threshold_label(0.0) == "100"
    assert threshold_label(0.125) == "87.5"


# --------------------------------------------------------------------------- simulate: invariants


@pytest.mark.parametrize("policy", ["ignore", "follow"])
def test_energy_balance_and_distance_on_nedc(e2o, policy):
    r = simulate(e2o, nedc_trace(), settings(trace_miss=policy, soc_thresholds=(), repeat=False))
    s = r.series
    total = sum(r.totals_j[k] for k in ENERGY_KINDS)
    assert total == pytest.approx(r.cell_energy_j, rel=BALANCE)
    assert s["energy_cell_j"][-1] == pytest.approx(r.cell_energy_j, rel=BALANCE)
    assert U0 * r.charge_c == pytest.approx(r.cell_energy_j, rel=BALANCE)
    assert U0 * np.sum(s["battery_current_a"] * s["dt_s"]) == pytest.approx(
        r.cell_energy_j, rel=BALANCE
    )
    # distance = integral of the (piecewise-linear) speed
    t = np.concatenate([[0.0], s["time_s"]])
    v = np.concatenate([[0.0], s["speed_mps"]])
    assert np.trapezoid(v, t) == pytest.approx(r.distance_m, rel=1e-12)
    assert s["distance_m"][-1] == r.distance_m


def test_constant_speed_run_reproduces_the_analytic_check(e2o):
    rows = {row["symbol"]: row["value"] for row in analytic_check(e2o)}
    r = simulate(e2o, const_trace(), settings(soc_thresholds=(), repeat=False))
    s = r.series
    np.testing.assert_allclose(s["battery_power_w"], rows["P_B"], rtol=HAND)
    np.testing.assert_allclose(s["battery_current_a"], rows["I_B"], rtol=HAND)
    np.testing.assert_allclose(s["motor_efficiency"], rows["eta_m"], rtol=HAND)
    assert r.charge_c == pytest.approx(rows["I_B"] * 3600.0, rel=1e-12)
    assert r.final_soc == pytest.approx(rows["SOC"], rel=1e-12)
    assert r.distance_m / 1000 == pytest.approx(50.0, rel=1e-12)


# --------------------------------------------------------------------------- SOC thresholds


def test_threshold_crossing_at_constant_power_idle_plus_auxiliary(e2o):
    # standstill with 3 kW of auxiliaries: the current is constant, t = Q_thr / I exactly
    t = np.arange(0.0, 3601.0)
    trace = Trace(t, np.zeros(t.size), name="idle")
    r = simulate(e2o, trace, settings(params=StepParams(auxiliary_w=3000.0), keep_series=False))
    i = eq13(3000.0)
    thr = {th.label: th for th in r.thresholds}
    assert thr["80"].time_s == pytest.approx(0.8 * Q_N / i, rel=CROSSING)
    assert thr["100"].time_s == pytest.approx(Q_N / i, rel=CROSSING)
    assert r.duration_s == pytest.approx(Q_N / i, rel=CROSSING)
    assert r.final_soc == pytest.approx(0.0, abs=1e-9)
    assert r.stop_reason == "lowest SOC threshold"


def test_threshold_crossing_at_constant_speed_by_hand(e2o_const):
    p_b = 350.0 + road_load_50() * V50 / 0.98 / 0.9
    i = eq13(p_b)
    r = simulate(e2o_const, const_trace(), settings(keep_series=False))
    for th in r.thresholds:
        t_exact = (1.0 - th.soc) * Q_N / i
        assert th.time_s == pytest.approx(t_exact, rel=CROSSING)
        assert th.distance_m == pytest.approx(V50 * t_exact, rel=CROSSING)
        assert th.lap == math.floor(t_exact / 3600.0) + 1
    assert r.range_km["80"] == pytest.approx(V50 * 0.8 * Q_N / i / 1000.0, rel=CROSSING)
    assert r.energy_wh_per_km() == pytest.approx(
        r.terminal_energy_j / 3600.0 / (r.distance_m / 1000.0), rel=HAND
    )
    assert r.terminal_energy_j == pytest.approx(p_b * r.duration_s, rel=1e-9)


def test_threshold_at_or_above_the_initial_soc_is_met_at_the_start(e2o):
    half = e2o.with_(battery=replace(e2o.battery, initial_soc=0.5))
    r = simulate(half, const_trace(duration=600.0), settings(soc_thresholds=(0.6, 0.4)))
    thr = {th.label: th for th in r.thresholds}
    assert thr["40"].distance_m == 0.0  # 0.6 is above the starting 0.5
    assert thr["60"].distance_m > 0.0


# --------------------------------------------------------------------------- stops


STOPS = [
    ({"max_distance_m": 12345.6}, "distance_m", 12345.6, "distance"),
    ({"max_time_s": 1500.5}, "duration_s", 1500.5, "time"),
    ({"max_laps": 2}, "duration_s", 2 * 1180.0, "2 laps"),
]


@pytest.mark.parametrize(("stop", "attr", "value", "reason"), STOPS)
def test_distance_time_laps_stops_with_soc_thresholds_pending(e2o, stop, attr, value, reason):
    r = simulate(e2o, nedc_trace(), settings(keep_series=False, **stop))
    assert getattr(r, attr) == pytest.approx(value, rel=1e-12)
    assert r.stop_reason.startswith(reason)
    assert r.range_km == {"80": None, "100": None}  # not reached


@pytest.mark.parametrize(("stop", "attr", "value", "reason"), STOPS)
def test_distance_time_laps_stops_without_soc_thresholds(e2o, stop, attr, value, reason):
    """BUG: with no SOC thresholds ``_commit`` returns ``not pending`` == True on the first
    segment, so the run stops after lap 1 (1180 s) with stop_reason 'lowest SOC threshold'."""
    r = simulate(e2o, nedc_trace(), settings(soc_thresholds=(), keep_series=False, **stop))
    assert r.stop_reason.startswith(reason)
    assert getattr(r, attr) == pytest.approx(value, rel=1e-12)


def test_repeating_input_without_any_stop_is_an_input_error(e2o):
    """BUG (same root as above): with no SOC threshold and no distance/time/laps stop a
    repeating run has no end; today it silently stops after its first segment instead.
    (Once that is fixed, this guard keeps it from looping to max_steps.)"""
    with pytest.raises(InputError):
        simulate(e2o, nedc_trace(), settings(soc_thresholds=(), keep_series=False))


def test_one_pass_without_repeat_ends_with_the_input(e2o):
    r = simulate(e2o, nedc_trace(), settings(repeat=False, keep_series=False))
    assert r.duration_s == 1180.0
    assert r.laps == 1.0
    assert r.stop_reason == "end of input"


def test_unreachable_soc_stop_raises_instead_of_looping(e2o):
    t = np.arange(0.0, 61.0)
    idle = Trace(t, np.zeros(t.size), name="idle")
    with pytest.raises(InputError, match="never be reached") as e:
        simulate(e2o, idle, settings(params=StepParams(auxiliary_w=0.0)))
    assert e.value.key == "stop.soc"


def test_input_without_duration_is_an_input_error(e2o):
    with pytest.raises(InputError, match="no duration"):
        simulate(e2o, Trace(np.array([0.0]), np.array([0.0])), settings())


@pytest.mark.parametrize("power_w", [None, 6000.0])
def test_follow_from_beyond_the_top_speed_starts_at_it(e2o_const, power_w):
    """A constant input beyond the top speed under ``follow``: the car starts at its top speed.

    (A probe: from above the motor's speed limit every end speed of the first step was over
    it, and the walk stopped the car dead in one second, then drove off from rest.) With the
    power to hold it the car stays at the top speed exactly; with 6 kW it slows to where its
    power meets the road load, never below, and never over the speed limit.
    """
    veh = e2o_const
    if power_w is not None:
        veh = veh.with_(motor=replace(veh.motor, power_max_w=power_w))
    v_top = veh.top_speed_from_motor_mps
    r = simulate(veh, const_trace(1.2 * v_top, 600.0), settings(trace_miss="follow", repeat=False))
    s = r.series
    assert s is not None
    assert r.flags["over_speed_steps"] == 0
    assert s["speed_mps"].max() <= v_top
    if power_w is None:
        np.testing.assert_array_equal(s["speed_mps"], v_top)
    else:
        v = s["speed_mps"]
        assert v[0] > 0.99 * v_top  # not a dead stop
        assert np.all(np.diff(v) <= 0.0)  # slowing down monotonically to its cruising speed
        assert v[-1] > 0.5 * v_top


def test_only_the_priced_limits_carry_the_ignore_note(e2o):
    """'[trace miss: ignored]' on torque/speed/pack-power events, not on a full pack (a probe)."""
    down = settings(params=StepParams(slope_pct=-6.0, auxiliary_w=350.0), repeat=False)
    r = simulate(e2o, const_trace(V50, 60.0), down)
    full = [e for e in r.events if e.kind == "full_pack"]
    assert full  # downhill from SOC 1: the pack is full at once
    assert all("trace miss" not in e.message for e in full)
    r = simulate(e2o, const_trace(1.3 * e2o.top_speed_from_motor_mps, 10.0), settings(repeat=False))
    (over,) = [e for e in r.events if e.kind == "over_speed"]
    assert over.message.endswith(" [trace miss: ignored]")
