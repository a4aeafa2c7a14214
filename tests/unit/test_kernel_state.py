"""The step kernel with a pack whose state matters, HVAC and coast-down road load (issue 13).

Through :func:`evsim.sim.engine.run_steps` (and :func:`~evsim.sim.engine.simulate`
for the SOC thresholds): the SOC carried from step to step, OCV tables, a full
pack, charge-limit tables, measured and modelled HVAC, coast-down coefficients.
The vehicle is the bundled e2o with a constant 0.9 motor efficiency (every
number computable by hand), changed component by component.

Tolerances:

* ``HAND`` 1e-12 relative: the kernel against the same formula typed out here
  (eq. (13) in its cancellation-free form; the SOC integrated here from the
  kernel's own currents, in the kernel's order);
* ``BALANCE`` 1e-9 relative: the energy balance and the curtailed power moved to
  the brakes (sums of terms of opposite signs lose a few digits);
* ``CROSSING`` 1e-9 of the capacity: the charge drawn at a SOC threshold;
* exact equality where the kernel only adds or selects (the measured HVAC
  power, a zeroed battery power, results that must not depend on an input).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from evsim.model.components import Coastdown, HvacModel, Table1D, Table2D
from evsim.physics import hvac as hvac_mod
from evsim.sim.engine import (
    ENERGY_KINDS,
    RunSettings,
    StepParams,
    Trace,
    run_steps,
    simulate,
    step_energies_j,
)
from evsim.sim.kernel import FLOAT_COLUMNS

HAND = 1e-12
BALANCE = 1e-9
CROSSING = 1e-9
V50 = 50.0 / 3.6
AUX = 350.0
OCV_TABLE = Table1D(x=np.array([0.0, 0.2, 0.6, 1.0]), y=np.array([46.0, 50.0, 53.0, 55.0]))


@pytest.fixture(scope="module")
def e2o_const(e2o):
    """The e2o with a constant 0.9 motor-inverter efficiency."""
    return e2o.with_(motor=replace(e2o.motor, efficiency_map=None, constant_efficiency=0.9))


def with_battery(veh, **kw):  # type: ignore[no-untyped-def]
    return veh.with_(battery=replace(veh.battery, **kw))


def steps(veh, v, slope, *, aux=AUX, dt=1.0, **kw):  # type: ignore[no-untyped-def]
    """Constant-speed steps at ``v`` [m/s] (array or scalar) on ``slope`` [%] (array or scalar)."""
    v = np.array(np.broadcast_to(np.asarray(v, dtype=float), np.shape(slope) or (1,)))
    h = np.full(v.shape, float(dt))
    sl = np.array(np.broadcast_to(np.asarray(slope, dtype=float), v.shape))
    k, *_ = run_steps(veh, v, v.copy(), h, sl, 0.0, aux, **kw)
    return k


def soc_at_step_starts(veh, k, q0=0.0):  # type: ignore[no-untyped-def]
    """SOC_i = SOC_0 - (q0 + sum_{j<i} I_j dt_j) / Q_N (eq. 14), from the kernel's currents."""
    dq = k["battery_current_a"] * k["dt_s"]
    q = q0 + np.concatenate([[0.0], np.cumsum(dq)])
    return veh.battery.initial_soc - q / veh.battery.capacity_c


def eq13(p: float, u: float, r: float) -> float:
    """Eq. (13), cancellation-free: I = 2P / (U + sqrt(U^2 - 4 R P))."""
    return 2.0 * p / (u + math.sqrt(u * u - 4.0 * r * p))


# a downhill-uphill-downhill profile at 50 km/h: -6 % charges at about 4 kW, +3 % discharges
HILLS = np.concatenate([np.full(200, -6.0), np.full(30, 3.0), np.full(200, -6.0)])


# --------------------------------------------------------------------------- (a) q0


