"""Physics that cannot happen is never a result (issue 16, item 4): the engine's own guards.

* Energy the pack could not deliver is never recovered: under ``ignore`` a
  vehicle cut at the pack's power limit U0^2/(4R) still follows the trace, and
  its braking used to return kinetic energy the pack never paid for (a
  1e300 kg car at -17,956 Wh/km). Over any input from rest to rest on a flat
  road the energy drawn is now >= 0, for masses from 1 kg to 1e300 kg.
* A map's efficiency of 0 is no data, never a lossless drive: a motoring point
  that reads 0 (beyond the envelope, under ``ignore``) is read at the nearest
  point of the envelope and flagged ``outside_map``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from evsim.errors import ScenarioError
from evsim.inputs.vehicle import MIN_EFFICIENCY, load_vehicle
from evsim.model.components import Regen, Vehicle
from evsim.physics.motor import EFFICIENCY_FLOOR, electrical_power_w
from evsim.sim.batch import run_batch
from evsim.sim.engine import RunResult, RunSettings, StepParams, Trace, run_steps, simulate

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_inputs"
#: the corpus's base vehicle: 53.6 V and 8 mOhm, a pack limit of 89.78 kW
SMALL = load_vehicle(CORPUS / "vehicles" / "ok.toml")
E2O = load_vehicle("e2o")
#: the energy balance, relative to the energy turned over (as tests/unit/test_properties.py)
BALANCE = 1e-9

FAST = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=60,
    print_blob=False,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow],
)


def heavy(veh: Vehicle, mass_kg: float, regen: float = 1.0) -> Vehicle:
    """``veh`` at ``mass_kg``, recuperating ``regen`` of its braking, from a pack at 90 % SOC
    (below full, so that braking may charge it)."""
    return replace(
        veh,
        chassis=replace(veh.chassis, mass_kg=mass_kg),
        regen=Regen(fraction=regen),
        battery=replace(veh.battery, initial_soc=0.9),
    )


def run(veh: Vehicle, trace: Trace, laps: float = 1.0, policy: str = "ignore") -> RunResult:
    s = RunSettings(
        trace_miss=policy,  # type: ignore[arg-type]
        params=StepParams(0.0, 0.0, veh.auxiliary_w),
        soc_thresholds=(0.0,),
        max_laps=laps,
        keep_series=False,
    )
    return simulate(veh, trace, s)


@st.composite
def rest_to_rest(draw: st.DrawFn) -> Trace:
    """A piecewise-linear trace from rest to rest, 1 s samples, with stops inside it."""
    n = draw(st.integers(2, 6))
    durations = draw(st.lists(st.integers(2, 40), min_size=n, max_size=n))
    speeds = draw(
        st.lists(st.sampled_from([0.0, 10.0, 30.0, 50.0, 90.0]), min_size=n - 1, max_size=n - 1)
    )
    knots_t = np.concatenate([[0.0], np.cumsum(durations)]).astype(float)
    knots_v = np.array([0.0, *speeds, 0.0]) / 3.6
    t = np.arange(0.0, knots_t[-1] + 0.5, 1.0)
    return Trace(t, np.interp(t, knots_t, knots_v), name="rest to rest")


def _balance_closes(r: RunResult) -> None:
    turnover = sum(abs(v) for v in r.totals_j.values()) + abs(r.cell_energy_j)
    assert abs(r.cell_energy_j - sum(r.totals_j.values())) <= BALANCE * turnover


@FAST
@given(
    exponent=st.floats(0.0, 300.0),
    trace=rest_to_rest(),
    base=st.sampled_from(["small", "e2o"]),
    regen=st.floats(0.0, 1.0),
    laps=st.sampled_from([1.0, 3.0]),
)
def test_no_vehicle_draws_less_than_nothing_from_rest_to_rest(
    exponent: float, trace: Trace, base: str, regen: float, laps: float
) -> None:
    veh = heavy(SMALL if base == "small" else E2O, 10.0**exponent, regen)
    r = run(veh, trace, laps)
    if r.distance_m == 0.0:  # a trace of stops only
        return
    # the invariant: terminal energy >= 0 (and the cell's, which adds the pack's losses)
    assert r.energy_wh_per_km() >= 0.0
    assert r.energy_wh_per_km("cell") >= 0.0
    assert math.isfinite(r.energy_wh_per_km())
    _balance_closes(r)


def test_a_1e300_kg_car_draws_the_pack_limit_for_as_long_as_it_accelerates_and_cruises() -> None:
    # the case: the corpus cycle (0 -> 20 km/h in 5 s, 10 s at 20 km/h, 5 s to rest)
    t = np.array([0.0, 5.0, 15.0, 20.0])
    v = np.array([0.0, 20.0, 20.0, 0.0]) / 3.6
    trace = Trace(np.arange(0.0, 21.0), np.interp(np.arange(0.0, 21.0), t, v), name="ok")
    r = run(heavy(SMALL, 1e300, regen=SMALL.regen.fraction), trace)
    # every moving step but braking demands more than the pack's limit U0^2/(4R): it draws
    # exactly that for 15 s, and braking pays back only energy it never had (it charges nothing)
    p_limit = 53.6**2 / (4 * 0.008)
    distance = (2.5 + 10.0 + 2.5) * 20 / 3.6
    assert abs(r.distance_m - distance) <= 1e-12 * distance
    expected = p_limit * 15.0 / 3600.0 / (distance / 1000.0)  # 4489.0 Wh/km
    assert abs(r.energy_wh_per_km() - expected) <= 1e-9 * expected
    assert r.flags["over_battery_steps"] == 15
    assert r.recovered_j > 0.0  # the motor recuperates; the energy goes to the debt
    _balance_closes(r)


def test_a_vehicle_within_the_limit_is_unchanged_by_the_debt() -> None:
    # the same cycle in 1000 kg: no step meets the limit, braking recovers as before,
    # and the unmet energy is exactly zero (nothing is owed, nothing paid back)
    t = np.arange(0.0, 21.0)
    v = np.interp(t, [0.0, 5.0, 15.0, 20.0], np.array([0.0, 20.0, 20.0, 0.0]) / 3.6)
    r = run(heavy(SMALL, 1000.0), Trace(t, v, name="ok"))
    assert r.flags["over_battery_steps"] == 0
    assert r.totals_j["unmet"] == 0.0
    assert r.recovered_j > 0.0


def test_the_debt_is_written_off_at_standstill_and_laps_agree() -> None:
    # a lap from rest to rest ends with its debt written off: each lap of three is the same
    t = np.arange(0.0, 21.0)
    v = np.interp(t, [0.0, 5.0, 15.0, 20.0], np.array([0.0, 20.0, 20.0, 0.0]) / 3.6)
    veh = heavy(SMALL, 1e5)
    one, three = run(veh, Trace(t, v, name="ok")), run(veh, Trace(t, v, name="ok"), laps=3.0)
    assert (
        abs(three.terminal_energy_j - 3 * one.terminal_energy_j) <= 1e-9 * three.terminal_energy_j
    )


# --------------------------------------------------------------------------- a map's 0 is no data

#: a map whose 60 N m row is 0 (beyond the corpus motor's 53 N m envelope): it passes the
#: reader (inside the envelope eta >= 0.8 * 7/30 at 53 N m), and under ``ignore`` a demand
#: beyond 60 N m reads eta = 0 there
ZERO_ROW_MAP = (
    "speed_rpm,torque_nm,efficiency\n"
    "0,0,0.70\n0,30,0.80\n0,60,0\n"
    "3500,0,0.70\n3500,30,0.80\n3500,60,0\n"
    "7000,0,0.70\n7000,30,0.80\n7000,60,0\n"
)


def _zero_row_vehicle(tmp_path: Path) -> Vehicle:
    (tmp_path / "zero_row.csv").write_text(ZERO_ROW_MAP, encoding="utf-8")
    text = (CORPUS / "vehicles" / "ok_map.toml").read_text(encoding="utf-8")
    text = text.replace('map = "../maps/ok.csv"', 'map = "zero_row.csv"')
    (tmp_path / "v.toml").write_text(text, encoding="utf-8")
    return load_vehicle(tmp_path / "v.toml")


def test_a_map_zero_beyond_the_envelope_is_read_at_the_envelope_and_flagged(
    tmp_path: Path,
) -> None:
    veh = _zero_row_vehicle(tmp_path)
    # 0 -> 30 km/h in 1 s: far beyond the envelope (about 7 kN m at the wheel)
    k, *_ = run_steps(veh, np.array([0.0]), np.array([30 / 3.6]), np.array([1.0]), 0.0, 0.0, 0.0)
    assert k["over_torque"][0]
    assert k["motor_torque_nm"][0] > 60.0
    n = k["motor_speed_rpm"][0]
    t_env = min(53.0, 19015.0 / (n * math.pi / 30))  # the envelope at this speed
    eta_env = 0.8 * (60.0 - t_env) / 30.0  # bilinear between the 30 and 60 N m rows
    assert abs(k["motor_efficiency"][0] - eta_env) <= 1e-12
    assert k["outside_map"][0]
    p_mech = k["motor_mech_power_w"][0]
    assert abs(k["motor_elec_power_w"][0] - p_mech / eta_env) <= 1e-9 * p_mech / eta_env


def test_inside_the_map_the_zero_row_is_interpolated_as_before(tmp_path: Path) -> None:
    veh = _zero_row_vehicle(tmp_path)
    # a gentle step: about 20 N m, inside the envelope, between the rows 0 and 30 N m
    k, *_ = run_steps(veh, np.array([10.0]), np.array([10.2]), np.array([1.0]), 0.0, 0.0, 0.0)
    t = k["motor_torque_nm"][0]
    assert 0.0 < t < 30.0
    assert not k["outside_map"][0]
    assert abs(k["motor_efficiency"][0] - (0.7 + 0.1 * t / 30.0)) <= 1e-12


def test_a_zero_at_a_grid_point_inside_the_envelope_is_refused(tmp_path: Path) -> None:
    """docs/model.md: a map reading below 0.1 % anywhere inside the torque envelope is
    refused. A 0 at one grid point (3500 rpm, 30 N m) fell between the check's 40 x 40
    samples and passed (a probe: +72 % energy on a city cycle); the grid's own points
    inside the envelope are checked too, and the row is named."""
    holed = ZERO_ROW_MAP.replace("3500,30,0.80", "3500,30,0")
    (tmp_path / "zero_row.csv").write_text(holed, encoding="utf-8")
    text = (CORPUS / "vehicles" / "ok_map.toml").read_text(encoding="utf-8")
    (tmp_path / "v.toml").write_text(
        text.replace('map = "../maps/ok.csv"', 'map = "zero_row.csv"'), encoding="utf-8"
    )
    with pytest.raises(ScenarioError) as err:
        load_vehicle(tmp_path / "v.toml")
    msg = str(err.value)
    assert "zero_row.csv: row 6, column efficiency: efficiency 0 at speed_rpm = 3500" in msg
    assert "torque_nm = 30: inside the motor's envelope" in msg


def test_a_zero_row_at_0_rpm_beside_a_coarse_step_is_a_warning(tmp_path: Path) -> None:
    """0 at 0 rpm is no power and allowed; but with the next speed at half the motor's
    range every step below it is interpolated towards 0: a warning names it. The bundled
    maps (steps of 1-1.5 %) give none."""
    from evsim.analysis.plausibility import implausible_values

    coarse = ZERO_ROW_MAP.replace("0,0,0.70\n0,30,0.80\n", "0,0,0\n0,30,0\n")
    (tmp_path / "zero_row.csv").write_text(coarse, encoding="utf-8")
    text = (CORPUS / "vehicles" / "ok_map.toml").read_text(encoding="utf-8")
    (tmp_path / "v.toml").write_text(
        text.replace('map = "../maps/ok.csv"', 'map = "zero_row.csv"'), encoding="utf-8"
    )
    veh = load_vehicle(tmp_path / "v.toml")
    (line,) = [w for w in implausible_values(veh) if "reads 0 at 0 rpm" in w]
    share = 3500.0 / veh.motor.speed_max_rpm
    assert f"its next speed is 3500 rpm ({share:.0%} of speed_max_rpm)" in line
    for name in ("e2o", "bmw_i3_60ah"):
        assert not [w for w in implausible_values(load_vehicle(name)) if "reads 0 at 0" in w]


def test_an_efficiency_of_zero_is_never_priced_as_a_lossless_drive() -> None:
    assert EFFICIENCY_FLOOR == MIN_EFFICIENCY
    assert electrical_power_w(1000.0, 0.0) == 1000.0 / EFFICIENCY_FLOOR  # the dearest, 1 MW
    assert electrical_power_w(1000.0, 0.5) == 2000.0
    assert electrical_power_w(0.0, 0.0) == 0.0  # no shaft power costs nothing
    assert electrical_power_w(-1000.0, 0.0) == 0.0  # recuperation at eta 0 returns nothing


def test_the_batch_gives_a_battery_limited_variant_the_engines_honest_result() -> None:
    # the lap sums keep no debt: a 1e300 kg variant's lap seemed to draw no net charge
    # ("never reached"); it is handed to the engine and gets the engine's range
    t = np.arange(0.0, 21.0)
    v = np.interp(t, [0.0, 5.0, 15.0, 20.0], np.array([0.0, 20.0, 20.0, 0.0]) / 3.6)
    trace = Trace(t, v, name="ok")
    base = replace(SMALL, battery=replace(SMALL.battery, initial_soc=0.9))
    s = RunSettings(soc_thresholds=(0.8,), keep_series=False)
    df = run_batch({"vehicle.mass_kg": [1000.0, 1e300]}, trace, s, vehicle=base, workers=1)
    for row, mass in zip(df.iter_rows(named=True), (1000.0, 1e300), strict=True):
        r = simulate(heavy(base, mass, base.regen.fraction), trace, s)
        assert row["stop_reason"] == r.stop_reason == "lowest SOC threshold"
        expected = r.range_km["20"]
        assert expected is not None
        assert abs(row["range_20_km"] - expected) <= 1e-9 * expected  # SOC 0.8: 20 % drawn
    assert df["over_battery_steps"].to_list()[0] == 0
    assert df["over_battery_steps"].to_list()[1] > 0
