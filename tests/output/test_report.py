"""The HTML and PDF reports: values present in both, escaping, figures, speed, determinism."""

from __future__ import annotations

import dataclasses
import html as html_lib
import io
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
import typst
from pypdf import PdfReader

from evsim.output import figures as F
from evsim.output.report import (
    TOL_OK_PCT,
    TOL_WARN_PCT,
    fmt,
    fmt_dev,
    fmt_paper,
    render_report,
    report_context,
    tolerance_class,
    typst_escape,
    typst_string,
)

#: Strings that would break out of, or mean something in, HTML or Typst markup.
HOSTILE = (
    "</td><script>alert(1)</script>",
    '"><img src=x onerror=alert(1)>',
    "#set page(width: 1cm)",
    "#{ panic() }",
    "$x^2$ and $5",
    "back\\slash \\u{41} \\",
    "close ] bracket [ open",
    "@ref <x> <label>",
    "*bold* _emph_ `raw` ```block```",
    "// not a comment /* nor this */",
    "= not a heading",
    "- not a list",
    "+ not an enum",
    "1. not numbered",
    "~ -- --- ... 'single' \"double\"",
    "https://example.com/path?q=1&r=2",
    "{braces} (parens) 100 % & | ^ ! ? ; : ,",
    "two\nlines",
)
A4_PT = (595.28, 841.89)


def _words(s: str) -> str:
    """Text without whitespace (PDF text extraction re-flows lines and spaces)."""
    return re.sub(r"\s+", "", s)


