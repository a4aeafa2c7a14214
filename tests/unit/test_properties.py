"""Physical invariants over random vehicles, random cycles and random slopes (hypothesis).

Every test is deterministic (``derandomize=True``, no example database) and
bounded in examples, so the file runs in well under a minute.

Properties and their tolerances:

* energy balance: the cell energy integrated from ``U_B0 * I`` equals the sum of
  every loss and store of :data:`evsim.sim.engine.ENERGY_KINDS`, per step and per
  run, to ``BALANCE`` = 1e-9 relative to the energy turned over (the sum of the
  magnitudes; the net can be near zero);
* SOC: it rises only in steps with a negative (charging) current, and the pack
  is charged only by recuperation;
* range falls with mass, slope, drag coefficient and frontal area and rises
  with battery capacity: strictly, for changes of a few per cent or more;
* a constant-speed input gives the same ranges however it is chunked (one long
  lap, two laps, finer steps, one single step), to ``CHUNKING`` = 1e-9 relative;
* identical inputs give identical results, bit for bit.

Why the range properties hold (and which inputs they need): with a constant
motor efficiency the battery current of a step is a non-decreasing function of
the wheel power, convex (drive costs ``1/eta`` per watt, recuperation returns
``eta``), so drag, frontal area and slope, which raise the wheel power in every
moving step, raise the charge drawn by every time; capacity only moves the
threshold. Mass also raises the inertia force while accelerating and lowers it
while braking; on roads that do not fall (slope >= 0) and inputs that start at
rest, the accelerating steps carry the higher marginal cost, so the charge
drawn by any time still rises with mass. Downhill inputs are left out of the
mass property for that reason (a car that accelerates downhill while
recuperating can gain charge from extra mass).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from evsim.errors import InputError
from evsim.inputs.vehicle import load_vehicle
from evsim.model.components import (
    Battery,
    Chassis,
    Environment,
    Gearbox,
    Motor,
    Regen,
    Tyres,
    Vehicle,
)
from evsim.sim.engine import (
    ENERGY_KINDS,
    RunResult,
    RunSettings,
    StepParams,
    Trace,
    simulate,
    step_energies_j,
)

BALANCE = 1e-9
CHUNKING = 1e-9

# No shrinking: a failure is reported with the example that found it, in seconds (shrinking
# a failing engine run can take Hypothesis's full five minutes per test). To get a minimal
# example locally, add Phase.shrink back.
FAST = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=40,
    print_blob=False,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FEWER = settings(FAST, max_examples=20)

E2O = load_vehicle("e2o")


# --------------------------------------------------------------------------- strategies


@st.composite
def vehicles(draw: st.DrawFn, *, constant_efficiency: bool = True) -> Vehicle:
    """A random but physical vehicle (SI); the e2o's map when not ``constant_efficiency``."""
    u = draw(st.floats(200.0, 400.0))
    mass = draw(st.floats(600.0, 3000.0))
    chassis = Chassis(
        mass_kg=mass,
        frontal_area_m2=draw(st.floats(1.5, 3.5)),
        drag_coefficient=draw(st.floats(0.2, 0.5)),
        rotating_mass_factor=draw(st.floats(1.0, 1.2)),
    )
    tyres = Tyres(
        "random",
        diameter_m=draw(st.floats(0.5, 0.8)),
        f_r0=draw(st.floats(0.005, 0.015)),
        f_r1=draw(st.floats(0.0, 0.003)),
        f_r4=draw(st.floats(0.0, 0.002)),
        k_b=draw(st.floats(0.0, 0.006)),
    )
    battery = Battery(
        open_circuit_voltage_v=u,
        # none, or up to 0.1 ohm: P_max = U^2 / 4R >= 100 kW, never clipped
        resistance_ohm=draw(st.one_of(st.just(0.0), st.floats(1e-4, 0.1))),
        capacity_ah=draw(st.floats(4.0, 20.0)),  # 1-8 kWh: thresholds within a few laps
    )
    if constant_efficiency:
        motor = Motor(
            # >= 0.15 N m/kg: every random car climbs the steepest random slope from rest
            torque_max_nm=mass * draw(st.floats(0.15, 0.3)),
            power_max_w=draw(st.floats(40e3, 150e3)),
            speed_max_rpm=draw(st.floats(8000.0, 14000.0)),
            constant_efficiency=draw(st.floats(0.7, 0.97)),
        )
        gearbox = Gearbox(draw(st.floats(5.0, 11.0)), draw(st.floats(0.9, 1.0)))
    else:  # the e2o drive: its map, envelope and gear, on a random body
        motor, gearbox = E2O.motor, E2O.gearbox
        tyres = E2O.tyres
    return Vehicle(
        name="random",
        chassis=chassis,
        tyres=tyres,
        gearbox=gearbox,
        motor=motor,
        battery=battery,
        auxiliary_w=draw(st.floats(0.0, 2000.0)),
        regen=Regen(fraction=draw(st.floats(0.0, 1.0))),
        environment=Environment(),
    )


