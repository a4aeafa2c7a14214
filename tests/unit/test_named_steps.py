"""The named steps the long functions were split into (issue 12, item 4), each against a hand calculation.

Tolerances:

* ``HAND`` 1e-12 relative: a step against the closed form it computes;
* sequential sums (``_ChunkLap.fold``) and snapped bounds are exact: they
  exist to reproduce the engine's own bits.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest

from evsim.runs.claims import _gear_ratio, _japanese_is_jc08, _maker_range, _slope, check_claims
from evsim.sim.batch import SMALL_BATCH_CELLS, _ChunkLap, _workers_and_scheduler
from evsim.sim.engine import (
    RunSettings,
    StepParams,
    _run_segment,
    _split_cut_time,
    _State,
    _state_at,
    _step_current_a,
    _time_at_charge,
)
from evsim.studies.calibration import FreeParameter, _ScaledProblem
from evsim.studies.study import _VariantRows

HAND = 1e-12
V50 = 50.0 / 3.6


def _segment(veh, t, v):  # type: ignore[no-untyped-def]
    st = _State(params=StepParams(), soc=veh.battery.initial_soc)
    return st, _run_segment(
        veh, RunSettings(), st, np.asarray(t, float), np.asarray(v, float), None
    )


# --------------------------------------------------------------------------- engine


def test_split_cut_at_constant_speed_is_linear_in_charge(e2o):
    # at constant speed the sub-step has the step's own current I, so the cut is need / I
    st, seg = _segment(e2o, [0.0, 10.0], [V50, V50])
    current = float(seg.k["battery_current_a"][0])
    assert current > 0
    need = 0.3 * current * 10.0  # 3 s of the step's charge
    assert _split_cut_time(e2o, st, seg, 0, need) == pytest.approx(3.0, rel=HAND)
    assert _split_cut_time(e2o, st, seg, 0, 0.0) == 0.0  # nothing to draw: the step's start


def test_split_cut_from_rest_reaches_the_threshold(e2o):
    # from standstill the current grows with the sub-step (where a fixed point swaps between
    # two values): the bisection returns the bracket's upper end, which reaches the charge
    st, seg = _segment(e2o, [0.0, 10.0], [0.0, 10.0])
    q_step = float(seg.charge[0])
    need = 0.5 * q_step
    t_cut = _split_cut_time(e2o, st, seg, 0, need)
    assert 0.0 < t_cut < 10.0
    v_cut = 10.0 * t_cut / 10.0
    drawn = _step_current_a(e2o, 0.0, v_cut, t_cut, 0.0, st.params) * t_cut
    assert drawn >= need
    assert drawn == pytest.approx(need, rel=1e-9)


def test_time_at_charge_finds_the_step_of_the_crossing(e2o):
    # three steps at 50 km/h, 10 s each: a target a quarter into the second is crossed at 12.5 s
    st, seg = _segment(e2o, [0.0, 10.0, 20.0, 30.0], [V50] * 4)
    q = seg.charge
    q_target = float(q[0] + 0.25 * (q[1] - q[0]))
    t = np.array([0.0, 10.0, 20.0, 30.0])
    t_cut = _time_at_charge(e2o, RunSettings(), st, seg, q_target, t, np.full(4, V50), None)
    assert t_cut == pytest.approx(12.5, rel=HAND)


def test_state_at_interpolates_distance_and_soc(e2o):
    st, seg = _segment(e2o, [0.0, 10.0], [V50, V50])
    d, soc = _state_at(st, seg, 5.0)
    assert d == pytest.approx(V50 * 5.0, rel=HAND)
    assert soc == pytest.approx(0.5 * (st.soc + float(seg.soc[0])), rel=HAND)
    assert _state_at(st, seg, 10.0) == (float(seg.distance[0]), float(seg.soc[0]))


# --------------------------------------------------------------------------- batch


def _chunk(**fields):  # type: ignore[no-untyped-def]
    ch = object.__new__(_ChunkLap)
    ch.__dict__.update(fields)
    return ch


def test_fold_is_the_engines_sequential_sum():
    x = np.array([0.1, 1.0 / 3.0, 2.7, 1e-3])
    j = np.array([7, 0, -1, 12])
    expected = []
    for xi, ji in zip(x, j, strict=True):
        acc = 0.0
        for _ in range(max(ji, 0)):
            acc += xi
        expected.append(acc)
    assert _chunk(exact_folds=True).fold(x, j).tolist() == expected  # bit for bit
    # past 20 000 laps the fold is one product j x
    assert _chunk(exact_folds=False).fold(x, j).tolist() == pytest.approx(
        [0.7, 0.0, 0.0, 0.012], rel=HAND
    )


def test_laps_needed_hand_calculation():
    # q_max 5 C in a lap drawing 2 C net: 10 C is first reached in lap ceil((10 - 5)/2) = 3
    # (0-based); 4 C within the first lap; no net charge: never
    ch = _chunk(
        tol=np.zeros(3),
        q_max=np.array([5.0, 5.0, 5.0]),
        q_lap=np.array([2.0, 2.0, 0.0]),
        settings=RunSettings(repeat=True),
    )
    q_thr = np.array([10.0, 4.0, 10.0])
    assert ch.laps_needed(q_thr).tolist() == [3.0, 0.0, -1.0]
    ch.settings = RunSettings(repeat=False)  # one pass: only the first lap counts
    assert ch.laps_needed(q_thr).tolist() == [-1.0, 0.0, -1.0]


def test_workers_and_scheduler(monkeypatch):
    monkeypatch.delenv("EVSIM_DASK_SCHEDULER", raising=False)
    monkeypatch.setattr("evsim.sim.batch.os.cpu_count", lambda: 8)  # 3 workers, within the cores
    assert _workers_and_scheduler(SMALL_BATCH_CELLS - 1, None, None) == (1, None)
    assert _workers_and_scheduler(10, 3, None) == (3, None)
    assert _workers_and_scheduler(10, 0, None) == (1, None)
    monkeypatch.setenv("EVSIM_DASK_SCHEDULER", "tcp://host:8786")
    assert _workers_and_scheduler(10, 1, None) == (1, "tcp://host:8786")
    assert _workers_and_scheduler(10, 1, "tcp://other:1") == (1, "tcp://other:1")


# --------------------------------------------------------------------------- studies


def test_variant_rows_oat():
    paths = ["drivetrain.gear_ratio", "vehicle.mass_kg"]
    rows = _VariantRows.of_main(
        paths,
        {"drivetrain.gear_ratio": [7.5, None], "vehicle.mass_kg": [None, 1100.0]},
        ["oat", "oat"],
        ["drivetrain.gear_ratio = 7.5", "vehicle.mass_kg = 1100"],
        "oat",
    )
    assert rows.varied == ["drivetrain.gear_ratio", "vehicle.mass_kg"]
    rows.add(
        {"vehicle.mass_kg": 990.0}, "elasticity", "vehicle.mass_kg = 990", "vehicle.mass_kg", "-"
    )
    assert rows.cols == {
        "drivetrain.gear_ratio": [7.5, None, None],
        "vehicle.mass_kg": [None, 1100.0, 990.0],
    }
    assert (rows.roles[-1], rows.sides[-1]) == ("elasticity", "-")
    df = rows.label_frame(
        pl.DataFrame({"variant": [0, 1, 2], "range_80_km": [1.0, 2.0, 3.0]}), "s", "nedc"
    )
    assert df.columns == [
        "study",
        "run",
        "variant",
        "role",
        "label",
        "varied",
        "side",
        "range_80_km",
    ]
    assert df["side"].to_list() == ["", "", "-"]


def test_scaled_problem_units_and_snapping():
    pb = _ScaledProblem(None, [FreeParameter("a", 2.0, 6.0, 3.0)], [], "relative")  # type: ignore[arg-type]
    assert pb.to_unit(np.array([3.0])).tolist() == [0.25]
    # a hair inside a bound (1e-9 of the width) is the bound itself; outside is clipped
    assert pb.fitted_values(np.array([1.0 - 1e-10])).tolist() == [6.0]
    assert pb.fitted_values(np.array([5e-10])).tolist() == [2.0]
    assert pb.fitted_values(np.array([1.2])).tolist() == [6.0]
    assert pb.fitted_values(np.array([0.5])).tolist() == [4.0]


# --------------------------------------------------------------------------- claims


def _sr(variations=(), ranges=None):  # type: ignore[no-untyped-def]
    runs = [
        SimpleNamespace(id=rid, result=SimpleNamespace(range_km=r))
        for rid, r in (ranges or {}).items()
    ]
    return SimpleNamespace(variations=list(variations), runs=runs)


def _vars(param, nedc, idc):  # type: ignore[no-untyped-def]
    return [
        {"parameter": param, "run": "nedc", "change_pct": nedc},
        {"parameter": param, "run": "idc", "change_pct": idc},
    ]


def test_gear_ratio_claim():
    assert _gear_ratio(_sr(_vars("drivetrain.gear_ratio", 1.3, 2.1)))[0]["holds"] is True
    assert (
        _gear_ratio(_sr(_vars("drivetrain.gear_ratio", 2.1, 1.3)))[0]["holds"] is False
    )  # IDC's smaller
    assert _gear_ratio(_sr(_vars("drivetrain.gear_ratio", 1.0, -1.0)))[0]["holds"] is False
    assert _gear_ratio(_sr(_vars("drivetrain.gear_ratio", 1.3, 2.1)[:1])) == []  # IDC missing


def test_slope_claim_needs_a_fifth_on_both():
    c = _slope(_sr(_vars("road.slope_pct", -35.5, -39.6)))[0]
    assert c["holds"] is True
    assert c["evsim"] == "NEDC -35.5 %, IDC -39.6 %"
    assert _slope(_sr(_vars("road.slope_pct", -35.5, -19.9)))[0]["holds"] is False


def test_japanese_claim_with_the_papers_own_numbers():
    # JC08 at exactly the paper's ratios misses by 0; any 10-15 mode ratio off them misses more
    ranges = {
        "nedc": {"80": 64.04},
        "japanese": {"80": 76.27, "100": 95.11},
        "japanese_1015": {"80": 80.0, "100": 100.0},
    }
    assert _japanese_is_jc08(_sr(ranges=ranges))[0]["holds"] is True
    ranges["japanese"], ranges["japanese_1015"] = ranges["japanese_1015"], ranges["japanese"]
    assert _japanese_is_jc08(_sr(ranges=ranges))[0]["holds"] is False


def test_maker_range_claim_and_what_is_not_checkable():
    sr = _sr(_vars("drivetrain.gear_ratio", 1.3, 2.1), {"a": {"100": 84.4}, "b": {"100": 128.5}})
    c = _maker_range(sr)[0]
    assert c["holds"] is True
    assert c["evsim"] == "84.4-128.5 km at 100 % over 2 inputs"
    assert _maker_range(_sr(ranges={"a": {"100": 84.4}, "b": {"100": 110.0}}))[0]["holds"] is False
    # without the NEDC/IDC runs and the other variations, only these two claims can be checked
    assert [c["claim"][:20] for c in check_claims(sr)] == [
        "A higher gear ratio ",
        "Results are 'in clos",
    ]