def test_constant_pack_results_do_not_depend_on_q0_below_a_full_pack(e2o_const):
    """The e2o starts full (SOC_0 = soc_max = 1): with more charge drawn before (q0) than the
    30 s downhill puts back (about 2.2 kC) the pack never fills and q0 changes nothing; with
    less, the pack is full from the step where it fills (from the first with q0 = 0)."""
    v, slope = np.full(60, V50), np.concatenate([np.full(30, -6.0), np.full(30, 2.0)])
    ref = steps(e2o_const, v, slope, q0=1e4)
    charged = -np.sum(ref["battery_current_a"][:30])  # [C] over the 1 s downhill steps
    assert 2000.0 < charged < 3000.0
    for q0 in (charged * 1.001, 3.6e5, 7.2e5):
        k = steps(e2o_const, v, slope, q0=q0)
        for name in FLOAT_COLUMNS:
            np.testing.assert_array_equal(k[name], ref[name], err_msg=name)
        assert not k["full_pack"].any()
    for q0, first_full in ((0.0, 0), (1000.0, 14)):  # 1000 C / 75 A: full from step 14
        full = steps(e2o_const, v, slope, q0=q0)
        flagged = np.flatnonzero(full["full_pack"])
        # the step that fills the pack is cut at the limit (flagged), the steps after take none
        assert flagged[0] == max(first_full - 1, 0) if q0 > 0 else flagged[0] == 0
        np.testing.assert_array_equal(full["full_pack"][first_full:30], True)
        assert full["battery_power_w"][first_full] == 0.0 != ref["battery_power_w"][first_full]
        q_end = q0 + np.cumsum(full["battery_current_a"])  # 1 s steps
        assert q_end.min() >= -1e-9 * e2o_const.battery.capacity_c  # never above SOC 1


def test_constant_pack_below_full_does_not_depend_on_q0(e2o_const):
    half = with_battery(e2o_const, initial_soc=0.5)
    ref = steps(half, np.full(40, V50), np.concatenate([np.full(20, -6.0), np.full(20, 2.0)]))
    for q0 in (-1e4, 0.0, 1e5):
        k = steps(
            half, np.full(40, V50), np.concatenate([np.full(20, -6.0), np.full(20, 2.0)]), q0=q0
        )
        for name in FLOAT_COLUMNS:
            np.testing.assert_array_equal(k[name], ref[name], err_msg=name)


# --------------------------------------------------------------------------- (b) OCV table


@pytest.mark.parametrize("q0", [0.0, 5e4])
def test_ocv_table_discharge_current_follows_the_soc_step_by_step(e2o_const, q0):
    """3 kW at standstill for 2 h in 10 s steps, SOC 0.9 -> about 0.6: the current rises as
    the OCV falls, each step eq. (13) at U_B0 = OCV(SOC at its start)."""
    veh = with_battery(e2o_const, initial_soc=0.9, ocv_table=OCV_TABLE)
    p, n = 3000.0, 720
    k = steps(veh, np.zeros(n), np.zeros(n), aux=p, dt=10.0, q0=q0)
    soc = soc_at_step_starts(veh, k, q0)[:-1]
    u = np.interp(soc, OCV_TABLE.x, OCV_TABLE.y)
    r = veh.battery.resistance_ohm
    np.testing.assert_allclose(k["battery_ocv_v"], u, rtol=HAND)
    np.testing.assert_allclose(k["battery_power_w"], p, rtol=HAND)
    expected = np.array([eq13(p, ui, r) for ui in u])
    np.testing.assert_allclose(k["battery_current_a"], expected, rtol=HAND)
    assert np.all(np.diff(k["battery_current_a"]) > 0.0)  # the OCV slope is never 0 here
    assert soc[-1] < 0.6 < soc[0]  # it crossed the 0.6 knot
    # the terminal voltage is U_B0 - R I
    np.testing.assert_allclose(k["battery_voltage_v"], u - r * expected, rtol=HAND)


# --------------------------------------------------------------------------- (c) full pack


def full_pack_run(veh, soc0, soc_max=1.0):  # type: ignore[no-untyped-def]
    veh = with_battery(veh, initial_soc=soc0, soc_max=soc_max)
    k = steps(veh, np.full(HILLS.size, V50), HILLS)
    # the same steps without any SOC limit: the charging the pack was asked to take
    free = steps(with_battery(veh, soc_max=10.0, initial_soc=0.5), np.full(HILLS.size, V50), HILLS)
    return veh, k, free


FULL_PACKS = [(1.0, 1.0), (1.0, 0.999), (0.95, 0.95), (0.95, 0.949)]  # (soc_max, SOC_0)