@st.composite
def cycles(draw: st.DrawFn, *, max_kmh: float = 110.0, resample_s: float | None = 1.0) -> Trace:
    """A random piecewise-linear speed trace from rest to rest (like a drive cycle)."""
    n = draw(st.integers(3, 8))
    durations = draw(st.lists(st.floats(10.0, 120.0), min_size=n, max_size=n))
    speeds = draw(st.lists(st.floats(5.0, max_kmh), min_size=n - 1, max_size=n - 1))
    # corners on a 10 ms grid, so no two samples lie within float noise of each other
    # (samples femtoseconds apart are no drive cycle, and merge once laps shift the clock)
    knots_t = np.concatenate([[0.0], np.round(np.cumsum(durations), 2)])
    knots_v = np.array([0.0, *speeds, 0.0]) / 3.6
    if resample_s is None:
        return Trace(knots_t, knots_v, name="random")
    t = np.arange(0.0, knots_t[-1], resample_s)
    t = np.append(t, knots_t[-1]) if t[-1] < knots_t[-1] else t
    t = np.union1d(t, knots_t)  # keep every corner: the trace stays exactly piecewise linear
    return Trace(t, np.interp(t, knots_t, knots_v), name="random")


slopes = st.floats(-8.0, 8.0)  # downhill too: recuperation can then charge the pack
uphill = st.floats(0.0, 6.0)  # for ranges: a lap that recharges the pack has no range


def run(
    veh: Vehicle,
    trace: Trace,
    slope_pct: float = 0.0,
    *,
    soc: tuple[float, ...] = (0.2,),
    policy: str = "ignore",
    **kw: object,
) -> RunResult:
    s = RunSettings(
        trace_miss=policy,  # type: ignore[arg-type]
        params=StepParams(slope_pct, 0.0, veh.auxiliary_w),
        soc_thresholds=soc,
        **kw,  # type: ignore[arg-type]
    )
    return simulate(veh, trace, s)


def range_km(r: RunResult, label: str = "80") -> float:
    value = r.range_km[label]
    assert value is not None, f"threshold {label} not reached: stop {r.stop_reason}"
    return value


# --------------------------------------------------------------------------- energy balance


@FAST
@given(
    veh=vehicles(),
    trace=cycles(),
    slope=slopes,
    policy=st.sampled_from(["ignore", "follow"]),
)
def test_energy_balance_closes_per_step_and_per_run(
    veh: Vehicle, trace: Trace, slope: float, policy: str
) -> None:
    # three laps (or the lowest SOC threshold, whichever comes first)
    r = run(veh, trace, slope, soc=(0.0,), policy=policy, max_laps=3.0)
    turnover = sum(abs(v) for v in r.totals_j.values()) + abs(r.cell_energy_j)
    assert abs(r.cell_energy_j - sum(r.totals_j.values())) <= BALANCE * turnover
    # the cell energy is U_B0 times the charge drawn
    u0 = veh.battery.open_circuit_voltage_v
    assert abs(r.cell_energy_j - u0 * r.charge_c) <= BALANCE * turnover
    s = r.series
    assert s is not None
    assert abs(s["energy_cell_j"][-1] - r.cell_energy_j) <= BALANCE * turnover
    # per step: cell power x dt = the sum of the kinds
    kinds = step_energies_j(s)
    step_sum = sum(kinds[k] for k in ENERGY_KINDS)
    step_scale = sum(np.abs(kinds[k]) for k in ENERGY_KINDS) + np.abs(s["cell_power_w"] * s["dt_s"])
    assert np.all(np.abs(s["cell_power_w"] * s["dt_s"] - step_sum) <= BALANCE * step_scale + 1e-12)
    # distance is the integral of speed
    assert math.isclose(r.distance_m, float(np.sum(s["speed_mean_mps"] * s["dt_s"])), rel_tol=1e-9)


