"""The paper's Section II analytic check: ``evsim check --json`` acceptance (issue 2) and the table.

The reference numbers are PAPER.md's table typed in here (not imported from
evsim.analysis.check). Tolerances, as issue 2 states them: every value within 0.1 % of
the "exact" column (eta_m within 0.003 of 0.854) and within 0.5 % of the
paper's printed value, except F_L and what inherits it, which the table flags
(those are held to 1 %: the 0.42 % F_L slip, diluted downstream).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from evsim.analysis.check import analytic_check, check_json

SYMBOLS = [
    "F_L",
    "f_r",
    "F_R",
    "F_B",
    "F_S",
    "P_S",
    "n_s",
    "M_S",
    "M_m",
    "n_m",
    "P_m",
    "eta_m",
    "P_B",
    "I_B",
    "Q",
    "SOC",
    "distance",
    "M_wheel",
    "F_wheel",
    "a_calc",
    "a_provided",
]
# PAPER.md, Section II: symbol -> (paper, exact)
TABLE = {
    "F_L": (81.6, 81.94),
    "f_r": (0.0098, 0.009825),
    "F_R": (96.38, 96.38),
    "F_B": (49.05, 49.05),
    "F_S": (227.03, 227.38),
    "P_S": (3150.0, 3158.0),
    "n_s": (485.0, 484.8),
    "M_S": (62.12, 62.21),
    "M_m": (7.4, 7.39),
    "n_m": (4166.0, 4164.0),
    "P_m": (3230.0, 3222.0),
    "eta_m": (0.854, 0.854),
    "P_B": (4130.0, 4123.0),
    "I_B": (77.96, 77.83),
    "Q": (280654.0, 280198.0),
    "SOC": (0.6102, 0.6108),
    "distance": (50.004, 50.00),
    "M_wheel": (446.16, 446.16),
    "F_wheel": (1631.0, 1630.7),
    "a_calc": (1.48, 1.482),
    "a_provided": (1.45, 1.450),
}
#: F_L's arithmetic slip and everything computed from it (PAPER.md)
SLIP = {"F_L", "F_S", "P_S", "M_S", "M_m", "P_m", "P_B", "I_B", "Q", "SOC"}
EXACT = 1e-3
PAPER = 5e-3
SLIP_BOUND = 1e-2
ETA_ABS = 0.003


@pytest.fixture(scope="module")
def cli_rows() -> list[dict]:
    out = subprocess.run(
        [sys.executable, "-m", "evsim", "check", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_cli_json_has_exactly_the_symbols_and_keys(cli_rows):
    assert [r["symbol"] for r in cli_rows] == SYMBOLS
    for r in cli_rows:
        assert set(r) == {"symbol", "quantity", "unit", "value", "paper"}
        assert isinstance(r["value"], float)
        assert r["quantity"]
        assert r["unit"]


def test_cli_json_units_as_specified(cli_rows):
    units = {r["symbol"]: r["unit"] for r in cli_rows}
    assert units["Q"] == "C"
    assert units["distance"] == "km"
    assert units["n_s"] == units["n_m"] == "rpm"
    assert units["SOC"] == "-"  # a fraction, not a percent


@pytest.mark.parametrize("symbol", SYMBOLS)
def test_cli_json_value_against_exact_column(cli_rows, symbol):
    value = {r["symbol"]: r["value"] for r in cli_rows}[symbol]
    _, exact = TABLE[symbol]
    if symbol == "eta_m":
        assert value == pytest.approx(0.854, abs=ETA_ABS)
    else:
        assert value == pytest.approx(exact, rel=EXACT)


@pytest.mark.parametrize("symbol", SYMBOLS)
def test_cli_json_value_against_printed_paper_value(cli_rows, symbol):
    row = {r["symbol"]: r for r in cli_rows}[symbol]
    paper, _ = TABLE[symbol]
    assert row["paper"] == paper  # the printed value is reported beside evsim's
    if symbol == "eta_m":
        assert row["value"] == pytest.approx(paper, abs=ETA_ABS)
    elif symbol in SLIP:
        assert row["value"] == pytest.approx(paper, rel=SLIP_BOUND)
    else:
        assert row["value"] == pytest.approx(paper, rel=PAPER)


def test_the_f_l_slip_is_visible(cli_rows):
    f_l = next(r["value"] for r in cli_rows if r["symbol"] == "F_L")
    assert f_l == pytest.approx(0.5 * 1.2 * 2.36 * (50 / 3.6) ** 2 * 0.3, rel=1e-12)
    assert f_l / 81.6 - 1.0 > 3e-3  # 81.94 N against the printed 81.6 N


def test_check_rows_flag_the_slips(e2o):
    rows = {r["symbol"]: r for r in analytic_check(e2o)}
    assert "slip" in rows["F_L"]["flag"]
    for s in SLIP - {"F_L"}:
        assert "slip" in rows[s]["flag"], s
    assert rows["F_R"]["flag"] == ""
    for r in rows.values():
        if r["paper"]:
            assert r["deviation_pct"] == pytest.approx((r["value"] / r["paper"] - 1) * 100)
    assert check_json(list(rows.values()))[0].keys() == {
        "symbol",
        "quantity",
        "unit",
        "value",
        "paper",
    }


def test_check_at_another_speed_has_no_paper_values_for_speed_dependent_rows(e2o):
    rows = {r["symbol"]: r for r in analytic_check(e2o, speed_kmh=81.0)}
    assert rows["F_L"]["paper"] is None
    assert rows["P_B"]["paper"] is None
    # the acceleration rows do not depend on the speed: the paper's values stay
    assert rows["a_calc"]["paper"] == 1.48
    # at 81 km/h: F_L = 0.5 x 1.2 x 2.36 x 22.5^2 x 0.3 = 215.06 N
    assert rows["F_L"]["value"] == pytest.approx(0.4248 * (81 / 3.6) ** 2, rel=1e-12)
    # distance in one hour = the speed
    assert rows["distance"]["value"] == pytest.approx(81.0, rel=1e-9)


def test_cli_text_table_and_bad_speed():
    out = subprocess.run(
        [sys.executable, "-m", "evsim", "check"], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0
    assert "F_L" in out.stdout
    assert "slip" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "evsim", "check", "--speed-kmh", "-5"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert "--speed-kmh" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_another_vehicle_is_not_compared_with_the_papers_e2o():
    """`evsim check --vehicle bmw_i3_60ah` printed the e2o's Section II values as the
    i3's references, with deviations (F_B -100 %) and notes on the paper's slips
    ("inherits the paper's F_L slip") that are no statement about the i3."""
    from evsim.analysis.check import paper_vehicle_differences
    from evsim.inputs.vehicle import load_vehicle

    i3 = load_vehicle("bmw_i3_60ah")
    diff = paper_vehicle_differences(i3)
    assert diff[:3] == ["vehicle.mass_kg", "vehicle.frontal_area_m2", "vehicle.drag_coefficient"]
    for r in analytic_check(i3):
        assert (r["paper"], r["exact"], r["deviation_pct"], r["flag"]) == (None, None, None, ""), r
    # one value changed is another vehicle too; the paper's own two presets are its e2o
    heavier = load_vehicle("e2o", {"vehicle.mass_kg": 1140.0})
    assert paper_vehicle_differences(heavier) == ["vehicle.mass_kg"]
    assert all(r["paper"] is None for r in analytic_check(heavier))
    for name in ("e2o", "e2o_calibrated"):
        assert paper_vehicle_differences(load_vehicle(name)) == []
        assert all(r["paper"] is not None for r in analytic_check(load_vehicle(name)))


def test_cli_check_of_another_vehicle_says_why_it_has_no_paper_values():
    out = subprocess.run(
        [sys.executable, "-m", "evsim", "check", "--vehicle", "bmw_i3_60ah"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    first = out.stdout.splitlines()[0]
    assert first == (
        "Analytic check at 50 km/h, BMW i3 (60 Ah) (the equations of Bhatt 2016, Section II; "
        "its printed values are for its e2o, which this vehicle is not: vehicle.mass_kg, "
        "vehicle.frontal_area_m2, vehicle.drag_coefficient and 20 more differ)"
    )
    assert "slip" not in out.stdout


def test_the_check_says_where_the_pack_limits_its_values() -> None:
    """At 200 km/h the e2o's check showed P_m 94 kW beside P_B 90 kW (the pack's U0^2/4R)
    and 'SOC after 1 h 0' after 11.9 km, with a word about the motor's speed only (a
    probe). The pack's power limit and the moment it is empty are said; at 50 km/h,
    where neither binds, nothing is."""
    from evsim.analysis.check import check_warnings
    from evsim.inputs.vehicle import load_vehicle

    veh = load_vehicle("e2o")
    lines = check_warnings(veh, 200.0)
    assert any("more than the pack can deliver (U0^2 / 4R)" in w for w in lines)
    (empty,) = [w for w in lines if "the pack is empty" in w]
    rows = {r["symbol"]: r["value"] for r in analytic_check(veh, 200.0)}
    minutes = rows["distance"] / 200.0 * 60.0  # the hour's run ends when the pack does
    assert f"after about {minutes:.0f} min" in empty
    assert check_warnings(veh, 50.0) == []
