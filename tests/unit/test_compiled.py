"""The compiled kernel (evsim.sim.kernel) against the reference numpy kernel (engine.step_kernel).

simulate runs the compiled one, the batch engine and the analytic check the
reference: they must be the same model. Every column is compared over random
vehicles covering every branch (efficiency map, uniform or not, with and
without a recuperation map; loss model; constant efficiency; regen blend,
fade, torque, power and envelope caps; battery resistance up to the power
limit; slopes, payload, auxiliary load; standstill, accelerating, braking and
over-speed steps).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from evsim.model.components import EfficiencyMap, LossModel, Regen, Vehicle
from evsim.sim.engine import run_steps, step_kernel

#: Relative tolerance between the kernels. The arithmetic follows the same order, so nearly
#: every value is bit-identical; libm and numpy's own transcendental functions (atan, cos,
#: sin, pow) may differ in the last bit.
RTOL = 1e-12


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
        keep_n = np.unique(np.r_[0, rng.choice(m.speed_rpm.size, 20, replace=False), -1])
        keep_t = np.unique(np.r_[0, rng.choice(m.torque_nm.size, 15, replace=False), -1])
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


def _compare(veh, v0, v1, dt, slope, payload, aux) -> None:
    ref = step_kernel(veh, v0, v1, dt, slope, payload, aux)
    got, rows, _ = run_steps(veh, v0, v1, dt, slope, payload, aux)
    assert list(got) == list(ref), "same columns in the same order"
    for name, r in ref.items():
        g = got[name]
        assert g.shape == r.shape, name
        if r.dtype.kind in "bi":
            assert np.array_equal(g, r), name
        else:
            np.testing.assert_allclose(g, r, rtol=RTOL, atol=1e-9, err_msg=name)
    assert rows.shape[1] == v0.size


@pytest.mark.parametrize("case", range(40))
def test_compiled_kernel_equals_the_reference(e2o, case):
    rng = np.random.default_rng(1000 + case)
    veh = _vehicle(e2o, rng, case)
    v0, v1, dt = _steps(rng, 400)
    slope = rng.choice([0.0, 3.0, -4.0, 12.0], v0.size)  # per step, as a grade column
    _compare(veh, v0, v1, dt, slope, float(rng.uniform(0, 300)), float(rng.uniform(0, 3000)))
    _compare(veh, v0, v1, dt, float(rng.uniform(-8, 8)), 0.0, 0.0)  # a constant slope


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


def test_paper_vehicle_on_a_cycle_agrees_to_rounding(e2o):
    """On the e2o and NEDC the kernels differ by rounding only (the v^4 of f_R4 is
    x*x*x*x compiled, numpy's vectorised pow in the reference): most columns are
    bit-identical, the rest within RTOL."""
    from evsim.inputs.cycles import load_bundled

    c = load_bundled("nedc")
    v = c.speed_mps
    v0, v1, dt = v[:-1].copy(), v[1:].copy(), np.diff(c.time_s)
    _compare(e2o, v0, v1, dt, 0.0, 0.0, e2o.auxiliary_w)
    ref = step_kernel(e2o, v0, v1, dt, 0.0, 0.0, e2o.auxiliary_w)
    got, *_ = run_steps(e2o, v0, v1, dt, 0.0, 0.0, e2o.auxiliary_w)
    same = np.mean([np.array_equal(got[name], r) for name, r in ref.items()])
    assert same > 0.5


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
    maps = (pk.speed_grid, pk.torque_grid, pk.table, pk.regen_table)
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
            first,
            every if first else 0,
            97,
        )

    dq, total, ck = sums(np.zeros(nv, dtype=np.int64), np.full(nv, m, dtype=np.int64), zeros, True)
    np.testing.assert_array_equal(dq.sum(axis=1) > 0, True)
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