@pytest.mark.parametrize(("soc_max", "soc0"), FULL_PACKS)
def test_full_pack_flags_curtails_and_balances(e2o_const, soc_max, soc0):
    """A downhill run from a full (or nearly full) pack, then uphill and downhill again."""
    veh, k, free = full_pack_run(e2o_const, soc0, soc_max)
    soc = soc_at_step_starts(veh, k)
    at_limit = soc[:-1] >= veh.battery.soc_max
    charging = free["battery_power_w"] < 0.0
    fp = k["full_pack"]
    # flagged exactly: every charging step of a full pack, and the step whose charge would
    # carry the pack past soc_max (cut at the limit: it ends exactly at soc_max)
    overfill = soc[:-1] - free["battery_current_a"] * k["dt_s"] / veh.battery.capacity_c
    np.testing.assert_array_equal(fp, charging & (at_limit | (overfill > veh.battery.soc_max)))
    filling = fp & ~at_limit
    assert 1 <= filling.sum() <= 2  # one per downhill stretch that fills it
    np.testing.assert_allclose(soc[1:][filling], veh.battery.soc_max, rtol=1e-12)
    assert fp.sum() > 100  # most of both downhill stretches
    assert not k["charge_limited"].any()
    full = fp & at_limit
    np.testing.assert_array_equal(k["battery_power_w"][full], 0.0)
    np.testing.assert_array_equal(k["battery_current_a"][full], 0.0)
    # the curtailed recuperation goes to the friction brakes
    assert np.all(k["recuperation_curtailed_w"][fp] > 0.0)
    np.testing.assert_array_equal(k["recuperation_curtailed_w"][~fp], 0.0)
    np.testing.assert_allclose(
        k["brake_power_w"], free["brake_power_w"] + k["recuperation_curtailed_w"], rtol=BALANCE
    )
    # energy balance: the cells' energy is the sum of the kinds, step by step and in total
    e = step_energies_j(k)
    kinds = np.sum([e[name] for name in ENERGY_KINDS], axis=0)
    cell = k["cell_power_w"] * k["dt_s"]
    scale = np.sum([np.abs(e[name]) for name in ENERGY_KINDS], axis=0)
    np.testing.assert_array_less(np.abs(kinds - cell), BALANCE * scale)
    assert kinds.sum() == pytest.approx(cell.sum(), rel=BALANCE, abs=BALANCE * scale.sum())


@pytest.mark.parametrize(("soc_max", "soc0"), FULL_PACKS)
def test_full_pack_soc_never_above_soc_max(e2o_const, soc_max, soc0):
    """A step that would fill the pack past soc_max is cut at it: the SOC never exceeds it."""
    veh, k, _ = full_pack_run(e2o_const, soc0, soc_max)
    soc = soc_at_step_starts(veh, k)
    assert k["full_pack"].any()
    assert soc.max() <= veh.battery.soc_max * (1 + 1e-12)


def test_full_pack_limit_applies_to_a_constant_pack_started_below_full(e2o_const):
    """The e2o started at SOC 0.999 fills on the downhill and stops at SOC 1."""
    veh, k, _ = full_pack_run(e2o_const, 0.999)
    soc = soc_at_step_starts(veh, k)
    assert k["full_pack"].any()
    assert soc.max() <= 1.0 + 1e-12


# --------------------------------------------------------------------------- (d) charge limit

# largest charge power [W] over SOC (rows) and pack temperature [°C] (columns)
CHARGE_LIMIT = Table2D(
    x=np.array([0.0, 1.0]),
    y=np.array([0.0, 40.0]),
    z=np.array([[2000.0, 3000.0], [1000.0, 2000.0]]),
)


def charge_limit_w(soc: np.ndarray, temperature_c: np.ndarray) -> np.ndarray:
    """The bilinear table above, typed out: 2000 - 1000 soc + 25 T."""
    return 2000.0 - 1000.0 * soc + 1000.0 * temperature_c / 40.0