class _Text(HTMLParser):
    """The visible text of an HTML page (no tags, entities decoded, no <style>)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.parts: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag: str, attrs: Any) -> None:
        if tag in ("style", "svg", "script"):
            self._skip += 1

    def handle_endtag(self, tag: str) -> None:
        if tag in ("style", "svg", "script"):
            self._skip -= 1

    def handle_data(self, data: str) -> None:
        if not self._skip:
            self.parts.append(data)


def html_text(doc: str) -> str:
    p = _Text()
    p.feed(doc.replace("<wbr>", ""))  # a line-break opportunity, no text: "a.<wbr>b" reads "a.b"
    return " ".join(" ".join(p.parts).split())


def pdf_text(path: Path) -> str:
    return "\n".join(page.extract_text() for page in PdfReader(path).pages)


@pytest.fixture(scope="module")
def rendered(paper_result, tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("report")
    html_path, pdf_path = out / "report.html", out / "report.pdf"
    timings = render_report(paper_result, html_path, pdf_path)
    doc = html_path.read_text(encoding="utf-8")
    return {
        "html_path": html_path,
        "pdf_path": pdf_path,
        "html": doc,
        "html_text": html_text(doc),
        "pdf_text": pdf_text(pdf_path),
        "timings": timings,
    }


def _check_strings(paper_result) -> list[str]:  # type: ignore[no-untyped-def]
    out = []
    for r in paper_result.check:
        out += [fmt(r["value"]), fmt_paper(r["paper"]), fmt_dev(r["deviation_pct"])]
    return out


def _table2_strings(paper_result) -> list[str]:  # type: ignore[no-untyped-def]
    out = []
    for o in paper_result.runs:
        s = o.summary()
        for lab, km in s["range_km"].items():
            out.append(f"{km:.2f}")
            ref = (s["reference_range_km"] or {}).get(lab)
            if ref is not None:
                out += [f"{ref:.2f}", fmt_dev(s["range_deviation_pct"][lab])]
    return out


def _table3_strings(paper_result) -> list[str]:  # type: ignore[no-untyped-def]
    out = []
    for v in paper_result.variations:
        out += [
            f"{v['range_before_km']:.2f}",
            f"{v['range_after_km']:.2f}",
            f"{v['reference_after_km']:.2f}",
            fmt_dev(v["change_pct"]),
            fmt_dev(v["reference_change_pct"]),
        ]
    return out


# --------------------------------------------------------------------------- values


def test_pdf_has_the_analytic_check(rendered, paper_result) -> None:  # type: ignore[no-untyped-def]
    text = rendered["pdf_text"]
    assert "Analytic check at 50 km/h" in text
    for s in _check_strings(paper_result):
        assert s in text, s
    # the paper's printed values, as PAPER.md gives them
    for s in ("81.6", "0.0098", "227.03", "3150", "4166", "0.854", "77.96", "280654", "1631"):
        assert s in text, s


def test_pdf_has_table_ii_and_iii(rendered, paper_result) -> None:  # type: ignore[no-untyped-def]
    text = rendered["pdf_text"]
    for s in _table2_strings(paper_result) + _table3_strings(paper_result):
        assert s in text, s
    for paper in ("64.04", "79.89", "82.92", "103.60", "76.27", "95.11", "102.80", "128.50"):
        assert paper in text, paper
    for paper in ("41.76", "51.61", "59.22", "74.66", "67.60", "83.85", "64.78", "83.17", "87.53"):
        assert paper in text, paper


def test_html_has_the_same_values(rendered, paper_result) -> None:  # type: ignore[no-untyped-def]
    text = rendered["html_text"]
    strings = (
        _check_strings(paper_result) + _table2_strings(paper_result) + _table3_strings(paper_result)
    )
    for s in strings:
        assert s in text, s


def test_sections_in_both(rendered) -> None:  # type: ignore[no-untyped-def]
    for title in (
        "Summary of findings",
        "Vehicle parameters",
        "Analytic check at 50 km/h",
        "Table II: driving range",
        "The cycles in time",
        "Table III: one parameter changed",
        "Claims of the paper",
        "Vehicle performance",
        "Trace miss",
        "Assumptions where the paper is silent",
        "Reproducibility",
    ):
        assert title in rendered["html_text"], title
        assert title in rendered["pdf_text"], title


def test_reproducibility_block(rendered, paper_result) -> None:  # type: ignore[no-untyped-def]
    sc = paper_result.scenario
    for text in (rendered["html_text"], rendered["pdf_text"]):
        assert sc.sha256 in text
        for o in paper_result.runs:
            assert o.cycle.sha256 in text
        assert "evsim " in text


def test_trace_miss_and_assumptions(rendered) -> None:  # type: ignore[no-untyped-def]
    for text in (rendered["html_text"], rendered["pdf_text"]):
        w = _words(text)
        assert _words("NEDC asks for 120.0 km/h") in w
        assert "JC08" in w
        assert _words("lambda m a with lambda = 1.1") in w
        assert "Unlimited" in w
        assert "ADVISOR" in w  # the motor map's header says how it was made


def test_parameters_have_sources(rendered, paper_result) -> None:  # type: ignore[no-untyped-def]
    text = rendered["html_text"]
    for path, src in paper_result.vehicle.sources.items():
        assert path in text
        assert src in text


def test_deviation_colours_are_the_same_rule_in_both(rendered) -> None:  # type: ignore[no-untyped-def]
    doc = rendered["html"]
    # the NEDC 80 % cell is +4.13 %: amber in HTML; the PDF uses the same class names
    assert re.search(r'<td class="num warn">\+4\.13 %</td>', doc)
    assert re.search(r'<td class="num bad">\+12\.45 %</td>', doc)
    assert re.search(r'<td class="num ok">\+0\.04 %</td>', doc)
    assert "green" in rendered["pdf_text"]
    assert "amber" in rendered["pdf_text"]


@pytest.mark.parametrize(
    ("dev", "cls"),
    [
        (None, ""),
        (float("nan"), ""),
        (0.0, "ok"),
        (-TOL_OK_PCT, "ok"),
        (TOL_OK_PCT * 1.0001, "warn"),
        (-TOL_WARN_PCT, "warn"),
        (TOL_WARN_PCT + 0.01, "bad"),
        (-40.0, "bad"),
    ],
)
def test_tolerance_class(dev: float | None, cls: str) -> None:
    assert tolerance_class(dev) == cls


# --------------------------------------------------------------------------- files


def test_html_is_self_contained(rendered) -> None:  # type: ignore[no-untyped-def]
    doc = rendered["html"]
    assert "<script" not in doc.lower()
    assert not re.search(r"""(?:src|href)\s*=\s*["'](?!#|data:)""", doc), "a reference to load"
    assert "@import" not in doc
    assert "url(http" not in doc
    assert "Content-Security-Policy" in doc
    assert doc.count("<svg") == len(re.findall(r"<figure id=", doc)) >= 8