@FEWER
@given(veh=vehicles(constant_efficiency=False), trace=cycles(), slope=slopes)
def test_energy_balance_closes_with_the_e2o_map(veh: Vehicle, trace: Trace, slope: float) -> None:
    r = run(veh, trace, slope, soc=(0.0,), max_laps=2.0)
    turnover = sum(abs(v) for v in r.totals_j.values()) + abs(r.cell_energy_j)
    assert abs(r.cell_energy_j - sum(r.totals_j.values())) <= BALANCE * turnover


# --------------------------------------------------------------------------- SOC


@FAST
@given(
    veh=vehicles(),
    trace=cycles(),
    slope=slopes,
    policy=st.sampled_from(["ignore", "follow"]),
)
def test_soc_rises_only_in_recuperating_steps(
    veh: Vehicle, trace: Trace, slope: float, policy: str
) -> None:
    r = run(veh, trace, slope, soc=(0.0,), policy=policy, max_laps=3.0)
    s = r.series
    assert s is not None
    soc = np.concatenate([[veh.battery.initial_soc], s["soc"]])
    rise = np.diff(soc)
    current = s["battery_current_a"]
    assert np.all(rise[current > 0] <= 0.0), "SOC rose while discharging"
    assert np.all(current[rise > 0] < 0.0), "SOC rose without a charging current"
    # the pack is charged only by recuperation: a negative current needs a negative motor power
    assert np.all(s["motor_mech_power_w"][current < 0] < 0.0)
    if not np.any(current < 0):
        assert np.all(rise <= 0.0)


@FEWER
@given(veh=vehicles(), trace=cycles())
def test_without_recuperation_soc_never_rises(veh: Vehicle, trace: Trace) -> None:
    veh = veh.with_(regen=Regen(fraction=0.0))
    r = run(veh, trace, 0.0, soc=(0.0,), max_laps=2.0)
    s = r.series
    assert s is not None
    assert np.all(np.diff(np.concatenate([[1.0], s["soc"]])) <= 0.0)
    assert np.all(s["battery_current_a"] >= 0.0)


def test_a_threshold_crossed_in_a_step_that_starts_from_rest() -> None:
    """Found by ``test_range_falls_with_drag_coefficient``. From rest the charge of a split
    step grows as ``tau^2`` (its current is proportional to its length), so the fixed-point
    iteration ``tau = dq / I(tau)`` swaps between two values and the cut missed the
    threshold: a RuntimeError, exit 1. Here the threshold lies at 90 % of the first step's
    charge, so at ``tau = sqrt(0.9) * 10 s`` (drag adds a little)."""
    veh = Vehicle(
        name="start",
        chassis=Chassis(1000.0, 2.0, 0.3),
        tyres=Tyres("x", 0.6, 0.01, 0.0, 0.0, 0.0),
        gearbox=Gearbox(8.0, 0.95),
        motor=Motor(200.0, 50e3, 10e3, constant_efficiency=0.9),
        battery=Battery(300.0, 0.0, 1.0),
        auxiliary_w=0.0,
    )
    trace = Trace(np.array([0.0, 10.0, 100.0]), np.array([0.0, 10.0, 10.0]), name="start")
    first = simulate(veh, trace, RunSettings(soc_thresholds=(0.0,), max_laps=1.0, repeat=False))
    assert first.series is not None
    q_step = float(first.series["charge_drawn_c"][0])
    veh = veh.with_(battery=Battery(300.0, 0.0, 0.9 * q_step / 0.8 / 3600.0))
    r = run(veh, trace, 0.0)
    assert r.stop_reason == "lowest SOC threshold"
    assert math.isclose(r.final_soc, 0.2, rel_tol=0.0, abs_tol=1e-9)
    assert math.isclose(r.thresholds[0].time_s, math.sqrt(0.9) * 10.0, rel_tol=2e-3)


