"""The paper reproduction, ``scenarios/paper_e2o.toml``, run once per session (conftest).

Issue 3's acceptance: the constant 50 and 81 km/h ranges of Table II within
0.5 % at 80 % and 100 %; the cycle rows shown beside the paper's with their
deviation; the ordering IDC > Japanese > NEDC; Table III's ten rows; the
claims; the results.json layout.
"""

from __future__ import annotations

import json
import math

import pytest

from evsim.runs.results import results_document

TABLE_RANGE = 5e-3  # issue 3: constant-speed ranges within 0.5 % of Table II

# PAPER.md Table II: run id -> (80 %, 100 %) [km]
TABLE_II = {
    "nedc": (64.04, 79.89),
    "idc": (82.92, 103.60),
    "japanese": (76.27, 95.11),
    "const50": (102.80, 128.50),
    "const81": (67.56, 84.46),
}
# PAPER.md Table III: (parameter path, run) -> (from, to, before, after) [-, -, km, km]
TABLE_III = {
    ("road.slope_pct", "nedc"): (0.0, 2.0, 64.04, 41.76),
    ("road.slope_pct", "idc"): (0.0, 2.0, 82.92, 51.61),
    ("vehicle.mass_kg", "nedc"): (1000.0, 1140.0, 64.04, 59.22),
    ("vehicle.mass_kg", "idc"): (1000.0, 1140.0, 82.92, 74.66),
    ("vehicle.drag_coefficient", "nedc"): (0.3, 0.26, 64.04, 67.6),
    ("vehicle.drag_coefficient", "idc"): (0.3, 0.26, 82.92, 83.85),
    ("vehicle.frontal_area_m2", "nedc"): (2.36, 2.25, 64.04, 64.78),
    ("vehicle.frontal_area_m2", "idc"): (2.36, 2.25, 82.92, 83.17),
    ("drivetrain.gear_ratio", "nedc"): (8.59, 10.5, 64.04, 64.74),
    ("drivetrain.gear_ratio", "idc"): (8.59, 10.5, 82.92, 87.53),
}


@pytest.fixture(scope="module")
def doc(paper_result):
    d = results_document(paper_result)
    json.dumps(d, allow_nan=False)  # must serialise as strict JSON
    return d


@pytest.fixture(scope="module")
def runs(doc):
    return {r["id"]: r for r in doc["runs"]}


# --------------------------------------------------------------------------- Table II


@pytest.mark.parametrize("run_id", ["const50", "const81"])
@pytest.mark.parametrize(("label", "col"), [("80", 0), ("100", 1)])
def test_table_ii_constant_speed_ranges_within_half_a_percent(runs, run_id, label, col):
    got = runs[run_id]["range_km"][label]
    assert got == pytest.approx(TABLE_II[run_id][col], rel=TABLE_RANGE)


@pytest.mark.parametrize("run_id", ["nedc", "idc", "japanese", "japanese_1015"])
def test_table_ii_cycle_rows_are_shown_beside_the_paper_with_deviation(runs, run_id):
    r = runs[run_id]
    paper = TABLE_II["japanese" if run_id.startswith("japanese") else run_id]
    assert r["reference_range_km"] == {"80": paper[0], "100": paper[1]}
    for label in ("80", "100"):
        got = r["range_km"][label]
        assert got is not None
        assert got > 0
        assert r["range_deviation_pct"][label] == pytest.approx(
            (got / r["reference_range_km"][label] - 1) * 100, rel=1e-12
        )
    assert r["range_km"]["100"] > r["range_km"]["80"]


def test_table_ii_ordering_idc_japanese_nedc(runs):
    for label in ("80", "100"):
        assert (
            runs["idc"]["range_km"][label]
            > runs["japanese"]["range_km"][label]
            > runs["nedc"]["range_km"][label]
        ), label


def test_ranges_80_and_100_come_from_one_run(paper_result):
    for o in paper_result.runs:
        thr = {t.label: t for t in o.result.thresholds}
        assert set(thr) == {"80", "100"}
        assert thr["80"].time_s < thr["100"].time_s == pytest.approx(o.result.duration_s)
        assert o.result.stop_reason == "lowest SOC threshold"
        assert o.result.final_soc == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------- Table III


def test_table_iii_has_all_ten_rows_with_the_papers_values(paper_result, runs):
    rows = {(v["parameter"], v["run"]): v for v in paper_result.variations}
    assert set(rows) == set(TABLE_III)
    for key, (frm, to, before, after) in TABLE_III.items():
        v = rows[key]
        assert (v["from"], v["to"]) == (frm, to), key
        assert (v["reference_before_km"], v["reference_after_km"]) == (before, after), key
        # the "before" of every row is the Table II run itself
        assert v["range_before_km"] == pytest.approx(runs[key[1]]["range_km"]["80"], rel=1e-12)
        assert v["range_after_km"] > 0
        assert v["change_pct"] == pytest.approx(
            (v["range_after_km"] / v["range_before_km"] - 1) * 100, rel=1e-12
        )


def test_table_iii_changes_go_the_papers_way(paper_result):
    for v in paper_result.variations:
        assert (v["change_pct"] > 0) == (v["reference_change_pct"] > 0), (v["parameter"], v["run"])


# --------------------------------------------------------------------------- claims


def test_claims_are_present_and_decided(doc):
    claims = doc["claims"]
    assert len(claims) >= 8
    for c in claims:
        assert set(c) >= {"claim", "paper", "evsim", "criterion", "holds"}
        assert isinstance(c["holds"], bool)
    text = " ".join(c["claim"] for c in claims)
    for topic in ("IDC", "Ordering", "gear ratio", "slope", "c_w", "mass", "120 km"):
        assert topic in text, topic
    ordering = next(c for c in claims if c["claim"].startswith("Ordering"))
    assert ordering["holds"] is True


