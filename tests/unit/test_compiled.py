"""The step kernel (evsim.sim.kernel), the only implementation of the model, checked against it.

Every column of the kernel is checked, over random vehicles covering every
branch (efficiency map, uniform or not, with and without a recuperation map;
loss model; constant efficiency; regen share, fade, torque, power and envelope
limits; battery resistance up to the power limit; slopes, payload, auxiliary
load; standstill, accelerating, braking and over-speed steps), against the
model's definitions evaluated here: force sums, P = F v, the gearbox in the
direction of the flow, recuperation within its limits, eq. (13) as the quadratic
it solves, the map by scipy's own interpolation. Hand calculations at the
paper's points are in test_engine.py and test_check.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from evsim.model.components import EfficiencyMap, LossModel, Regen, Vehicle
from evsim.sim.engine import run_steps
from evsim.sim.kernel import FLOAT_COLUMNS

#: Relative tolerance of each relation: a few roundings of float64 apart (the kernel and
#: numpy may order operations differently, and libm's atan, cos, sin differ from numpy's in
#: the last bit).
RTOL = 1e-10


def _steps(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = rng.uniform(0.0, 36.0, n + 1)
    v[rng.random(n + 1) < 0.2] = 0.0  # standstill and starts/stops
    dt = rng.choice([0.1, 0.5, 1.0, 2.0], n)
    return v[:-1].copy(), v[1:].copy(), dt


def _vehicle(base: Vehicle, rng: np.random.Generator, case: int) -> Vehicle:
    mo = base.motor
    kind = case % 5
    if kind == 0:  # the e2o's own (uniform) map
        motor = mo
    elif kind == 1:  # a non-uniform grid, with a recuperation map
        m = mo.efficiency_map
        assert m is not None
        keep_n = np.unique(
            np.r_[0, rng.choice(m.speed_rpm.size, 20, replace=False), m.speed_rpm.size - 1]
        )
        keep_t = np.unique(
            np.r_[0, rng.choice(m.torque_nm.size, 15, replace=False), m.torque_nm.size - 1]
        )
        table = m.efficiency[np.ix_(keep_n, keep_t)]
        motor = replace(
            mo,
            efficiency_map=EfficiencyMap(
                m.speed_rpm[keep_n],
                m.torque_nm[keep_t],
                table,
                regen_efficiency=np.clip(table - 0.03, 0.0, 1.0),
            ),
        )
    elif kind == 2:
        motor = replace(
            mo,
            efficiency_map=None,
            loss_model=LossModel(2.0, 0.5, 1e-7, 150.0, mo.base_speed_rpm),
        )
    else:
        motor = replace(mo, efficiency_map=None, constant_efficiency=float(rng.uniform(0.7, 0.95)))
    regen = Regen(
        fraction=float(rng.choice([0.0, rng.uniform(0.3, 1.0), 1.0])),
        max_torque_nm=float(rng.choice([math.inf, rng.uniform(5, 40)])),
        max_power_w=float(rng.choice([math.inf, rng.uniform(2e3, 2e4)])),
        fade_speed_kmh=float(rng.choice([0.0, rng.uniform(2, 15)])),
        limit_to_envelope=bool(rng.random() < 0.5),
    )
    ch = replace(
        base.chassis,
        mass_kg=float(rng.uniform(700, 1800)),
        rotating_mass_in_inertia=bool(rng.random() < 0.5),
        rotating_mass_factor=float(rng.uniform(1.0, 1.2)),
    )
    ty = replace(base.tyres, f_r1=float(rng.uniform(0, 0.005)), f_r4=float(rng.uniform(0, 0.003)))
    ba = replace(
        base.battery,
        resistance_ohm=float(rng.choice([0.0, rng.uniform(0.01, 0.3), 3.0])),
    )
    env = replace(base.environment, wind_mps=float(rng.uniform(-5, 5)))
    gb = replace(base.gearbox, ratio=float(rng.uniform(6, 12)))
    return replace(
        base,
        motor=motor,
        regen=regen,
        chassis=ch,
        tyres=ty,
        battery=ba,
        environment=env,
        gearbox=gb,
    )


def _check_step_model(veh, v0, v1, dt, slope, payload, aux) -> None:
    """Every column of the kernel against the model's definitions, evaluated here in numpy.

    Not a second copy of the kernel: each relation is checked on the kernel's own
    columns (the force sum, P = F v, the gearbox in the direction of the flow, the
    recuperation limits, eq. (13) as the quadratic it solves, ...), and the map
    against scipy's independent interpolation.
    """
    k, rows, _ = run_steps(veh, v0, v1, dt, slope, payload, aux)
    # step-major: step i's floats side by side in row i, the named columns are its columns
    assert rows.shape == (v0.size, len(FLOAT_COLUMNS))
    assert all(np.shares_memory(k[c], rows) for c in FLOAT_COLUMNS)
    ch, ty, gb, mo, ba, rg, env = (
        veh.chassis,
        veh.tyres,
        veh.gearbox,
        veh.motor,
        veh.battery,
        veh.regen,
        veh.environment,
    )
    close = lambda a, b, what: np.testing.assert_allclose(a, b, rtol=RTOL, atol=1e-9, err_msg=what)  # noqa: E731
    s = np.broadcast_to(np.asarray(slope, dtype=float), v0.shape)
    m = ch.mass_kg + payload
    v, a = 0.5 * (v0 + v1), (v1 - v0) / dt
    moving = v > 0
    close(k["speed_mean_mps"], v, "v")
    close(k["acceleration_mps2"], a, "a")
    close(k["mass_kg"], m, "m")
    theta = np.arctan(s / 100.0)
    # road load, eqs. (1)-(4), grade, inertia
    v_air = v + env.wind_mps
    aero = 0.5 * env.air_density_kgpm3 * ch.frontal_area_m2 * ch.drag_coefficient * v_air**2
    close(k["force_aero_n"], np.where(moving, aero * np.sign(v_air), 0.0), "aero")
    x = v / (100 / 3.6)
    close(k["rolling_coefficient"], ty.f_r0 + ty.f_r1 * x + ty.f_r4 * x**4, "f_r")
    g = env.gravity_mps2
    close(
        k["force_rolling_n"], m * g * k["rolling_coefficient"] * np.cos(theta) * np.sign(v), "F_R"
    )
    close(k["force_bearing_n"], m * g * ty.k_b * np.sign(v), "F_B")
    close(k["force_grade_n"], np.where(moving, m * g * np.sin(theta), 0.0), "grade")
    lam = ch.rotating_mass_factor if ch.rotating_mass_in_inertia else 1.0
    close(k["force_inertia_n"], lam * m * a, "inertia")
    f = sum(k[c] for c in ("force_aero_n", "force_rolling_n", "force_bearing_n", "force_grade_n"))
    close(k["force_shaft_n"], f + k["force_inertia_n"], "force sum")
    p_wheel = k["force_shaft_n"] * v
    close(k["shaft_power_w"], p_wheel, "P_S = F v")
    close(k["shaft_torque_nm"], k["force_shaft_n"] * ty.diameter_m / 2, "M_S = F r")
    close(k["shaft_speed_rpm"], 60 * v / (np.pi * ty.diameter_m), "n_s")
    n_m = k["shaft_speed_rpm"] * gb.ratio
    close(k["motor_speed_rpm"], n_m, "n_m")
    omega = n_m * np.pi / 30
    # the torque envelope: T0, then P/omega, none past n_max
    with np.errstate(divide="ignore"):
        env_t = np.where(
            n_m <= mo.speed_max_rpm, np.minimum(mo.torque_max_nm, mo.power_max_w / omega), 0.0
        )
    close(k["motor_torque_max_nm"], env_t, "envelope")
    # power flow: the motor's power is the wheel's plus the friction brakes' plus the gearbox's loss
    p_m, p_brake, gb_loss = k["motor_mech_power_w"], k["brake_power_w"], k["gearbox_loss_w"]
    close(p_m, p_wheel + p_brake + gb_loss, "P_m = P_S + P_brake + loss_gb")
    braking = p_wheel < 0
    assert np.all(p_brake[~braking] == 0), "friction brakes only when braking"
    assert np.all(p_brake >= -1e-9), "friction brakes dissipate"
    p_drive = p_m - gb_loss  # what the gearbox passes at the wheel
    eta_g = gb.efficiency
    close(
        gb_loss,
        np.where(p_drive >= 0, p_drive * (1 / eta_g - 1), -p_drive * (1 - eta_g)),
        "gearbox",
    )
    # recuperation: at most the offered share, within the power and torque limits
    share = np.full(v.shape, rg.fraction)
    if rg.fade_speed_kmh > 0:
        share = share * np.clip(v / (rg.fade_speed_kmh / 3.6), 0, 1)
    recup = -np.minimum(p_m, 0.0)
    assert np.all(recup[braking] <= share[braking] * -p_wheel[braking] * eta_g * (1 + 1e-12) + 1e-9)
    assert np.all(recup <= rg.max_power_w * (1 + 1e-12) + 1e-9)
    t_cap = (
        np.minimum(rg.max_torque_nm, env_t)
        if rg.limit_to_envelope
        else np.full(v.shape, rg.max_torque_nm)
    )
    with np.errstate(invalid="ignore"):
        lim = np.where(np.isfinite(t_cap), t_cap * omega, np.inf)
    assert np.all(recup <= lim * (1 + 1e-12) + 1e-9), "recuperation torque limit"
    # a full pack (eq. 14 from the kernel's own currents) takes no more charge: a step that
    # would fill it past its upper limit ends exactly there, a step that starts full takes none
    q_end = np.cumsum(k["battery_current_a"] * dt)
    soc = ba.initial_soc - np.r_[0.0, q_end[:-1]] / ba.capacity_c
    soc_end = ba.initial_soc - q_end / ba.capacity_c
    full = k["full_pack"]
    assert np.all(soc_end <= ba.soc_max * (1 + 1e-12)), "SOC never above its upper limit"
    np.testing.assert_allclose(soc_end[full], ba.soc_max, rtol=1e-9, err_msg="fills to the limit")
    at_limit = soc >= ba.soc_max
    close(k["battery_power_w"][full & at_limit], 0.0, "a full pack takes no charge")
    charging = aux + k["motor_elec_power_w"] < 0
    assert np.all(full[charging & at_limit]), "every charging step of a full pack is flagged"
    assert not k["charge_limited"].any(), "no charge-limit table here"
    close(k["recuperation_curtailed_w"][~full], 0.0, "nothing curtailed below the limit")
    uncapped = braking & ~full & (recup < np.minimum(rg.max_power_w, lim) * (1 - 1e-9))
    close(recup[uncapped], (share * -p_wheel * eta_g)[uncapped], "recuperation takes its share")
    with np.errstate(divide="ignore", invalid="ignore"):
        close(k["motor_torque_nm"], np.where(omega > 0, p_m / omega, 0.0), "M_m = P_m / omega")
    # efficiency, independently: constant, scipy's bilinear interpolation of the map, loss model
    eta = k["motor_efficiency"]
    cut = k["full_pack"] | k["charge_limited"]
    t_abs, n_abs = np.abs(k["motor_torque_nm"]), np.abs(n_m)
    if mo.constant_efficiency is not None:
        ref = np.full(v.shape, mo.constant_efficiency)
    elif mo.efficiency_map is not None:
        mp = mo.efficiency_map
        pts = np.c_[
            np.clip(n_abs, mp.speed_rpm[0], mp.speed_rpm[-1]),
            np.clip(t_abs, mp.torque_nm[0], mp.torque_nm[-1]),
        ]
        regen_tab = mp.regen_efficiency if mp.regen_efficiency is not None else mp.efficiency
        ref = np.where(
            p_m < 0,
            RegularGridInterpolator((mp.speed_rpm, mp.torque_nm), regen_tab)(pts),
            RegularGridInterpolator((mp.speed_rpm, mp.torque_nm), mp.efficiency)(pts),
        )
        outside = (n_abs > mp.speed_rpm[-1]) | (t_abs > mp.torque_nm[-1])
        want = outside & moving
        assert np.array_equal(k["outside_map"][~cut], want[~cut]), "outside the map"
    else:
        lm = mo.loss_model
        w = n_abs * np.pi / 30
        loss = lm.copper_w_per_nm2 * (t_abs * np.maximum(1, n_abs / lm.base_speed_rpm)) ** 2
        loss = loss + lm.iron_w_per_radps * w + lm.windage_w_per_radps3 * w**3 + lm.constant_w
        ref = t_abs * w / (t_abs * w + loss)
    # (curtailed recuperation keeps the efficiency read at the uncurtailed point: kernel docstring)
    curtailed = k["full_pack"] | k["charge_limited"]
    close(eta[~curtailed], np.where(moving, ref, 0.0)[~curtailed], "efficiency")
    with np.errstate(divide="ignore", invalid="ignore"):
        p_el = np.where(p_m >= 0, p_m / np.where(eta > 0, eta, 1.0), p_m * eta)
    close(k["motor_elec_power_w"], np.where(moving, p_el, 0.0), "eq. (12)")
    close(k["motor_loss_w"], k["motor_elec_power_w"] - p_m, "motor loss")
    # battery: eq. (13) as the quadratic it solves, at most the pack's limit U0^2/(4R)
    u0, r = ba.open_circuit_voltage_v, ba.resistance_ohm
    demand = aux + k["motor_elec_power_w"]
    p_max = u0 * u0 / (4 * r) if r > 0 else np.inf
    close(k["battery_power_w"], np.minimum(demand, p_max), "P_B")
    close(k["battery_unmet_w"], demand - k["battery_power_w"], "unmet")
    assert np.array_equal(k["over_battery"], demand > p_max)
    i = k["battery_current_a"]
    close(u0 * i - r * i * i, k["battery_power_w"], "U0 I - R I^2 = P_B")
    if r > 0:
        assert np.all(i <= u0 / (2 * r) * (1 + 1e-12)), "the smaller root"
    close(k["battery_voltage_v"], u0 - r * i, "U = U0 - R I")
    close(k["battery_loss_w"], r * i * i, "R I^2")
    close(k["cell_power_w"], u0 * i, "U0 I")
    # flags and modes
    over_t = (k["motor_torque_nm"] > env_t * (1 + 1e-12)) & (p_m > 0)
    assert np.array_equal(k["over_torque"], over_t)
    peak = 60 * np.maximum(v0, v1) / (np.pi * ty.diameter_m) * gb.ratio
    assert np.array_equal(k["over_speed"], peak > mo.speed_max_rpm * (1 + 1e-12))
    assert np.array_equal(k["limited"], k["over_torque"] | k["over_speed"] | k["over_battery"])
    want = np.where(
        ~moving, 0, np.where(k["limited"], 4, np.where(~braking, 1, np.where(p_m < 0, 2, 3)))
    )
    assert np.array_equal(k["mode"], want)


@pytest.mark.parametrize("case", range(40))
def test_the_kernel_is_the_model(e2o, case):
    rng = np.random.default_rng(1000 + case)
    veh = _vehicle(e2o, rng, case)
    v0, v1, dt = _steps(rng, 400)
    slope = rng.choice([0.0, 3.0, -4.0, 12.0], v0.size)  # per step, as a grade column
    aux = float(rng.uniform(0, 3000))
    _check_step_model(veh, v0, v1, dt, slope, float(rng.uniform(0, 300)), aux)
    _check_step_model(veh, v0, v1, dt, float(rng.uniform(-8, 8)), 0.0, 0.0)  # a constant slope


def test_every_branch_is_exercised(e2o):
    """The random cases above reach the limits they are meant to test."""
    seen = dict.fromkeys(("over_torque", "over_speed", "over_battery", "outside_map"), False)
    modes: set[int] = set()
    for case in range(40):
        rng = np.random.default_rng(1000 + case)
        veh = _vehicle(e2o, rng, case)
        v0, v1, dt = _steps(rng, 400)
        slope = rng.choice([0.0, 3.0, -4.0, 12.0], v0.size)
        k, *_ = run_steps(veh, v0, v1, dt, slope, 0.0, 1000.0)
        for name in seen:
            seen[name] |= bool(k[name].any())
        modes |= set(np.unique(k["mode"]).tolist())
    assert all(seen.values()), seen
    assert modes == {0, 1, 2, 3, 4}


def test_the_paper_vehicle_on_a_cycle_is_the_model(e2o):
    from evsim.inputs.cycles import load_bundled

    c = load_bundled("nedc")
    v = c.speed_mps
    _check_step_model(
        e2o, v[:-1].copy(), v[1:].copy(), np.diff(c.time_s), 0.0, 0.0, e2o.auxiliary_w
    )


def test_inputs_of_any_layout_are_taken(e2o):
    """Read-only, strided and integer inputs give the same result as plain ones."""
    v = np.array([0.0, 5.0, 10.0, 10.0, 4.0, 0.0])
    v0, v1, dt = v[:-1].copy(), v[1:].copy(), np.ones(5)
    ref, *_ = run_steps(e2o, v0, v1, dt, 2.0, 0.0, 300.0)
    wide = np.repeat(v, 2)[::2]  # strided view
    ro = v1.copy()
    ro.flags.writeable = False
    got, *_ = run_steps(e2o, wide[:-1], ro, np.ones(5, dtype=int), np.full(5, 2.0), 0.0, 300.0)
    for name in ref:
        assert np.array_equal(ref[name], got[name]), name


def test_events_are_in_time_order_and_on_the_run_s_states(e2o):
    """segment_events' distance and SOC are the run's, interpolated at the event's time,
    and an over-speed start lies where the speed passes the top speed."""
    from evsim.inputs.cycles import load_bundled
    from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

    c = load_bundled("nedc")
    r = simulate(
        e2o,
        Trace(c.time_s, c.speed_mps, None, "nedc"),
        RunSettings(params=StepParams(auxiliary_w=300.0), soc_thresholds=(), repeat=False),
    )
    ev = r.events
    assert ev is r.events  # built once
    times = [e.time_s for e in ev]
    assert times == sorted(times)
    assert {e.kind for e in ev} >= {"mode", "over_speed", "over_speed_end"}
    s = r.series
    t_all = np.r_[0.0, s["time_s"]]
    d_all = np.r_[0.0, s["distance_m"]]
    soc_all = np.r_[1.0, s["soc"]]
    t = np.array(times)
    np.testing.assert_array_equal([e.distance_m for e in ev], np.interp(t, t_all, d_all))
    np.testing.assert_array_equal([e.soc for e in ev], np.interp(t, t_all, soc_all))
    v_all = np.r_[0.0, s["speed_mps"]]
    for e in ev:
        if e.kind == "over_speed":
            assert np.interp(e.time_s, t_all, v_all) == pytest.approx(
                r.trace["top_speed_mps"], rel=1e-12
            )


def test_partial_laps_from_checkpoints_equal_the_sums_from_the_start(e2o):
    """lap_sums' second pass (from a checkpoint) gives bit for bit the sequential sums."""
    import evsim.sim.kernel as C
    from evsim.inputs.cycles import load_bundled

    c = load_bundled("idc")
    v0, v1, dt = c.speed_mps[:-1].copy(), c.speed_mps[1:].copy(), np.diff(c.time_s)
    nv, m, every = 5, v0.size, 64
    veh = replace(e2o, chassis=replace(e2o.chassis, mass_kg=np.linspace(900, 1300, nv)[:, None]))
    pk = C.Packed(veh, nv)
    maps = (pk.speed_grid, pk.torque_grid, pk.table, pk.regen_table, pk.tables1, pk.tables2)
    loads = (np.zeros(0), False, np.zeros(nv), np.zeros(nv), np.full(nv, 300.0))
    zeros = np.zeros((C.N_CELL, nv))

    def sums(start, upto, init, first):
        return C.lap_sums(
            pk.params,
            *maps,
            v0,
            v1,
            dt,
            *loads,
            start,
            upto,
            init,
            np.full(nv, np.inf),  # inside a run: the pack below full (no state otherwise)
            first,
            every if first else 0,
            97,
        )

    cq, total, ck = sums(np.zeros(nv, dtype=np.int64), np.full(nv, m, dtype=np.int64), zeros, True)
    np.testing.assert_array_equal(cq[:, -1] > 0, True)  # the charge drawn by each step's end
    kk = np.array([0, 1, 64, 500, m - 1], dtype=np.int64)
    c = kk // every
    _, part, _ = sums(c * every, kk, np.ascontiguousarray(ck[:, np.arange(nv), c]), False)
    _, direct, _ = sums(np.zeros(nv, dtype=np.int64), kk, zeros, False)
    np.testing.assert_array_equal(part, direct)
    _, whole, _ = sums(np.zeros(nv, dtype=np.int64), np.full(nv, m, dtype=np.int64), zeros, False)
    np.testing.assert_array_equal(whole, total)  # blocks of 97 steps: the same sums