def test_pdf_is_a4_with_fonts_embedded_and_vector_figures(rendered) -> None:  # type: ignore[no-untyped-def]
    reader = PdfReader(rendered["pdf_path"])
    assert len(reader.pages) >= 8
    fonts = set()
    images = 0
    for page in reader.pages:
        w, h = float(page.mediabox.width), float(page.mediabox.height)
        assert (round(w, 1), round(h, 1)) == pytest.approx(A4_PT, abs=0.5)
        res = page["/Resources"]
        for f in res.get("/Font", {}).values():
            fd = f.get_object()
            desc = (
                fd.get("/FontDescriptor")
                or fd["/DescendantFonts"][0].get_object()["/FontDescriptor"]
            )
            desc = desc.get_object()
            assert any(k in desc for k in ("/FontFile", "/FontFile2", "/FontFile3")), fd[
                "/BaseFont"
            ]
            fonts.add(str(fd["/BaseFont"]))
        images += len(page.images)
    assert any("DejaVuSans" in f for f in fonts)
    assert images == 0  # figures are vector drawings, nothing rasterised


def test_figures_are_small_vector_svgs(paper_result) -> None:  # type: ignore[no-untyped-def]
    figs = F.scenario_figures(paper_result)
    keys = [f.key for f in figs]
    assert keys[0] == "motor_map"
    assert {"soc-full", "energy-split", "table3", "gear-ratio"} <= set(keys)
    assert sum(k.startswith("ts-") for k in keys) == 4  # every drive cycle
    assert len(set(keys)) == len(keys)
    for f in figs:
        assert f.svg.startswith("<svg")
        assert "<image" not in f.svg  # nothing rasterised
        assert "<script" not in f.svg
        for d in re.findall(r' d="([^"]*)"', f.svg):
            assert len(re.findall(r"[ML] ", d)) <= 2 * F.MAX_POINTS, f.key
        assert f.nbytes < 400_000, (f.key, f.nbytes)
    assert sum(f.nbytes for f in figs) < 1_500_000


def test_decimate_keeps_peaks() -> None:
    import numpy as np

    x = np.arange(50_001.0)
    y = np.sin(x / 500.0)
    y[12_345], y[40_000] = 7.0, -7.0
    xd, yd = F.decimate(x, y)
    assert len(xd) <= F.MAX_POINTS
    assert yd.max() == 7.0
    assert yd.min() == -7.0
    assert np.all(np.diff(xd) > 0)
    xs, _ = F.decimate(x[:10], y[:10])
    assert len(xs) == 10