def test_samples_the_clock_cannot_tell_apart_are_an_input_error_not_nan() -> None:
    """Found by the balance property: two samples 1.4e-14 s apart at t = 120 s are distinct
    in lap 1, but once a lap shifts the clock (t + 375 s) they fall on the same float, the
    step has dt = 0 and its acceleration 0/0: NaN energies, silently. It must be an error."""
    t = np.union1d(np.arange(0.0, 376.0), [np.nextafter(120.0, 200.0)])
    v = np.interp(t, [0.0, 100.0, 300.0, 375.0], [0.0, 20.0, 20.0, 0.0])
    with pytest.raises(InputError, match="same instant"):
        simulate(E2O, Trace(t, v, name="close"), RunSettings(soc_thresholds=(0.2,)))


# --------------------------------------------------------------------------- range monotonicity


def _body(veh: Vehicle, **changes: float) -> Vehicle:
    return veh.with_(chassis=replace(veh.chassis, **changes))


factor = st.floats(1.03, 1.5)


@FEWER
@given(veh=vehicles(), trace=cycles(), slope=uphill, k=factor)
def test_range_falls_with_mass(veh: Vehicle, trace: Trace, slope: float, k: float) -> None:
    heavier = _body(veh, mass_kg=veh.chassis.mass_kg * k)
    assert range_km(run(heavier, trace, slope)) < range_km(run(veh, trace, slope))


@FEWER
@given(veh=vehicles(), trace=cycles(), slope=uphill, k=factor)
def test_range_falls_with_drag_coefficient(
    veh: Vehicle, trace: Trace, slope: float, k: float
) -> None:
    more = _body(veh, drag_coefficient=veh.chassis.drag_coefficient * k)
    assert range_km(run(more, trace, slope)) < range_km(run(veh, trace, slope))


@FEWER
@given(veh=vehicles(), trace=cycles(), slope=uphill, k=factor)
def test_range_falls_with_frontal_area(veh: Vehicle, trace: Trace, slope: float, k: float) -> None:
    more = _body(veh, frontal_area_m2=veh.chassis.frontal_area_m2 * k)
    assert range_km(run(more, trace, slope)) < range_km(run(veh, trace, slope))


@FEWER
@given(veh=vehicles(), trace=cycles(), slope=uphill, extra=st.floats(0.3, 4.0))
def test_range_falls_with_slope(veh: Vehicle, trace: Trace, slope: float, extra: float) -> None:
    assert range_km(run(veh, trace, slope + extra)) < range_km(run(veh, trace, slope))


@FEWER
@given(veh=vehicles(), trace=cycles(), slope=uphill, k=factor)
def test_range_rises_with_battery_capacity(
    veh: Vehicle, trace: Trace, slope: float, k: float
) -> None:
    bigger = veh.with_(battery=replace(veh.battery, capacity_ah=veh.battery.capacity_ah * k))
    assert range_km(run(bigger, trace, slope)) > range_km(run(veh, trace, slope))


@settings(FAST, max_examples=10)
@given(veh=vehicles(constant_efficiency=False), trace=cycles(max_kmh=80.0), slope=uphill)
def test_range_monotone_in_every_parameter_with_the_e2o_map(
    veh: Vehicle, trace: Trace, slope: float
) -> None:
    base = range_km(run(veh, trace, slope))
    ch = veh.chassis
    assert range_km(run(_body(veh, mass_kg=ch.mass_kg * 1.1), trace, slope)) < base
    assert (
        range_km(run(_body(veh, drag_coefficient=ch.drag_coefficient * 1.1), trace, slope)) < base
    )
    assert range_km(run(_body(veh, frontal_area_m2=ch.frontal_area_m2 * 1.1), trace, slope)) < base
    assert range_km(run(veh, trace, slope + 1.0)) < base
    bigger = veh.with_(battery=replace(veh.battery, capacity_ah=veh.battery.capacity_ah * 1.1))
    assert range_km(run(bigger, trace, slope)) > base