def test_the_same_code_runs_as_plain_python_for_debugging(e2o):
    """NUMBA_DISABLE_JIT=1 (documented for debugging) gives the compiled run's results."""
    import json
    import os
    import subprocess
    import sys

    from evsim.inputs.cycles import load_bundled
    from evsim.sim.engine import RunSettings, StepParams, Trace, simulate

    code = (
        "import json\n"
        "from evsim.inputs.cycles import load_bundled\n"
        "from evsim.sim.engine import RunSettings, StepParams, Trace, simulate\n"
        "from evsim.inputs.vehicle import load_vehicle\n"
        "veh = load_vehicle('e2o'); c = load_bundled('udds')\n"
        "r = simulate(veh, Trace(c.time_s, c.speed_mps, None, 'u'), RunSettings("
        "params=StepParams(auxiliary_w=300.0), soc_thresholds=(), repeat=False))\n"
        "print(json.dumps([r.energy_wh_per_km(), r.cell_energy_j, len(r.events)]))\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    wh, cell, n_events = json.loads(out.stdout)
    c = load_bundled("udds")
    r = simulate(
        e2o,
        Trace(c.time_s, c.speed_mps, None, "u"),
        RunSettings(params=StepParams(auxiliary_w=300.0), soc_thresholds=(), repeat=False),
    )
    assert wh == pytest.approx(r.energy_wh_per_km(), rel=1e-12)
    assert cell == pytest.approx(r.cell_energy_j, rel=1e-12)
    assert n_events == len(r.events)