def test_only_the_asked_files(paper_result, tmp_path) -> None:  # type: ignore[no-untyped-def]
    render_report(paper_result, tmp_path / "r.html", None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"]
    render_report(paper_result, None, tmp_path / "r.pdf")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html", "r.pdf"]
    assert render_report(paper_result, None, None) == {}


def test_identical_inputs_identical_bytes(rendered, paper_result, tmp_path) -> None:  # type: ignore[no-untyped-def]
    render_report(paper_result, tmp_path / "report.html", tmp_path / "report.pdf")
    assert (tmp_path / "report.html").read_bytes() == rendered["html_path"].read_bytes()
    assert (tmp_path / "report.pdf").read_bytes() == rendered["pdf_path"].read_bytes()


# --------------------------------------------------------------------------- escaping


@pytest.mark.parametrize("s", HOSTILE)
def test_typst_escape_shows_the_text_verbatim(s: str) -> None:
    src = (
        '#set page(width: 20cm, height: auto, margin: 5mm)\n#set text(font: "DejaVu Sans")\n'
        f"BEGIN[{typst_escape(s)}]END #text[{typst_escape(s)}] *bold {typst_escape(s)}*\n"
        f"#let x = {typst_string(s)}\n#x\n"
    )
    from evsim.output.report import font_dirs

    pdf = typst.compile(src.encode(), font_paths=font_dirs(), ignore_system_fonts=True)
    reader = PdfReader(io.BytesIO(pdf))
    assert len(reader.pages) == 1
    assert float(reader.pages[0].mediabox.width) == pytest.approx(20 / 2.54 * 72, abs=0.5)
    text = reader.pages[0].extract_text()
    want = _words(s)
    assert _words(text).count(want) == 4, text


def test_typst_escape_leaves_letters_and_unicode_alone() -> None:
    assert typst_escape("Mahindra e2o 120 km") == "Mahindra e2o 120 km"
    assert typst_escape("η ≤ 0.9 – λ") == "η ≤ 0\\.9 – λ"
    assert typst_escape("a\x00b\x1bc") == "abc"
    assert typst_escape("#") == "\\#"
    assert typst_string('a"b\\c') == '"a\\"b\\\\c"'


def _hostile_result(sr):  # type: ignore[no-untyped-def]
    """The paper result with hostile strings wherever a scenario or vehicle file puts one."""
    sc = dataclasses.replace(
        sr.scenario,
        title="Report " + HOSTILE[0],
        description=" | ".join(HOSTILE[1:9]),
        reference=" | ".join(HOSTILE[9:]),
    )
    veh = dataclasses.replace(
        sr.vehicle,
        name="car " + HOSTILE[2],
        sources={
            k: f"{v} {HOSTILE[i % len(HOSTILE)]}"
            for i, (k, v) in enumerate(sr.vehicle.sources.items())
        },
    )

    def outcome(o, i):  # type: ignore[no-untyped-def]
        spec = dataclasses.replace(
            o.spec, name=f"run {i} {HOSTILE[i % len(HOSTILE)]}", note=HOSTILE[-1 - i]
        )
        return dataclasses.replace(o, spec=spec)

    runs = [outcome(o, i) for i, o in enumerate(sr.runs)]
    variations = [dict(v, label=v["label"] + " " + HOSTILE[4]) for v in sr.variations]
    return dataclasses.replace(sr, scenario=sc, vehicle=veh, runs=runs, variations=variations)


@pytest.fixture(scope="module")
def hostile(paper_result, tmp_path_factory):  # type: ignore[no-untyped-def]
    sr = _hostile_result(paper_result)
    out = tmp_path_factory.mktemp("hostile")
    render_report(sr, out / "report.html", out / "report.pdf")
    return sr, out


def test_html_escapes_scenario_strings(hostile) -> None:  # type: ignore[no-untyped-def]
    _, out = hostile
    doc = (out / "report.html").read_text(encoding="utf-8")
    assert "<script" not in doc
    assert "<img" not in doc
    assert html_lib.escape(HOSTILE[0], quote=False) in doc
    text = html_text(doc)
    for s in HOSTILE:
        assert " ".join(s.split()) in text, s


def test_pdf_escapes_scenario_strings(hostile) -> None:  # type: ignore[no-untyped-def]
    _, out = hostile
    reader = PdfReader(out / "report.pdf")
    for page in reader.pages:  # '#set page(width: 1cm)' stayed text
        assert float(page.mediabox.width) == pytest.approx(A4_PT[0], abs=0.5)
    text = _words(pdf_text(out / "report.pdf"))
    for s in HOSTILE:
        assert _words(s) in text, s
    assert reader.metadata.title.startswith("Report </td><script>")


def test_figures_take_hostile_names(hostile) -> None:  # type: ignore[no-untyped-def]
    sr, _ = hostile
    figs = F.scenario_figures(sr)
    svg = "".join(f.svg for f in figs)
    assert "<script" not in svg
    assert "&lt;/td&gt;&lt;script&gt;" in svg  # matplotlib escaped the run name
    assert "$x^2$ and $5" in svg  # no mathtext: the dollars are text


def test_a_studys_summary_reads_as_tables_with_units() -> None:
    """A probe's grid study printed JSON ('{"start": 1400.0, ...}'), snake_case headers
    without units, and 'samples -' and empty 'notes' headings; now a range is words,
    keys are headings with their units, and what holds nothing is left out."""
    from evsim.output.report import _generic_value, _heading, _study_block

    assert _heading("sensitivity_range_90_km_per_unit") == "sensitivity range 90 [km per unit]"
    assert _heading("range_at_low_km") == "range at low [km]"
    assert _heading("elasticity_energy_wh_per_km") == "elasticity of energy"
    assert _heading("elasticity_step_pct") == "elasticity step [%]"
    assert _heading("base_value") == "base value"
    assert _generic_value({"start": 1400.0, "stop": 2400.0, "num": 50, "step": None}) == (
        "1400 to 2400, 50 values"
    )
    assert _generic_value({"start": 7.5, "stop": 10.5, "num": None, "step": 0.5}) == (
        "7.5 to 10.5 by 0.5"
    )
    assert _generic_value({"vehicle.mass_kg": -0.5, "x": 2}) == "vehicle.mass_kg = -0.5; x = 2"
    # a matrix keyed twice, at the third level (a calibration's correlation), is a table
    ident = {"identifiability": {"correlation": {"a.x": {"a.x": 1.0, "b.y": None}}}}
    (group,) = _study_block("cal", ident)["blocks"]
    (matrix,) = group["blocks"]
    assert matrix["kind"] == "table"
    assert matrix["columns"] == ["", "a.x", "b.y"]  # parameter paths as spelt
    assert matrix["rows"] == [["a.x", "1", "\u2013"]]
    top = _study_block("g", {"samples": None, "seed": None, "variants": 2000, "notes": []})
    assert top["blocks"] == [
        {"kind": "kv", "title": "", "rows": [{"key": "variants", "value": "2000"}]}
    ]


def test_a_sweep_studys_own_tornado_rows_make_a_tornado_chart() -> None:
    """The chart was drawn only from rows of an 'elasticity' shape that evsim's studies do
    not make: an oat, grid or random study had no tornado chart in its report. Its rows
    (range at the low and high value, base, swing) make one, a panel per run; a row
    without a swing (a run that ends before its threshold) is left out."""
    rows = [
        {
            "run": r,
            "parameter": p,
            "low": 0.0,
            "high": 1.0,
            "range_at_low_km": lo,
            "range_at_high_km": hi,
            "base_range_km": 66.7,
            "swing_km": hi - lo,
            "threshold": "80",
        }
        for r in ("nedc", "idc")
        for p, lo, hi in (("vehicle.mass_kg", 73.8, 62.8), ("road.slope_pct", 134.5, 43.0))
    ]
    rows.append({**rows[0], "parameter": "x", "swing_km": None})
    f = F.with_rc(lambda: [F.fig_tornado("oat", "s1", rows)])[0]
    assert f is not None
    assert f.title == "oat: tornado chart"
    for text in ("nedc: range 80 % [km], base 66.7 km", "idc: range 80 %", "road.slope_pct"):
        assert text in f.svg, text
    assert ">x<" not in f.svg
    assert F.fig_tornado("oat", "s1", [rows[-1]]) is None


def test_a_long_table_parameter_is_summarised_not_printed() -> None:
    """A 1000 x 20 resistance table was one cell of 139,000 characters (19 s of PDF layout):
    past 24 values a list is its shape and range; shorter ones are printed whole."""
    from evsim.output.report import MAX_PRINTED_VALUES, _param_value

    assert MAX_PRINTED_VALUES == 24
    assert _param_value([[0.1, 0.2]] * 12) == str([[0.1, 0.2]] * 12)
    grid = [[0.1 + 0.001 * j for j in range(20)] for _ in range(1000)]
    assert _param_value(grid) == "1000 \u00d7 20 values, 0.1 to 0.119 (in full in results.json)"
    assert _param_value(list(range(25))) == "25 values, 0 to 24 (in full in results.json)"


def test_time_series_figures_stop_at_the_limit_and_say_so(
    paper_result: Any, monkeypatch: pytest.MonkeyPatch, many_runs: Any
) -> None:
    """14 cycle runs: 12 time-series figures (0.2 s of drawing each), the 12th saying where
    the other two are; every run is still in the SOC figure."""
    monkeypatch.setattr(F._TimeSeriesCanvas, "draw", lambda self, sr, o: "<svg></svg>")
    base = next(o for o in paper_result.runs if o.spec.input.kind == "cycle")
    sr = many_runs(paper_result, base, 14)
    figs = F.scenario_figures(sr)
    ts = [f for f in figs if f.key.startswith("ts-")]
    assert F.MAX_RUN_FIGURES == 12
    assert [f.key for f in ts] == [f"ts-r{i}" for i in range(12)]
    assert "first 12 of the 14 cycle runs; the other 2 are in the tables" in ts[-1].caption
    assert all("first 12" not in f.caption for f in ts[:-1])
    soc = next(f for f in figs if f.key == "soc-full")
    assert all(f"run {i}" in soc.svg for i in range(14))


# --------------------------------------------------------------------------- studies


class _Study:
    """A stand-in for a parameter study: only ``summary()`` is part of the contract."""

    def __init__(self, summary: dict[str, Any]) -> None:
        self._s = summary

    def summary(self) -> dict[str, Any]:
        return self._s


STUDY = {
    "name": "sweep " + HOSTILE[0],
    "kind": "sweep",
    "parameter": "vehicle.mass_kg",
    "seed": 7,
    "tornado": [
        {"parameter": "vehicle.mass_kg", "elasticity": -0.61},
        {"parameter": "vehicle.drag_coefficient", "elasticity": -0.32},
        {"parameter": "drivetrain.gear_ratio", "elasticity": 0.11},
    ],
    "variants": [
        {"parameter": "vehicle.mass_kg", "value": 900.0, "run": "nedc", "range_km": {"80": 68.9}},
        {"parameter": "vehicle.mass_kg", "value": 1000.0, "run": "nedc", "range_km": {"80": 66.69}},
        {"parameter": "vehicle.mass_kg", "value": 1100.0, "run": "nedc", "range_km": {"80": 63.77}},
    ],
    "fitted": {"vehicle.drag_coefficient": {"value": 0.3123, "stderr": 0.004}},
    "residuals": [{"run": "nedc", "label": "80", "residual_km": -0.0123}],
    "notes": ["a", HOSTILE[3]],
}


def test_studies_render_generically_with_charts(paper_result, tmp_path) -> None:  # type: ignore[no-untyped-def]
    sr = dataclasses.replace(paper_result, studies=[_Study(STUDY)])
    ctx = report_context(sr)
    assert ctx["studies"][0]["calibration"]
    render_report(sr, tmp_path / "r.html", tmp_path / "r.pdf")
    doc = (tmp_path / "r.html").read_text(encoding="utf-8")
    text = html_text(doc)
    assert "Calibration and studies" in text
    for s in ("0.3123", "-0.0123", "68.9", "63.77", "-0.61"):
        assert s in text, s
    assert "tornado chart" in text
    assert "range against the varied parameter" in text
    assert "<script" not in doc
    pdf = _words(pdf_text(tmp_path / "r.pdf"))
    for s in ("0.3123", "-0.0123", "tornadochart", _words(HOSTILE[0])):
        assert s in pdf, s


def test_a_study_summary_that_is_not_a_dict_is_an_error(paper_result, tmp_path) -> None:  # type: ignore[no-untyped-def]
    sr = dataclasses.replace(paper_result, studies=[_Study([1, 2])])  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="summary"):
        render_report(sr, tmp_path / "r.html", None)


