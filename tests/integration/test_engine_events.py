"""Engine invariants on every paper run, scheduled and state events, the trace-miss policies.

Tolerances:

* ``BALANCE`` 1e-9 relative: energy balance (issue 3's acceptance);
* ``EXACT_CUT`` 1e-9 absolute [m or s]: a scheduled event splits its step at the exact
  instant (only floating-point rounding of the cut remains);
* 1e-12 relative for distance = integral of speed (both are sums of the same trapezoids).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from evsim.errors import InputError
from evsim.inputs.cycles import load_bundled
from evsim.inputs.scenario import load_scenario
from evsim.pipeline import run_scenario
from evsim.sim.engine import (
    ENERGY_KINDS,
    MODE_NAMES,
    RunSettings,
    ScheduledEvent,
    StepParams,
    Trace,
    simulate,
)

BALANCE = 1e-9
EXACT_CUT = 1e-9
V50 = 50.0 / 3.6


def all_outcomes(sr):
    return [*sr.runs, *sr.variation_runs]


# --------------------------------------------------------------------------- invariants, every paper run


def test_paper_scenario_has_the_runs(paper_result):
    ids = [o.id for o in paper_result.runs]
    assert {"nedc", "idc", "japanese", "const50", "const81"} <= set(ids)
    assert len(paper_result.variation_runs) >= 10


def test_energy_balance_closes_on_every_paper_run(paper_result):
    for o in all_outcomes(paper_result):
        r, s = o.result, o.result.series
        u0 = o.vehicle.battery.open_circuit_voltage_v
        total = sum(r.totals_j[k] for k in ENERGY_KINDS)
        # cell energy = traction work + every loss + auxiliary - recovered, kind by kind
        assert total == pytest.approx(r.cell_energy_j, rel=BALANCE), o.id
        assert s["energy_cell_j"][-1] == pytest.approx(r.cell_energy_j, rel=BALANCE), o.id
        assert sum(s[f"energy_{k}_j"][-1] for k in ENERGY_KINDS) == pytest.approx(
            r.cell_energy_j, rel=BALANCE
        ), o.id
        # ... and equals U0 x integral of the current (coulomb counting)
        assert u0 * r.charge_c == pytest.approx(r.cell_energy_j, rel=BALANCE), o.id
        assert u0 * np.sum(s["battery_current_a"] * s["dt_s"]) == pytest.approx(
            r.cell_energy_j, rel=BALANCE
        ), o.id


def test_energy_balance_in_the_issues_form_on_every_paper_run(paper_result):
    """E_cell = traction (P_S > 0) + driveline and battery losses on the way there + aux
    - energy recovered at the motor shaft (wheel-side braking losses happen before it)."""
    for o in all_outcomes(paper_result):
        r, s = o.result, o.result.series
        dt = s["dt_s"]
        motoring = s["shaft_power_w"] > 0
        rhs = (
            r.traction_j
            + float(np.sum(s["gearbox_loss_w"][motoring] * dt[motoring]))
            + r.totals_j["motor"]
            + r.totals_j["battery"]
            + r.totals_j["aux"]
            + r.totals_j["unmet"]
            - r.recovered_j
        )
        assert rhs == pytest.approx(r.cell_energy_j, rel=BALANCE), o.id
        assert s["energy_traction_j"][-1] == pytest.approx(r.traction_j, rel=BALANCE)
        assert s["energy_recovered_j"][-1] == pytest.approx(r.recovered_j, rel=BALANCE)


def test_distance_is_the_integral_of_speed_on_every_paper_run(paper_result):
    for o in all_outcomes(paper_result):
        r, s = o.result, o.result.series
        t = np.concatenate([[0.0], s["time_s"]])
        v = np.concatenate([[o.cycle.speed_mps[0]], s["speed_mps"]])
        assert np.trapezoid(v, t) == pytest.approx(r.distance_m, rel=1e-12), o.id
        assert np.sum(s["speed_mean_mps"] * s["dt_s"]) == pytest.approx(r.distance_m, rel=1e-12)
        assert np.all(np.diff(s["distance_m"]) >= 0.0)


def test_kinetic_energy_term_is_the_change_of_kinetic_energy(paper_result):
    # sum of lambda m a v_mean dt over the steps = lambda m (v_end^2 - v_start^2) / 2 exactly
    for o in all_outcomes(paper_result):
        r, s = o.result, o.result.series
        lam = o.vehicle.chassis.rotating_mass_factor
        m = float(s["mass_kg"][-1])
        dke = 0.5 * lam * m * (s["speed_mps"][-1] ** 2 - o.cycle.speed_mps[0] ** 2)
        scale = float(np.sum(np.abs(s["force_inertia_n"] * s["speed_mean_mps"] * s["dt_s"])))
        assert abs(r.totals_j["kinetic"] - dke) <= BALANCE * max(scale, 1.0), o.id


def test_soc_threshold_events_on_const50_match_the_closed_form(paper_result):
    o = paper_result.outcome("const50")
    s = o.result.series
    i = float(s["battery_current_a"][0])
    assert np.allclose(s["battery_current_a"], i, rtol=1e-12, atol=0)  # constant current
    q_n = o.vehicle.battery.capacity_c
    for th in o.result.thresholds:
        t_exact = (1.0 - th.soc) * q_n / i
        assert th.time_s == pytest.approx(t_exact, rel=1e-6)
        assert th.distance_m == pytest.approx(V50 * t_exact, rel=1e-6)
    msgs = [e for e in o.result.events if e.kind == "soc_threshold"]
    assert [e.soc for e in msgs] == [0.2, 0.0]


# --------------------------------------------------------------------------- scheduled events


@pytest.fixture(scope="module")
def scheduled_run(e2o):
    t = np.arange(0.0, 601.0)
    trace = Trace(t, np.full(t.size, V50), name="c50")
    events = (
        ScheduledEvent("distance", 1234.5, {"slope_pct": 2.0}, "hill"),
        ScheduledEvent("time", 300.25, {"auxiliary_w": 1000.0}, "heater"),
        ScheduledEvent("lap", 2, {"payload_kg": 100.0}, "passenger"),
    )
    st = RunSettings(
        params=StepParams(auxiliary_w=350.0), soc_thresholds=(0.0,), max_laps=3, events=events
    )
    return simulate(e2o, trace, st)


def test_slope_change_at_a_distance_splits_the_step_exactly(scheduled_run):
    s = scheduled_run.series
    j = int(np.argmin(np.abs(s["distance_m"] - 1234.5)))
    assert abs(s["distance_m"][j] - 1234.5) < EXACT_CUT  # a step ends exactly at X
    assert s["time_s"][j] == pytest.approx(1234.5 / V50, abs=EXACT_CUT)
    assert s["slope_pct"][j] == 0.0
    assert s["slope_pct"][j + 1] == 2.0
    assert np.all(s["slope_pct"][: j + 1] == 0.0)
    assert np.all(s["slope_pct"][j + 1 :] == 2.0)
    ev = next(e for e in scheduled_run.events if e.kind == "scheduled" and "hill" in e.message)
    assert ev.distance_m == pytest.approx(1234.5, abs=EXACT_CUT)


def test_time_event_applies_at_its_exact_time(scheduled_run):
    s = scheduled_run.series
    j = int(np.argmin(np.abs(s["time_s"] - 300.25)))
    assert abs(s["time_s"][j] - 300.25) < EXACT_CUT
    assert s["auxiliary_w"][j] == 350.0
    assert s["auxiliary_w"][j + 1] == 1000.0
    ev = next(e for e in scheduled_run.events if "heater" in e.message)
    assert ev.time_s == 300.25
    assert ev.distance_m == pytest.approx(300.25 * V50, rel=1e-12)


def test_lap_event_applies_at_the_start_of_its_lap(scheduled_run):
    s = scheduled_run.series
    first_of_lap2 = int(np.flatnonzero(s["lap"] == 2)[0])
    assert s["time_s"][first_of_lap2 - 1] == 600.0
    assert s["mass_kg"][first_of_lap2 - 1] == 1000.0
    assert np.all(s["mass_kg"][first_of_lap2:] == 1100.0)
    ev = next(e for e in scheduled_run.events if "passenger" in e.message)
    assert ev.time_s == 600.0
    assert scheduled_run.stop_reason == "3 laps"
    assert scheduled_run.duration_s == 1800.0


def test_energy_balance_holds_across_scheduled_events(scheduled_run):
    r = scheduled_run
    assert sum(r.totals_j.values()) == pytest.approx(53.6 * r.charge_c, rel=BALANCE)
    t = np.concatenate([[0.0], r.series["time_s"]])
    v = np.concatenate([[V50], r.series["speed_mps"]])
    assert np.trapezoid(v, t) == pytest.approx(r.distance_m, rel=1e-12)


# --------------------------------------------------------------------------- mode-change events


def mode_events(r):
    return [e for e in r.events if e.kind == "mode"]


def test_mode_events_lie_between_the_steps_that_change(e2o):
    c = load_bundled("nedc")
    r = simulate(
        e2o,
        Trace(c.time_s, c.speed_mps, None, "nedc"),
        RunSettings(params=StepParams(auxiliary_w=350.0), soc_thresholds=(), repeat=False),
    )
    s = r.series
    mode = s["mode"].astype(int)
    changes = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    evs = mode_events(r)
    assert len(evs) == changes.size > 20
    t1 = s["time_s"]
    t0 = t1 - s["dt_s"]
    tmid = 0.5 * (t0 + t1)
    for e, cidx in zip(evs, changes, strict=True):
        assert e.message == f"{MODE_NAMES[mode[cidx - 1]]} -> {MODE_NAMES[mode[cidx]]}"
        assert tmid[cidx - 1] - 1e-9 <= e.time_s <= tmid[cidx] + 1e-9
        # distance and SOC at that instant, from the run's own states
        t_all = np.concatenate([[0.0], t1])
        assert e.distance_m == pytest.approx(
            float(np.interp(e.time_s, t_all, np.concatenate([[0.0], s["distance_m"]]))), abs=1e-9
        )
        assert e.soc == pytest.approx(
            float(np.interp(e.time_s, t_all, np.concatenate([[1.0], s["soc"]]))), abs=1e-12
        )


def test_smooth_motoring_to_recuperation_crossing_is_interpolated(e2o):
    # constant deceleration 0.3 m/s^2 from 22 m/s: the shaft power changes sign where the
    # road load equals lambda m |a| = 330 N (closed form below), not at a sample
    a = -0.3
    t = np.arange(0.0, 41.0)
    v = 22.0 + a * t
    r = simulate(
        e2o,
        Trace(t, v),
        RunSettings(params=StepParams(auxiliary_w=0.0), soc_thresholds=(), repeat=False),
    )

    def surplus(x: float) -> float:
        fr = 0.009 + 0.0015 * (x / 27.777777777777778) + 0.0012 * (x / 27.777777777777778) ** 4
        return 0.4248 * x * x + 9810.0 * fr + 49.05 - 1100.0 * abs(a)

    lo, hi = 10.0, 22.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if surplus(mid) < 0 else (lo, mid)
    t_cross = (22.0 - lo) / abs(a)  # about 5.0 s
    evs = [e for e in mode_events(r) if e.message == "motoring -> recuperation"]
    assert len(evs) == 1
    # linear interpolation of the power between step mid-points: error O(dt^2), 5.5 ms here; bound 0.02 s
    assert evs[0].time_s == pytest.approx(t_cross, abs=0.02)


@pytest.fixture(scope="module")
def stop_and_go(e2o):
    # rest 0-10 s, 0 -> 10 m/s by 20 s, cruise to 30 s, 10 -> 0 m/s by 40 s, rest to 50 s
    t = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    v = np.array([0.0, 0.0, 10.0, 10.0, 0.0, 0.0])
    return simulate(
        e2o,
        Trace(t, v),
        RunSettings(params=StepParams(auxiliary_w=350.0), soc_thresholds=(), repeat=False),
    )


def test_start_and_stop_are_located_where_the_speed_leaves_and_reaches_zero(stop_and_go):
    """BUG: the speed is linear, so the vehicle starts at exactly t = 10 s and stops at
    t = 40 s; the engine interpolates between step mid-points and reports 5 s and 45 s."""
    evs = {e.message: e for e in mode_events(stop_and_go)}
    assert evs["standstill -> motoring"].time_s == pytest.approx(10.0, abs=1e-9)
    assert evs["recuperation -> standstill"].time_s == pytest.approx(40.0, abs=1e-9)
    assert evs["recuperation -> standstill"].distance_m == pytest.approx(200.0, abs=1e-9)


def test_recuperation_starts_where_the_deceleration_starts(stop_and_go):
    """BUG: cruising at 10 m/s draws power until t = 30 s, where a -1 m/s^2 deceleration
    (lambda m a = -1100 N against 188 N of road load) begins: recuperation starts at 30 s.
    Interpolating the shaft power between the mid-points of a cruise and a braking step
    puts the event at 27.8 s, inside the cruise."""
    ev = next(e for e in mode_events(stop_and_go) if e.message == "motoring -> recuperation")
    assert ev.time_s == pytest.approx(30.0, abs=1e-9)


# --------------------------------------------------------------------------- trace-miss policies


@pytest.fixture(scope="module")
def nedc_follow(e2o):
    c = load_bundled("nedc")
    return simulate(
        e2o,
        Trace(c.time_s, c.speed_mps, None, "nedc"),
        RunSettings(
            trace_miss="follow",
            params=StepParams(auxiliary_w=350.0),
            soc_thresholds=(0.0,),
            repeat=False,
        ),
    )


def test_follow_never_exceeds_the_envelope_or_the_speed_limit(nedc_follow, e2o):
    s = nedc_follow.series
    v_top = e2o.top_speed_from_motor_mps
    assert not s["over_speed"].any()
    assert not s["over_torque"].any()
    assert not s["over_battery"].any()
    assert nedc_follow.flags["limited_steps"] == 0
    assert s["speed_mps"].max() <= v_top * (1 + 1e-9)
    drive = s["motor_torque_nm"] > 0
    assert np.all(s["motor_torque_nm"][drive] <= s["motor_torque_max_nm"][drive] * (1 + 1e-9))
    assert np.all(s["motor_speed_rpm"] <= e2o.motor.speed_max_rpm * (1 + 1e-9))


def test_follow_reports_the_deficits_of_nedc_beyond_81_kmh(nedc_follow, e2o):
    tr = nedc_follow.trace
    v_top_kmh = e2o.top_speed_from_motor_mps * 3.6  # 81.003 km/h
    assert tr["max_target_speed_mps"] * 3.6 == pytest.approx(120.0, rel=1e-12)
    # it holds its top speed while the target is 120 km/h: deficit 120 - 81 = 39 km/h
    # (0.1 km/h: resolution of the reachable-speed search)
    assert tr["max_speed_deficit_mps"] * 3.6 == pytest.approx(120.0 - v_top_kmh, abs=0.1)
    assert tr["distance_deficit_m"] > 0.0
    assert tr["time_out_of_tolerance_s"] > 0.0
    assert tr["distance_deficit_m"] == pytest.approx(
        nedc_follow.series["distance_target_m"][-1] - nedc_follow.distance_m, rel=1e-12
    )


def test_follow_falls_behind_and_catches_up(nedc_follow):
    s = nedc_follow.series
    kinds = [e.kind for e in nedc_follow.events if e.kind.startswith("trace_miss")]
    assert kinds
    assert kinds[0] == "trace_miss"
    assert kinds[-1] == "trace_miss_end"
    end = max(e.time_s for e in nedc_follow.events if e.kind == "trace_miss_end")
    after = s["time_s"] > end
    assert after.any()
    np.testing.assert_array_equal(s["speed_deficit_mps"][after], 0.0)  # back on the trace
    assert s["speed_mps"][-1] == s["speed_target_mps"][-1]
    # where it is on the trace, it is exactly on it; it only ever falls short, never overshoots
    assert np.all(s["speed_deficit_mps"] >= -1e-12)


def test_follow_scenario_summary_says_the_input_is_unreachable(tmp_path):
    p = tmp_path / "follow.toml"
    p.write_text(
        '[scenario]\nname = "follow"\n[vehicle]\npreset = "e2o"\n[stop]\nsoc = [0.0]\n'
        '[[runs]]\nid = "nedc"\ncycle = "nedc"\nrepeat = false\ntrace_miss = "follow"\n'
    )
    sr = run_scenario(load_scenario(p))
    summ = sr.runs[0].summary()
    assert summ["trace_miss_policy"] == "follow"
    assert summ["trace"]["reachable"] is False
    assert summ["trace"]["max_speed_deficit_kmh"] == pytest.approx(39.0, abs=0.1)
    assert summ["trace"]["distance_deficit_km"] > 0
    assert summ["trace"]["time_out_of_tolerance_s"] > 0
    assert any(e["kind"] == "trace_miss" for e in summ["events"])


def test_ignore_flags_over_speed_steps_and_the_summary_says_unreachable(paper_result):
    o = paper_result.outcome("nedc")
    s = o.result.series
    v_top = o.vehicle.top_speed_from_motor_mps
    summ = o.summary()
    assert summ["trace_miss_policy"] == "ignore"
    assert summ["trace"]["reachable"] is False
    assert summ["trace"]["max_target_speed_kmh"] == pytest.approx(120.0, rel=1e-12)
    assert o.result.flags["over_speed_steps"] > 0
    assert o.result.flags["over_speed_steps"] == int(s["over_speed"].sum())
    # every step whose mean speed is above the top speed is flagged; none that stays below it
    v1 = s["speed_mps"]
    v0 = 2.0 * s["speed_mean_mps"] - v1
    assert np.all(s["over_speed"][s["speed_mean_mps"] > v_top * (1 + 1e-9)])
    assert not np.any(s["over_speed"][np.maximum(v0, v1) <= v_top * (1 - 1e-9)])
    # ignore: the demanded speed is driven anyway (the paper's backward model)
    assert s["speed_mps"].max() * 3.6 == pytest.approx(120.0, rel=1e-12)
    assert summ["trace"]["max_speed_deficit_kmh"] == 0.0
    evs = [e for e in summ["events"] if e["kind"] == "over_speed"]
    assert evs
    assert all("ignored" in e["message"] for e in evs)


def test_reachable_inputs_say_so(paper_result):
    for rid in ("idc", "const50", "const81"):
        assert paper_result.outcome(rid).summary()["trace"]["reachable"] is True, rid
    assert math.isclose(
        paper_result.outcome("const81").result.trace["top_speed_mps"] * 3.6, 81.0, rel_tol=1e-3
    )


@pytest.mark.parametrize(
    "stop",
    [{"max_time_s": 1100.5, "soc_thresholds": (0.0,)}, {"soc_thresholds": (0.9,)}],
    ids=["time-stop", "soc-threshold"],
)
def test_follow_run_cut_inside_a_trace_miss_stays_consistent(e2o, stop):
    """BUG: NEDC's 1043-1142 s stretch is a trace miss for the e2o. When the run is cut
    there (a time stop at 1100.5 s, or SOC 0.9, reached at about 1101.7 s),
    ``_truncate_segment`` re-runs the last step and then overwrites its end speed
    (``out.v1[-1] = min(out.v1[-1], v_cut)``) without re-running the kernel, and
    ``_time_at_charge`` sizes the cut with a linearly interpolated speed instead of the
    follow logic. The series is then discontinuous (3e-4 m/s), distance != integral of
    speed (1e-8), the run ends 1 ms after its threshold and SOC undershoots it (2.7e-7)."""
    c = load_bundled("nedc")
    r = simulate(
        e2o,
        Trace(c.time_s, c.speed_mps, None, "nedc"),
        RunSettings(trace_miss="follow", params=StepParams(auxiliary_w=350.0), **stop),
    )
    s = r.series
    v1 = s["speed_mps"]
    v0 = 2.0 * s["speed_mean_mps"] - v1
    np.testing.assert_allclose(v0[1:], v1[:-1], rtol=0, atol=1e-9)  # speed is continuous
    t = np.concatenate([[0.0], s["time_s"]])
    assert np.trapezoid(np.concatenate([[0.0], v1]), t) == pytest.approx(r.distance_m, rel=1e-12)
    if "max_time_s" in stop:
        assert r.duration_s == 1100.5
    else:
        (th,) = r.thresholds
        assert r.final_soc == pytest.approx(0.9, abs=1e-9)
        assert th.time_s == pytest.approx(r.duration_s, rel=1e-12)
        assert th.distance_m == pytest.approx(r.distance_m, rel=1e-12)


@pytest.mark.parametrize(
    ("stop", "end_m"),
    [
        ({}, None),
        ({"max_distance_m": 120_000.0}, 120_000.0),
        ({"max_time_s": 8000.0}, 8000.0 * V50),
    ],
    ids=["soc-stop", "distance-stop", "time-stop"],
)
def test_a_distance_event_beyond_the_stop_does_not_carry_the_run_past_it(e2o, stop, end_m):
    """BUG: a distance event later in the same segment than the stop (SOC 0 at 128.5 km,
    or a 120 km / 8000 s stop, event at 130 km; one 50 km lap is one segment) is committed
    without ``_apply_limits``: the run drives on to 130 km and ends at SOC -0.011."""
    t = np.arange(0.0, 3601.0)
    r = simulate(
        e2o,
        Trace(t, np.full(t.size, V50), name="c50"),
        RunSettings(
            params=StepParams(auxiliary_w=350.0),
            events=(ScheduledEvent("distance", 130_000.0, {"slope_pct": 1.0}, "hill"),),
            **stop,
        ),
    )
    if end_m is None:
        assert r.final_soc == pytest.approx(0.0, abs=1e-9)
        assert r.distance_m == pytest.approx(r.range_km["100"] * 1000.0, rel=1e-12)
    else:
        assert r.distance_m == pytest.approx(end_m, rel=1e-12)
        assert r.final_soc > 0.0
    assert r.final_soc >= -1e-9  # never below an empty pack
    assert not [e for e in r.events if e.kind == "scheduled"]  # 130 km is never reached


def _c50_run(e2o, events):
    t = np.arange(0.0, 601.0)
    return simulate(
        e2o,
        Trace(t, np.full(t.size, V50), name="c50"),
        RunSettings(params=StepParams(auxiliary_w=350.0), max_laps=2, events=events),
    )


def test_a_distance_event_at_0_km_applies_from_the_first_step(e2o):
    """BUG (probe): ``at_distance_km = 0`` was never applied (a segment cut only for an
    event beyond the distance reached), with a warning saying so; 0 km is reached at the
    start, as ``at_time_s = 0`` is, and both runs are the same run."""
    at_0_km = _c50_run(e2o, (ScheduledEvent("distance", 0.0, {"slope_pct": 2.0}, "hill"),))
    at_0_s = _c50_run(e2o, (ScheduledEvent("time", 0.0, {"slope_pct": 2.0}, "hill"),))
    assert np.all(at_0_km.series["slope_pct"] == 2.0)
    np.testing.assert_array_equal(at_0_km.series["energy_cell_j"], at_0_s.series["energy_cell_j"])
    (ev,) = [e for e in at_0_km.events if e.kind == "scheduled"]
    assert (ev.time_s, ev.distance_m) == (0.0, 0.0)


def test_two_distance_events_at_the_same_distance_both_apply_there(e2o):
    """BUG (probe): the second of two events at one distance was never applied (after the
    first cut the lap there, the run stood at that distance, not before it)."""
    both = (
        ScheduledEvent("distance", 1234.5, {"slope_pct": 2.0}, "hill"),
        ScheduledEvent("distance", 1234.5, {"payload_kg": 100.0}, "passenger"),
    )
    r = _c50_run(e2o, both)
    s = r.series
    j = int(np.argmin(np.abs(s["distance_m"] - 1234.5)))
    assert abs(s["distance_m"][j] - 1234.5) < EXACT_CUT
    assert (s["slope_pct"][j], s["mass_kg"][j]) == (0.0, 1000.0)
    assert np.all(s["slope_pct"][j + 1 :] == 2.0)
    assert np.all(s["mass_kg"][j + 1 :] == 1100.0)
    applied = [e for e in r.events if e.kind == "scheduled"]
    assert len(applied) == 2
    assert all(e.distance_m == pytest.approx(1234.5, abs=EXACT_CUT) for e in applied)


def test_a_run_of_too_many_short_laps_is_refused_after_the_first(e2o):
    """A 2 s lap to an empty pack is some 90,000 laps (a probe: 85 s and 1.8 GB of the walk,
    whose cost is per lap): projected from the first lap and refused, naming the limit; with
    a scheduled event (no projection) the walk itself stops at the limit."""
    t = np.array([0.0, 1.0, 2.0])
    blip = Trace(t, np.array([0.0, 1.0 / 3.6, 0.0]), name="blip")  # 1 km/h and back
    settings = RunSettings(params=StepParams(auxiliary_w=350.0), soc_thresholds=(0.2, 0.0))
    with pytest.raises(InputError, match=r"about [0-9.e+]+ laps of 2 s .* the limit is 20000 laps"):
        simulate(e2o, blip, settings)
    later = ScheduledEvent("time", 1e9, {"slope_pct": 1.0}, "never")
    small = replace(settings, events=(later,), max_walk_laps=500)
    with pytest.raises(InputError, match="stopped after 500 laps without reaching the stop"):
        simulate(e2o, blip, small)
    assert simulate(e2o, blip, replace(settings, max_laps=500)).stop_reason == "500 laps"
