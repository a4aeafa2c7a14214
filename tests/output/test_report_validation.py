"""The report's section "Validation against measured trips": present for a scenario of
logged trips, with the values of results.json; absent from the paper's report."""

from __future__ import annotations

import json
import re
import statistics
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
from pypdf import PdfReader

from evsim.output import figures as F
from evsim.output.report import render_report, report_context
from evsim.runs.results import ScenarioResult, results_document


def _words(s: str) -> str:
    """Text without whitespace (PDF text extraction re-flows lines and spaces)."""
    return re.sub(r"\s+", "", s)


def html_text(doc: str) -> str:
    """The visible text of the page: no style, no figures, no tags, entities decoded."""
    import html

    doc = re.sub(r"<(style|svg)\b.*?</\1>", " ", doc, flags=re.S)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", doc)).split())


def pdf_text(path: Path) -> str:
    return "\n".join(page.extract_text() for page in PdfReader(path).pages)


TITLE = "Validation against measured trips"


class _Tables(HTMLParser):
    """The cells of every table row inside ``<section id="validation">``, as text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.rows: list[list[str]] = []
        self._in = 0
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: Any) -> None:
        if tag == "section" and ("id", "validation") in attrs:
            self._in = 1
        elif self._in and tag == "tr":
            self.rows.append([])
        elif self._in and tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "section":
            self._in = 0
        elif self._in and tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def trip_report(trip_result: ScenarioResult, tmp_path_factory: pytest.TempPathFactory) -> Any:
    out = tmp_path_factory.mktemp("trip_report")
    render_report(trip_result, out / "report.html", out / "report.pdf")
    doc = (out / "report.html").read_text(encoding="utf-8")
    tables = _Tables()
    tables.feed(doc)
    # results.json as the CLI writes it (through JSON: the numbers a reader sees)
    runs = json.loads(json.dumps(results_document(trip_result), default=str))["runs"]
    return {
        "html": doc,
        "html_text": html_text(doc),
        "pdf_text": pdf_text(out / "report.pdf"),
        "rows": tables.rows,
        "runs": {r["id"]: r for r in runs},
    }


def test_the_section_is_in_both_outputs(trip_report: Any) -> None:
    assert '<section id="validation">' in trip_report["html"]
    assert '<a href="#validation">' in trip_report["html"]
    assert TITLE in trip_report["html_text"]
    assert TITLE in trip_report["pdf_text"]
    for fig in ("val-parity", "val-errors"):
        assert f'id="fig-{fig}"' in trip_report["html"]


def test_the_per_trip_table_holds_results_json(trip_report: Any) -> None:
    by_trip = {r[0]: r for r in trip_report["rows"] if r and r[0].startswith("Trip")}
    # the bundled set's index: TripA* summer, TripB* winter (cycles/measured/tum_i3/README.md)
    want_season = {"TripA24": "summer", "TripB33": "winter", "TripB19": "winter"}
    assert set(by_trip) == set(want_season)
    # the fixture's scenario sets no payload: B33 carries the 160 kg of its note
    assert by_trip["TripB33"][3] == "dry road, +160 kg \u2020"
    assert by_trip["TripA24"][3] == "dry road"
    for run_id, run in trip_report["runs"].items():
        m, s, d = run["measured"], run["simulated"], run["deviation_pct"]
        trip = run["input"]["cycle"]
        soc_diff = (s["soc_end"] - m["soc_end"]) * 100.0
        wet = run["overrides"].get("environment.road_wet", False)
        load = f", +{run['payload_kg']:g} kg" if run["payload_kg"] else ""
        dagger = " \u2020" if s["trip_notes"] and s["trip_notes"]["applied"] else ""
        assert by_trip[trip] == [
            trip,
            run_id,
            want_season[trip],
            ("wet road" if wet else "dry road") + load + dagger,
            f"{m['distance_km']:.2f}",
            f"{m['energy_wh']:.0f}",
            f"{s['energy_wh']:.0f}",
            f"{d['energy_wh']:+.2f} %",
            f"{m['soc_end'] * 100:.1f}",
            f"{s['soc_end'] * 100:.1f}",
            f"{soc_diff:+.1f}",
            "measured",
        ]
        # the columns agree with each other: deviation = simulated / measured - 1
        assert d["energy_wh"] == pytest.approx((s["energy_wh"] / m["energy_wh"] - 1) * 100, 1e-9)


def test_the_summary_lines_by_season(trip_report: Any) -> None:
    runs = trip_report["runs"].values()
    devs = {r["input"]["cycle"]: r["deviation_pct"]["energy_wh"] for r in runs}
    summary = {
        r[0]: r for r in trip_report["rows"] if r and r[0] in ("all trips", "summer", "winter")
    }
    assert list(summary) == ["all trips", "summer", "winter"]

    def line(label: str, trips: list[str]) -> list[str]:
        d = [devs[t] for t in trips]
        worst = max(trips, key=lambda t: abs(devs[t]))
        socs = [
            abs(r["simulated"]["soc_end"] - r["measured"]["soc_end"]) * 100
            for r in runs
            if r["input"]["cycle"] in trips
        ]
        return [
            label,
            str(len(trips)),
            f"{statistics.fmean(abs(x) for x in d):.2f} %",
            f"{statistics.fmean(d):+.2f} %",
            f"{statistics.median(d):+.2f} %",
            f"{devs[worst]:+.2f} %",
            worst,
            f"{statistics.fmean(socs):.1f}",
        ]

    assert summary["all trips"] == line("all trips", ["TripA24", "TripB33", "TripB19"])
    assert summary["summer"] == line("summer", ["TripA24"])
    assert summary["winter"] == line("winter", ["TripB33", "TripB19"])
    # and the PDF prints the same strings
    for row in summary.values():
        for text in row:
            assert _words(text) in _words(trip_report["pdf_text"]), text


def test_the_worst_trip_gets_its_traces(trip_result: ScenarioResult, trip_report: Any) -> None:
    runs = trip_report["runs"]
    worst = max(runs, key=lambda k: abs(runs[k]["deviation_pct"]["energy_wh"]))
    assert f'id="fig-val-worst-{worst}"' in trip_report["html"]
    assert len(re.findall(r'id="fig-val-worst-', trip_report["html"])) == 1
    w = F.worst_trip(F.validation_rows(trip_result))
    assert w is not None
    assert w.outcome.id == worst


def test_seasons_come_from_the_trip_sets_index(trip_result: ScenarioResult, tmp_path: Path) -> None:
    assert [F.trip_season(o) for o in trip_result.runs] == ["summer", "winter", "winter"]
    # a user's trip file: its folder's trips.csv (or one up) says, else unknown
    o = trip_result.runs[0]
    (tmp_path / "trips").mkdir()
    f = tmp_path / "trips" / "MyTrip.csv"
    other = type(o.cycle)(
        "MyTrip", o.cycle.time_s, o.cycle.speed_mps, None, str(f), "x", measured=o.cycle.measured
    )
    mine = type(o)(o.spec, o.vehicle, other, o.result)
    assert F.trip_season(mine) is None
    (tmp_path / "trips.csv").write_text("trip,season\nMyTrip,Winter\n", encoding="utf-8")
    assert F.trip_season(mine) == "winter"
    # an index that cannot be read gives no season (the run that reads it fails on it)
    (tmp_path / "trips.csv").write_bytes(b"trip,season\nMyTrip,\xe9t\xe9\n")
    assert F.trip_season(mine) is None


def test_no_season_no_split(trip_result: ScenarioResult) -> None:
    rows = [F.TripRow(**{**r.__dict__, "season": None}) for r in F.validation_rows(trip_result)]
    groups = F.summary_groups(rows)
    assert [(g, len(rs), total) for g, rs, total in groups] == [("all trips", 3, True)]


def test_the_paper_report_has_no_validation(paper_result: ScenarioResult) -> None:
    ctx = report_context(paper_result)
    assert ctx["validation"] is None
    assert not F.validation_rows(paper_result)
    assert not any(TITLE in f["text"] for f in ctx["findings"])


def test_trips_of_one_file_name_in_different_folders_are_told_apart() -> None:
    """BUG (probe): two logs named log.csv in day1/ and day2/ were one trip to the report
    ("1 measured trip(s) (2 run(s))", both rows "log"). A label takes as many folders as
    tell the files apart; a trip run twice (another HVAC load) is still one trip."""
    from types import SimpleNamespace as NS

    def run(src: str) -> Any:
        return NS(cycle=NS(name=Path(src).stem, source=Path(src)))

    runs = [
        run("/d/day1/log.csv"),
        run("/d/day2/log.csv"),
        run("/d/day1/log.csv"),
        run("/t/TripA03.csv"),
    ]
    assert F.trip_labels(runs) == {
        "/d/day1/log.csv": "day1/log",
        "/d/day2/log.csv": "day2/log",
        "/t/TripA03.csv": "TripA03",
    }
    deep = [run("/a/x/day1/log.csv"), run("/b/x/day1/log.csv")]
    assert F.trip_labels(deep) == {
        "/a/x/day1/log.csv": "a/x/day1/log",
        "/b/x/day1/log.csv": "b/x/day1/log",
    }