@pytest.mark.parametrize("with_ext", [False, True])
def test_charge_limit_table_caps_the_charging_power(e2o_const, with_ext):
    """Downhill at -6 % the pack is offered about 4 kW; the table allows 1.6-2.6 kW."""
    veh = with_battery(e2o_const, initial_soc=0.5, charge_limit=CHARGE_LIMIT, temperature_c=25.0)
    n = HILLS.size
    temp = np.full(n, 25.0)
    kw = {}
    if with_ext:  # per-step pack temperature 0 .. 40 °C
        temp = np.linspace(0.0, 40.0, n)
        kw["ext"] = np.ascontiguousarray(np.vstack([np.zeros(n), temp, np.full(n, 20.0)]))
    k = steps(veh, np.full(n, V50), HILLS, **kw)
    free = steps(with_battery(e2o_const, initial_soc=0.5), np.full(n, V50), HILLS)
    soc = soc_at_step_starts(veh, k)[:-1]
    limit = charge_limit_w(soc, temp)
    over = -free["battery_power_w"] > limit
    np.testing.assert_array_equal(k["charge_limited"], over)
    assert over.sum() >= 300  # both downhill stretches
    assert not k["full_pack"].any()
    np.testing.assert_allclose(-k["battery_power_w"][over], limit[over], rtol=BALANCE)
    assert np.all(-k["battery_power_w"] <= limit * (1 + BALANCE))
    np.testing.assert_array_equal(k["battery_power_w"][~over], free["battery_power_w"][~over])
    np.testing.assert_allclose(
        k["brake_power_w"], free["brake_power_w"] + k["recuperation_curtailed_w"], rtol=BALANCE
    )


# --------------------------------------------------------------------------- (e) HVAC

HVAC = HvacModel(
    heating_threshold_c=18.0,
    heating_w_per_k=200.0,
    heating_max_w=5000.0,
    cooling_threshold_c=24.0,
    cooling_w_per_k=100.0,
    cooling_max_w=2000.0,
)


def test_measured_hvac_adds_exactly_to_the_auxiliary_load(e2o_const):
    n = 6
    extra = np.array([0.0, 150.0, 1234.5, 3000.0, 0.25, 6000.0])
    ext = np.ascontiguousarray(np.vstack([extra, np.full(n, 25.0), np.full(n, 20.0)]))
    v = np.array([0.0, V50, V50, V50, 0.0, 5.0])
    k = steps(e2o_const, v, np.zeros(n), ext=ext)
    np.testing.assert_array_equal(k["auxiliary_w"], AUX + extra)
    np.testing.assert_array_equal(k["hvac_w"], extra)
    base = steps(e2o_const, v, np.zeros(n))
    # the drive is unchanged: the battery carries the extra load
    np.testing.assert_allclose(
        k["battery_power_w"], base["battery_power_w"] + extra, rtol=HAND, atol=1e-9
    )


