"""A report of a user's own scenario (no references, no claims) speaks no paper.

Issue 14.3: paper sections, "paper" columns, "the paper's" legends and the
deviation columns appear only where the scenario has references or claims. The
scenario here is what a new user writes first: one run on NEDC with their own
car (a vehicle file without the e2o's sources and without maker figures).
"""

from __future__ import annotations

import html
import re
from typing import Any

import pytest

from evsim.inputs.scenario import load_scenario
from evsim.output.report import render_report, report_context
from evsim.pipeline import run_scenario

#: The user's car: the e2o's numbers, but no [sources], no maker figures, no map.
VEHICLE = """\
name = "My car"

[vehicle]
mass_kg = 1100.0
frontal_area_m2 = 2.2
drag_coefficient = 0.31
rotating_mass_factor = 1.08

[environment]
gravity_mps2 = 9.81
air_density_kgpm3 = 1.2

[tyres]
size = "155/70 R13"
rolling_f0 = 0.009
rolling_f1 = 0.0015
rolling_f4 = 0.0012
bearing_k_b = 0.005

[drivetrain]
gear_ratio = 8.59
gearbox_efficiency = 0.97

[motor]
constant_efficiency = 0.85
torque_max_nm = 60.0
power_max_w = 25000.0
speed_max_rpm = 9000.0

[battery]
open_circuit_voltage_v = 53.6
resistance_ohm = 0.008
capacity_ah = 200.0
initial_soc = 1.0

[auxiliary]
power_w = 300.0

[regen]
fraction = 1.0
"""

SCENARIO = """\
[scenario]
name = "my_commute"
title = "My commute"

[vehicle]
preset = "mycar.toml"

[stop]
soc = [0.2]

[performance]
slopes_pct = [0.0, 5.0]

[[runs]]
id = "commute"
name = "My commute"
cycle = "nedc"
"""