# --------------------------------------------------------------------------- results.json


def test_results_document_has_the_keys_issue_3_lists(doc):
    assert set(doc) >= {"evsim_version", "scenario", "analytic_check", "runs"}
    assert isinstance(doc["evsim_version"], str)
    assert doc["evsim_version"]
    assert set(doc["scenario"]) >= {"name", "file", "sha256"}
    assert doc["scenario"]["name"] == "paper_e2o"
    assert doc["scenario"]["file"].endswith("paper_e2o.toml")
    assert len(doc["scenario"]["sha256"]) == 64
    ids = [r["id"] for r in doc["runs"]]
    assert {"nedc", "idc", "japanese", "const50", "const81"} <= set(ids)
    for r in doc["runs"]:
        assert set(r) >= {
            "id",
            "name",
            "input",
            "trace_miss_policy",
            "range_km",
            "reference_range_km",
            "energy_wh_per_km",
            "distance_km",
            "events",
        }
        assert set(r["range_km"]) == {"80", "100"}
        assert r["trace_miss_policy"] in ("ignore", "follow")
        assert r["energy_wh_per_km"] > 0
        assert r["distance_km"] == pytest.approx(r["range_km"]["100"], rel=1e-12)
        assert isinstance(r["events"], list)
        assert r["events"]
        for e in r["events"]:
            assert set(e) >= {"time_s", "distance_km", "soc", "kind", "level", "message"}


def test_results_document_analytic_check_is_the_check_json_form(doc):
    rows = doc["analytic_check"]
    assert [r["symbol"] for r in rows][:3] == ["F_L", "f_r", "F_R"]
    assert len(rows) == 21
    for r in rows:
        assert set(r) == {"symbol", "quantity", "unit", "value", "paper"}


# --------------------------------------------------------------------------- performance

M, LAM, G, I_GEAR, ETA_G, R_WHEEL = 1000.0, 1.1, 9.81, 8.59, 0.98, 0.2736
T0, P_MAX, N_MAX = 53.0, 19015.0, 6746.0


def _traction_n(v: float) -> float:
    """Wheel force at full torque, typed out: min(T0, P/omega) i eta_g / r (0 past n_max)."""
    n = 60.0 * v / (math.pi * 2 * R_WHEEL) * I_GEAR
    if n > N_MAX:
        return 0.0
    omega = n * math.pi / 30.0
    t = T0 if omega == 0 else min(T0, P_MAX / omega)
    return t * I_GEAR * ETA_G / R_WHEEL


def _resistance_n(v: float, slope_pct: float = 0.0) -> float:
    x = v / 27.777777777777778
    fr = 0.009 + 0.0015 * x + 0.0012 * x**4
    th = math.atan(slope_pct / 100.0)
    return 0.4248 * v * v + M * G * fr * math.cos(th) + M * G * 0.005 + M * G * math.sin(th)


def test_performance_top_speed_is_the_motor_speed_limit_on_the_flat(doc, paper_result):
    tops = {t["slope_pct"]: t for t in doc["performance"]["top_speed"]}
    v_lim = paper_result.vehicle.top_speed_from_motor_mps * 3.6
    assert tops[0.0]["top_speed_kmh"] == pytest.approx(v_lim, rel=1e-9)
    assert tops[0.0]["limited_by"] == "motor speed limit"
    assert v_lim == pytest.approx(81.0, rel=1e-3)  # the maker's 81 km/h


def test_performance_top_speed_on_10_pct_by_hand(doc):
    lo, hi = 1.0, 22.0
    for _ in range(80):  # bisection on traction = road load
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _traction_n(mid) >= _resistance_n(mid, 10.0) else (lo, mid)
    tops = {t["slope_pct"]: t for t in doc["performance"]["top_speed"]}
    # 0.1 %: evsim adds the battery limit (not binding here) and bisects on its own grid
    assert tops[10.0]["top_speed_kmh"] == pytest.approx(lo * 3.6, rel=1e-3)
    assert tops[10.0]["limited_by"].startswith("power")


def test_performance_gradeability_by_hand(doc):
    # at a crawl (1 km/h): 53 N m x 8.59 x 0.98 / 0.2736 m = 1630.7 N against the slope
    v = 1.0 / 3.6
    lo, hi = 0.0, 100.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _traction_n(v) >= _resistance_n(v, mid) else (lo, mid)
    assert doc["performance"]["max_gradeability_pct"] == pytest.approx(lo, rel=1e-6)
    assert lo == pytest.approx(15.41, abs=0.01)


def test_performance_0_to_60_by_hand(doc):
    # RK4 on lambda m dv/dt = F_tr(v) - F_res(v), 1 ms steps: an independent integration
    h, v, t = 1e-3, 0.0, 0.0
    target = 60.0 / 3.6

    def acc(x: float) -> float:
        return (_traction_n(x) - _resistance_n(max(x, 1e-9))) / (LAM * M)

    while v < target:
        k1 = acc(v)
        k2 = acc(v + 0.5 * h * k1)
        k3 = acc(v + 0.5 * h * k2)
        k4 = acc(v + h * k3)
        v_new = v + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        if v_new >= target:
            t += h * (target - v) / (v_new - v)
            break
        v, t = v_new, t + h
    perf = doc["performance"]
    # 0.2 %: evsim integrates with the midpoint rule at 10 ms
    assert perf["accel_time_s"] == pytest.approx(t, rel=2e-3)
    assert perf["maker_accel_time_s"] == 11.5