def test_a_result_with_little_in_it_renders(paper_result, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """No check, variations, performance, claims; a run without a time series beside two with."""
    const = paper_result.outcome("const50")
    nedc = paper_result.outcome("nedc")
    quiet = dataclasses.replace(
        paper_result.outcome("idc"),
        result=dataclasses.replace(paper_result.outcome("idc").result, series=None),
    )
    sr = dataclasses.replace(
        paper_result,
        check=None,
        variations=[],
        variation_runs=[],
        performance=None,
        claims=None,
        runs=[nedc, const, quiet],
    )
    render_report(sr, tmp_path / "r.html", tmp_path / "r.pdf")
    text = html_text((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert "Analytic check at" not in text
    assert "Table III: one parameter changed" not in text
    assert "The cycles in time" in text  # NEDC kept its series
    assert text.count("speed, shaft force, powers") == 1  # IDC did not
    assert f"{const.result.range_km['80']:.2f}" in text
    assert f"{quiet.result.range_km['80']:.2f}" in text
    pdf = pdf_text(tmp_path / "r.pdf")
    assert f"{quiet.result.range_km['80']:.2f}" in pdf


def test_compiled_templates_are_cached_and_a_cache_that_cannot_be_written_is_no_failure(
    tmp_path: Path,
) -> None:
    """jinja2's bytecode cache (0.3-0.8 s a run, issue 15): a template compiled once is
    loaded from the cache; a cache folder that cannot be written costs only the compile."""
    import jinja2

    from evsim.output import report

    def render(cache: jinja2.BytecodeCache | None) -> str:
        env = jinja2.Environment(
            loader=jinja2.FileSystemLoader(report.TEMPLATES), bytecode_cache=cache
        )
        return env.get_template("report.typ.j2").filename or ""

    good = report._template_cache(str(tmp_path))
    assert good is not None
    assert render(good).endswith("report.typ.j2")
    assert len(list(tmp_path.glob("__jinja2_*.cache"))) == 1  # written once compiled
    missing = report._template_cache(str(tmp_path / "no" / "such" / "folder"))
    assert missing is not None
    assert render(missing).endswith("report.typ.j2")  # compiled anyway, nothing raised
    assert report.html_environment().bytecode_cache is report._template_cache()