@pytest.fixture(scope="module")
def own(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("own")
    (d / "mycar.toml").write_text(VEHICLE, encoding="utf-8")
    (d / "commute.toml").write_text(SCENARIO, encoding="utf-8")
    sr = run_scenario(load_scenario(d / "commute.toml"))
    render_report(sr, d / "report.html", d / "report.pdf")
    return {"sr": sr, "dir": d, "html": (d / "report.html").read_text(encoding="utf-8")}


def _visible_text(page: str) -> str:
    """The text a reader sees: tags dropped, SVG text kept (figure labels and legends)."""
    page = re.sub(r"<style.*?</style>", " ", page, flags=re.S)
    page = re.sub(r"<[^>]+>", " ", page)
    return " ".join(html.unescape(page).split())


def test_no_paper_wording(own: dict[str, Any]) -> None:
    text = _visible_text(own["html"])
    hits = [text[max(m.start() - 60, 0) : m.end() + 60] for m in re.finditer("paper", text, re.I)]
    assert hits == []
    for words in ("Table II", "Table III", "Bhatt", "maker"):
        assert words not in text, words


def test_headings_read_right(own: dict[str, Any]) -> None:
    heads = re.findall(r"<h2[^>]*>(.*?)</h2>", own["html"])
    assert "Driving range" in heads
    assert "Assumptions and modelling choices" in heads
    assert not any("Claims" in h for h in heads)  # no claims in this scenario


def test_no_column_of_dashes_only(own: dict[str, Any]) -> None:
    """No table column whose every body cell is empty or a dash (an unfilled reference)."""
    for table in re.findall(r"<table.*?</table>", own["html"], flags=re.S):
        body = re.search(r"<tbody>(.*?)</tbody>", table, flags=re.S)
        if body is None:
            continue
        rows = [
            [_visible_text(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", tr, flags=re.S)]
            for tr in re.findall(r"<tr[^>]*>(.*?)</tr>", body.group(1), flags=re.S)
        ]
        rows = [r for r in rows if len(r) > 1]
        width = max((len(r) for r in rows), default=0)
        for j in range(width):
            col = [r[j] for r in rows if len(r) == width]
            if len(col) >= 1:
                assert not all(c in ("", "\u2013", "-") for c in col), (j, table[:200])


def test_single_run_summary_line(own: dict[str, Any]) -> None:
    """One run: one energy, not 'X (My commute) to X (My commute)'."""
    ctx = report_context(own["sr"])
    energy = next(f["text"] for f in ctx["findings"] if f["text"].startswith("Energy"))
    o = own["sr"].runs[0]
    wh_km = o.result.cell_energy_j / 3600.0 / (o.result.distance_m / 1000.0)
    assert f"{wh_km:.1f} Wh/km (My commute);" in energy
    assert " to " not in energy
    # and no deviation legend: nothing in this report has a reference to deviate from
    assert "Deviation colours" not in _visible_text(own["html"])


def test_pdf_speaks_no_paper(own: dict[str, Any]) -> None:
    from pypdf import PdfReader

    text = " ".join(p.extract_text() for p in PdfReader(own["dir"] / "report.pdf").pages)
    assert "Driving range" in text
    assert "paper" not in text.lower()
    assert "Table II" not in text
    assert "Assumptions and modelling choices" in text


def test_every_warning_is_in_both_reports(tmp_path: Any) -> None:
    """Issue 14.4: a warning is in results.json, the summary and the report, never only one."""
    (tmp_path / "mycar.toml").write_text(
        VEHICLE.replace("mass_kg = 1100.0", "mass_kg = 1.2"), encoding="utf-8"
    )
    once = SCENARIO.replace('cycle = "nedc"', 'cycle = "nedc"\nrepeat = false')
    (tmp_path / "commute.toml").write_text(once, encoding="utf-8")
    sr = run_scenario(load_scenario(tmp_path / "commute.toml"))
    lines = [w for _, w in sr.all_warnings()]
    assert any("mass_kg = 1.2" in w for w in lines), lines  # the tonnes slip
    assert any("input ended" in w for w in lines), lines  # the range never reached
    render_report(sr, tmp_path / "report.html", tmp_path / "report.pdf")
    text = _visible_text((tmp_path / "report.html").read_text(encoding="utf-8"))
    from pypdf import PdfReader

    pdf = " ".join(
        " ".join(p.extract_text().split()) for p in PdfReader(tmp_path / "report.pdf").pages
    )
    for w in lines:
        assert " ".join(w.split()) in text, w
        assert " ".join(w.split())[:40] in pdf, w


def test_analytic_check_of_own_car(tmp_path: Any) -> None:
    """``[analytic_check]`` on a car that is not the paper's: its values, no deviations, no
    crash (a probe: ``max()`` of the empty list of deviations was an internal error, exit 1)."""
    (tmp_path / "mycar.toml").write_text(VEHICLE, encoding="utf-8")
    (tmp_path / "commute.toml").write_text(
        SCENARIO + "\n[analytic_check]\nspeed_kmh = 50.0\n", encoding="utf-8"
    )
    sr = run_scenario(load_scenario(tmp_path / "commute.toml"))
    assert sr.check is not None
    assert all(r["deviation_pct"] is None for r in sr.check)
    render_report(sr, tmp_path / "report.html", tmp_path / "report.pdf")
    text = _visible_text((tmp_path / "report.html").read_text(encoding="utf-8"))
    n = len(sr.check)
    assert f"Analytic check at 50 km/h: evsim's values of the {n} quantities" in text
    assert "with no deviations: the reference values are the e2o's" in text
    f_l = next(r["value"] for r in sr.check if r["symbol"] == "F_L")
    # F_L = rho/2 A c_w v^2 of this car at 50 km/h, by hand
    assert f_l == pytest.approx(0.5 * 1.2 * 2.2 * 0.31 * (50 / 3.6) ** 2, rel=1e-12)


def test_recovered_share_of_a_run_without_traction(tmp_path: Any) -> None:
    """All downhill: no traction energy, so no share of it (a probe: 516421723448340800 %)."""
    (tmp_path / "mycar.toml").write_text(VEHICLE, encoding="utf-8")
    (tmp_path / "down.toml").write_text(
        '[scenario]\nname = "down"\n[vehicle]\npreset = "mycar.toml"\n[[runs]]\nid = "down"\n'
        "constant = { speed_kmh = 60.0, duration_s = 600 }\nrepeat = false\ninitial_soc = 0.9\n"
        "road = { slope_pct = -4.0 }\n",
        encoding="utf-8",
    )
    sr = run_scenario(load_scenario(tmp_path / "down.toml"))
    (o,) = sr.runs
    assert o.result.traction_j == 0.0
    assert o.result.recovered_j > 0.0
    ctx = report_context(sr)
    (row,) = ctx["energy"]["rows"]
    assert row["recovered_pct"] == "\u2013"
    energy = next(f["text"] for f in ctx["findings"] if f["text"].startswith("Energy"))
    assert "it delivered no traction energy to the wheels" in energy
    assert "%" not in energy


def test_trace_miss_finding_says_what_each_policy_did(tmp_path: Any) -> None:
    """A follow run beyond the top speed drove slower; an ignore run priced it (a probe: the
    summary said every such run priced speeds the car cannot drive)."""
    (tmp_path / "mycar.toml").write_text(VEHICLE, encoding="utf-8")
    runs = "".join(
        f'[[runs]]\nid = "{p}"\nconstant = {{ speed_kmh = 200.0, duration_s = 60 }}\n'
        f'repeat = false\ntrace_miss = "{p}"\n'
        for p in ("follow", "ignore")
    )
    (tmp_path / "fast.toml").write_text(
        '[scenario]\nname = "fast"\n[vehicle]\npreset = "mycar.toml"\n' + runs, encoding="utf-8"
    )
    ctx = report_context(run_scenario(load_scenario(tmp_path / "fast.toml")))
    text = next(f["text"] for f in ctx["findings"] if f["text"].startswith("Trace miss"))
    assert "(policy 'follow')" in text
    assert "Under 'follow' a run drives what the car can, slower and shorter than its input" in text
    assert "under 'ignore' a run prices the speeds the car cannot drive" in text


def test_range_labels_increase_and_the_event_names_the_range(tmp_path: Any) -> None:
    """Columns 10, 20, 30 % whatever order the runs name them in; the event names the range
    label, not '10 % consumed' (a run from SOC 0.95 to 0.9 consumed 5 %; a probe)."""
    (tmp_path / "mycar.toml").write_text(VEHICLE, encoding="utf-8")
    runs = (
        '[[runs]]\nid = "a"\ncycle = "nedc"\nstop = { soc = [0.8, 0.7] }\n'
        '[[runs]]\nid = "b"\ncycle = "nedc"\nstop = { soc = [0.9] }\ninitial_soc = 0.95\n'
    )
    (tmp_path / "s.toml").write_text(
        '[scenario]\nname = "s"\n[vehicle]\npreset = "mycar.toml"\n' + runs, encoding="utf-8"
    )
    sr = run_scenario(load_scenario(tmp_path / "s.toml"))
    assert report_context(sr)["table2"]["labels"] == ["10", "20", "30"]
    (ev,) = [e for e in sr.runs[1].result.events if e.kind == "soc_threshold"]
    assert ev.message.startswith("SOC reached 0.9 (range 10 %) after ")


def test_parameter_units_come_from_the_vehicle_format() -> None:
    """The parameter table's units are the format's: a temperature's _c had none, and a
    coast-down's N/(m/s) was printed as m/s (a probe)."""
    from evsim.output.report import _unit_of

    assert _unit_of("battery.temperature_c") == "\u00b0C"
    assert _unit_of("environment.ambient_temperature_c") == "\u00b0C"
    assert _unit_of("vehicle.coastdown.b_n_per_mps") == "N/(m/s)"
    assert _unit_of("vehicle.coastdown.c_n_per_mps2") == "N/(m/s)\u00b2"
    assert _unit_of("vehicle.frontal_area_m2") == "m\u00b2"
    assert _unit_of("drivetrain.gear_ratio") == ""
    assert _unit_of("battery.ocv_table.ocv_v") == "V"  # a table's column: its numbers' unit
    assert _unit_of("battery.resistance_table.resistance_ohm") == "\u03a9"  # a grid's
    assert _unit_of("battery.resistance_table.temperature_c") == "\u00b0C"
    assert _unit_of("battery.charge_limit.max_charge_power_w") == "W"
    assert _unit_of("loads.payload_kg") == "kg"  # not a vehicle path
    # and the i3's table parameters carry them in its report's parameter table (they were
    # blank: the unit was looked up for numbers only, a probe)
    from evsim.inputs.vehicle import load_vehicle
    from evsim.output.report import _vehicle

    sr = type("SR", (), {"vehicle": load_vehicle("bmw_i3_60ah")})()
    rows = {r["path"]: r for g in _vehicle(sr)["groups"] for r in g["rows"]}
    assert rows["battery.resistance_table.resistance_ohm"]["unit"] == "\u03a9"
    assert rows["battery.ocv_table.ocv_v"]["unit"] == "V"