# --------------------------------------------------------------------------- chunking


def _constant(v_mps: float, duration_s: float, dt_s: float) -> Trace:
    t = np.arange(0.0, duration_s + dt_s / 2, dt_s)
    t[-1] = duration_s
    return Trace(t, np.full(t.size, v_mps), name="constant")


@FEWER
@given(
    veh=st.one_of(vehicles(), vehicles(constant_efficiency=False)),
    speed_kmh=st.floats(10.0, 80.0),
    slope=st.floats(0.0, 4.0),
    capacity_ah=st.floats(20.0, 60.0),
)
def test_a_constant_speed_input_gives_the_same_range_however_it_is_chunked(
    veh: Vehicle, speed_kmh: float, slope: float, capacity_ah: float
) -> None:
    # a pack that lasts hours: the thresholds fall anywhere, across lap ends too
    veh = veh.with_(
        battery=replace(veh.battery, capacity_ah=capacity_ah),
        auxiliary_w=max(veh.auxiliary_w, 300.0),
    )
    v = speed_kmh / 3.6
    chunkings = {
        "one 7200 s input": _constant(v, 7200.0, 1.0),
        "laps of 3600 s": _constant(v, 3600.0, 1.0),
        "dt 0.5 s": _constant(v, 7200.0, 0.5),
        "one single step": Trace(np.array([0.0, 7200.0]), np.array([v, v]), name="constant"),
    }
    ranges = {
        name: run(veh, trace, slope, soc=(0.5, 0.2), keep_series=False).range_km
        for name, trace in chunkings.items()
    }
    ref = ranges["one 7200 s input"]
    for name, got in ranges.items():
        for label in ("50", "80"):
            assert got[label] is not None
            assert math.isclose(got[label], ref[label], rel_tol=CHUNKING), (name, label)


def test_a_constant_speed_scenario_gives_the_same_range_however_it_is_written(tmp_path) -> None:
    """The same through the scenario format: duration, laps, distance, dt_s (the generators)."""
    from evsim.inputs.scenario import load_scenario
    from evsim.pipeline import run_scenario

    forms = {
        "one_2h": "constant = { speed_kmh = 50.0, duration_s = 7200.0 }",
        "two_1h_laps": "constant = { speed_kmh = 50.0, duration_s = 3600.0 }",
        "by_distance": "constant = { speed_kmh = 50.0, distance_km = 25.0 }",
        "fine_steps": "constant = { speed_kmh = 50.0, duration_s = 7200.0 }\ndt_s = 0.5",
    }
    runs = "".join(f'\n[[runs]]\nid = "{rid}"\n{body}\n' for rid, body in forms.items())
    path = tmp_path / "chunks.toml"
    path.write_text(f'[vehicle]\npreset = "e2o"\n\n[stop]\nsoc = [0.2, 0.0]\n{runs}', "utf-8")
    sr = run_scenario(load_scenario(path))
    ref = sr.runs[0].result.range_km
    for o in sr.runs:
        for label in ("80", "100"):
            assert math.isclose(o.result.range_km[label], ref[label], rel_tol=CHUNKING), o.id


# --------------------------------------------------------------------------- determinism


@settings(FAST, max_examples=10)
@given(veh=vehicles(), trace=cycles(), slope=uphill, policy=st.sampled_from(["ignore", "follow"]))
def test_identical_inputs_give_identical_results(
    veh: Vehicle, trace: Trace, slope: float, policy: str
) -> None:
    a = run(veh, trace, slope, soc=(0.5, 0.2), policy=policy)
    b = run(veh, trace, slope, soc=(0.5, 0.2), policy=policy)
    assert a.totals_j == b.totals_j
    assert (a.distance_m, a.duration_s, a.charge_c, a.n_steps) == (
        b.distance_m,
        b.duration_s,
        b.charge_c,
        b.n_steps,
    )
    assert a.range_km == b.range_km
    assert a.series is not None
    assert b.series is not None
    assert a.series.keys() == b.series.keys()
    for k in a.series:
        assert a.series[k].tobytes() == b.series[k].tobytes(), k