def test_hvac_model_from_the_ambient_temperature(e2o_const):
    veh = e2o_const.with_(
        hvac_model=HVAC, environment=replace(e2o_const.environment, ambient_temperature_c=3.0)
    )
    # without per-step inputs: the vehicle's ambient, 3 °C: 15 K * 200 W/K = 3000 W
    k = steps(veh, np.array([0.0, V50]), np.zeros(2))
    expected = hvac_mod.hvac_power_w(3.0, 18.0, 200.0, 5000.0, 24.0, 100.0, 2000.0)
    assert expected == pytest.approx(3000.0, rel=HAND)
    np.testing.assert_array_equal(k["hvac_w"], expected)
    np.testing.assert_array_equal(k["auxiliary_w"], AUX + expected)
    # per-step ambient temperatures (and a measured extra load on top)
    amb = np.array([-30.0, 0.0, 17.0, 18.0, 21.0, 24.0, 30.0, 50.0])
    extra = np.array([0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ext = np.ascontiguousarray(np.vstack([extra, np.full(amb.size, 25.0), amb]))
    k = steps(veh, np.full(amb.size, V50), np.zeros(amb.size), ext=ext)
    model = np.array(
        [5000.0, 18 * 200.0, 200.0, 0.0, 0.0, 0.0, 6 * 100.0, 2000.0]
    )  # by hand: caps, both sides, the band
    np.testing.assert_allclose(k["hvac_w"], model + extra, rtol=HAND)
    np.testing.assert_allclose(k["auxiliary_w"], AUX + model + extra, rtol=HAND)
    np.testing.assert_array_equal(k["ambient_temperature_c"], amb)


def test_cold_base_load_grows_below_its_threshold_whatever_the_hvac(e2o_const):
    veh = e2o_const.with_(auxiliary_cold_w_per_k=8.0, auxiliary_cold_threshold_c=20.0)
    amb = np.array([-5.0, 0.0, 19.5, 20.0, 30.0])
    extra = np.array([0.0, 1000.0, 0.0, 0.0, 250.0])  # measured HVAC on top
    ext = np.ascontiguousarray(np.vstack([extra, np.full(amb.size, 25.0), amb]))
    v = np.array([0.0, V50, V50, 0.0, 5.0])
    k = steps(veh, v, np.zeros(amb.size), ext=ext)
    cold = np.array([25 * 8.0, 20 * 8.0, 0.5 * 8.0, 0.0, 0.0])  # by hand; none at or above 20 °C
    np.testing.assert_allclose(k["auxiliary_w"], AUX + extra + cold, rtol=HAND)
    np.testing.assert_array_equal(k["hvac_w"], extra)  # not HVAC: the base load's part
    # the vehicle's ambient without per-step inputs; 0 W/K (the default) adds nothing
    k = steps(
        veh.with_(environment=replace(veh.environment, ambient_temperature_c=10.0)), v, np.zeros(5)
    )
    np.testing.assert_allclose(k["auxiliary_w"], AUX + 80.0, rtol=HAND)
    np.testing.assert_array_equal(steps(e2o_const, v, np.zeros(5))["auxiliary_w"], AUX)


def test_wet_road_scales_the_rolling_coefficient_only_when_wet(e2o_const):
    v = np.array([0.0, 5.0, V50])
    ref = steps(e2o_const, v, np.zeros(3))
    dry = e2o_const.with_(tyres=replace(e2o_const.tyres, rolling_wet_factor=1.4))
    np.testing.assert_array_equal(
        steps(dry, v, np.zeros(3))["rolling_coefficient"], ref["rolling_coefficient"]
    )
    wet = dry.with_(environment=replace(dry.environment, road_wet=True))
    k = steps(wet, v, np.zeros(3))
    np.testing.assert_allclose(
        k["rolling_coefficient"], 1.4 * ref["rolling_coefficient"], rtol=HAND
    )
    np.testing.assert_allclose(k["force_rolling_n"], 1.4 * ref["force_rolling_n"], rtol=HAND)


# --------------------------------------------------------------------------- (f) coast-down


def test_coastdown_replaces_eqs_1_to_4(e2o_const):
    cd = Coastdown(a_n=150.0, b_n_per_mps=2.0, c_n_per_mps2=0.4)
    veh = e2o_const.with_(coastdown=cd)
    v = np.array([0.0, 5.0, V50, 30.0, V50, 20.0])
    slope = np.array([0.0, 0.0, 4.0, -3.0, 8.0, 0.0])
    k = steps(veh, v, slope)
    cos_t = np.cos(np.arctan(slope / 100.0))
    moving = v > 0
    np.testing.assert_allclose(
        k["force_rolling_n"], np.where(moving, (150.0 + 2.0 * v) * cos_t, 0.0), rtol=HAND
    )
    np.testing.assert_allclose(k["force_aero_n"], np.where(moving, 0.4 * v * v, 0.0), rtol=HAND)
    np.testing.assert_array_equal(k["force_bearing_n"], 0.0)
    np.testing.assert_array_equal(k["rolling_coefficient"], 0.0)
    # grade and inertia as without coast-down
    ref = steps(e2o_const, v, slope)
    np.testing.assert_allclose(k["force_grade_n"], ref["force_grade_n"], rtol=HAND)
    np.testing.assert_allclose(
        k["force_shaft_n"],
        k["force_rolling_n"] + k["force_aero_n"] + ref["force_grade_n"] + ref["force_inertia_n"],
        rtol=HAND,
    )
    # the coefficients are the whole road load: mass, tyre and air parameters do not enter it
    heavy = veh.with_(tyres=replace(veh.tyres, f_r0=0.05, k_b=0.02))
    np.testing.assert_array_equal(steps(heavy, v, slope)["force_rolling_n"], k["force_rolling_n"])


def test_air_density_and_rolling_factor_from_the_ambient_temperature(e2o_const):
    veh = e2o_const.with_(
        environment=replace(e2o_const.environment, air_density_from_temperature=True),
        tyres=replace(e2o_const.tyres, rolling_temperature_coefficient_per_k=0.008),
    )
    amb = np.array([0.0, 20.0, 25.0, -10.0])
    ext = np.ascontiguousarray(np.vstack([np.zeros(4), np.full(4, 25.0), amb]))
    k = steps(veh, np.full(4, V50), np.zeros(4), ext=ext)
    ref = steps(e2o_const, np.full(4, V50), np.zeros(4))  # 1.2 kg/m^3, no temperature factor
    rho = 101325.0 / (287.05 * (amb + 273.15))
    np.testing.assert_allclose(k["force_aero_n"], ref["force_aero_n"] * rho / 1.2, rtol=HAND)
    factor = np.exp(0.008 * (25.0 - amb))  # e^0.2 = 1.2214 at 0 °C, 1 at 25 °C
    np.testing.assert_allclose(
        k["rolling_coefficient"], ref["rolling_coefficient"] * factor, rtol=HAND
    )
    assert k["rolling_coefficient"][0] == pytest.approx(
        1.2214027581601699 * ref["rolling_coefficient"][0], rel=HAND
    )


# --------------------------------------------------------------------------- (g) thresholds


def test_soc_thresholds_inside_their_step_with_an_ocv_table(e2o_const):
    """Constant 50 km/h with 2 kW of measured HVAC (channels), 7 s samples, OCV table: each
    threshold's time is where the charge drawn (constant current inside a step) reaches it."""
    veh = with_battery(e2o_const, initial_soc=0.95, ocv_table=OCV_TABLE)
    t = np.arange(0.0, 20000.0, 7.0)
    ch = np.column_stack([np.full(t.size, 2000.0), np.full(t.size, 25.0), np.full(t.size, 5.0)])
    trace = Trace(t, np.full(t.size, V50), name="const+hvac", channels=ch)
    thresholds = (0.9, 0.7, 0.55, 0.5)
    settings = RunSettings(
        params=StepParams(auxiliary_w=AUX), soc_thresholds=thresholds, repeat=False
    )
    r = simulate(veh, trace, settings)
    s = r.series
    cap = veh.battery.capacity_c
    assert r.stop_reason == "lowest SOC threshold"
    np.testing.assert_array_equal(s["hvac_w"], 2000.0)
    # the current changes with the OCV step by step
    assert np.ptp(s["battery_current_a"][:-1]) > 1.0
    q_end = np.cumsum(s["battery_current_a"] * s["dt_s"])
    t_start = s["time_s"] - s["dt_s"]
    for th in r.thresholds:
        j = int(np.searchsorted(s["time_s"], th.time_s))
        q_before = q_end[j - 1] if j else 0.0
        q_at = q_before + s["battery_current_a"][j] * (th.time_s - t_start[j])
        assert t_start[j] <= th.time_s <= s["time_s"][j]
        assert q_at == pytest.approx((0.95 - th.soc) * cap, abs=CROSSING * cap), th.label
    # most thresholds fall strictly inside a step (7 s steps)
    inside = [th for th in r.thresholds if not np.isclose(th.time_s % 7.0, 0.0)]
    assert len(inside) >= 3
    assert r.charge_c == pytest.approx((0.95 - 0.5) * cap, abs=CROSSING * cap)
    assert r.final_soc == pytest.approx(0.5, abs=CROSSING)


# --------------------------------------------------------------------------- the paper


def test_paper_scenario_never_meets_a_full_pack_or_a_charge_limit(paper_result):
    """The e2o starts full, but its auxiliary load draws charge before the first braking step:
    neither limit may change the paper's runs (their outputs stay byte-identical)."""
    runs = paper_result.runs
    assert len(runs) >= 2
    for run in [*runs, *paper_result.variation_runs]:
        assert run.result.flags["full_pack_steps"] == 0, run.id
        assert run.result.flags["charge_limited_steps"] == 0, run.id
