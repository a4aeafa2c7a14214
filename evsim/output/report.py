"""The HTML and PDF reports of a scenario, from jinja2 templates shipped in the package.

Pipeline: :func:`report_context` turns a :class:`~evsim.runs.results.ScenarioResult`
into plain, already formatted values (so the HTML and the PDF print exactly
the same numbers); :mod:`evsim.output.figures` draws every figure once as SVG;
``templates/report.html.j2`` renders a self-contained HTML page (inline CSS and
SVG, no script, no network request: a Content-Security-Policy forbids any) and
``templates/report.typ.j2`` a Typst document that the ``typst`` wheel compiles
to PDF (vector figures; fonts embedded: the DejaVu files matplotlib ships, so
the figures and the text use the same font and no system font is needed).

Every string that comes from a scenario or vehicle file is escaped: by
jinja2's autoescape in HTML, and by :func:`typst_escape` (installed as the
Typst environment's ``finalize``, so nothing reaches the Typst source
unescaped unless the template marks it as code) in Typst.

Deviations are coloured by one rule in both outputs (:func:`tolerance_class`):
|dev| <= 1 % green, <= 5 % amber, above red.

The report fits its scenario (:func:`_refs`): reference and deviation columns,
the deviation legend and the paper's section names ("Table II", "Claims of the
paper", "Assumptions where the paper is silent") appear only where the scenario
has references, claims or reproduces the paper; a user's own scenario gets
"Driving range", "Assumptions and modelling choices" and no empty column. The
claims are shown and counted by ``source``: the paper's apart from evsim's
inferences.

A scenario with runs of logged trips (``measured`` in ``results.json``) gets a
section "Validation against measured trips" (:func:`_validation`): a table per
trip run, summary lines by HVAC mode and season, and the figures of
:func:`evsim.output.figures.validation_figures`. Other scenarios (the paper's)
do not get it, and their reports stay byte for byte as they were.
"""

from __future__ import annotations

import contextlib
import functools
import math
import platform
import re
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from evsim import __version__
from evsim.output import figures as F
from evsim.output.figures import ReportFigure, slug

if TYPE_CHECKING:
    import jinja2

    from evsim.runs.results import RunOutcome, ScenarioResult

#: Deviation bands [%]: |dev| <= OK is green, <= WARN amber, above red.
TOL_OK_PCT = 1.0
TOL_WARN_PCT = 5.0
#: (background, text) colours of each band; the same in HTML and PDF.
TOL_COLOURS: dict[str, tuple[str, str]] = {
    "ok": ("#d7f0d0", "#1d5e20"),
    "warn": ("#fde7b0", "#6b4600"),
    "bad": ("#f7cfca", "#8a1c12"),
}
TOL_LEGEND = (
    f"Deviation colours: |dev| \u2264 {TOL_OK_PCT:g} % green, \u2264 {TOL_WARN_PCT:g} % amber, "
    f"> {TOL_WARN_PCT:g} % red (relative to the reference: the paper's or the maker's value)."
)
#: The same for a scenario that does not reproduce the paper.
TOL_LEGEND_OWN = (
    f"Deviation colours: |dev| \u2264 {TOL_OK_PCT:g} % green, \u2264 {TOL_WARN_PCT:g} % amber, "
    f"> {TOL_WARN_PCT:g} % red (relative to the reference value)."
)
#: Rows a generic study table shows before it stops (the rest is in results.json).
MAX_STUDY_ROWS = 60
DASH = "\u2013"

TEMPLATES = Path(__file__).parent / "templates"

#: Energy kinds in table order, with short column labels (explained under the table).
ENERGY_ORDER = (
    ("aero", "aero"),
    ("rolling", "rolling"),
    ("bearing", "bearing"),
    ("grade", "grade"),
    ("kinetic", "kinetic"),
    ("brake", "brakes"),
    ("gearbox", "gearbox"),
    ("motor", "motor-inverter"),
    ("battery", "battery R"),
    ("aux", "auxiliary"),
    ("unmet", "unmet"),
)

# --------------------------------------------------------------------------- formatting


def tolerance_class(dev_pct: float | None) -> str:
    """``"ok"``, ``"warn"``, ``"bad"`` for a deviation [%]; ``""`` when there is none."""
    if dev_pct is None or not math.isfinite(dev_pct):
        return ""
    a = abs(dev_pct)
    if a <= TOL_OK_PCT:
        return "ok"
    if a <= TOL_WARN_PCT:
        return "warn"
    return "bad"


def fmt(x: Any, spec: str | None = None) -> str:
    """A number as the report prints it (``spec`` a format spec, else a readable default)."""
    if x is None:
        return DASH
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, str):
        return x
    if not isinstance(x, int | float):
        return str(x)
    if isinstance(x, int) and spec is None:
        return str(x)
    v = float(x)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "\u221e" if v > 0 else "-\u221e"
    if spec is not None:
        return format(v, spec)
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1000:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.2f}"
    if a >= 1:
        return f"{v:.3f}"
    return f"{v:.4g}"


def fmt_paper(x: Any) -> str:
    """A reference value as printed (up to 6 significant digits, no trailing zeros)."""
    if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(float(x)):
        return f"{float(x):.6g}"
    return fmt(x)


def fmt_dev(d: float | None) -> str:
    return DASH if d is None or not math.isfinite(d) else f"{d:+.2f} %"


def cell(text: str, cls: str = "") -> dict[str, str]:
    return {"text": text, "cls": cls}


def dev_cell(d: float | None) -> dict[str, str]:
    return cell(fmt_dev(d), tolerance_class(d))


# --------------------------------------------------------------------------- escaping

#: ASCII punctuation Typst markup may give a meaning to; all are escaped with a backslash.
_TYPST_PUNCT = frozenset("\\#$*_`<>@[]{}~=-+/.:;'\"!?%&^|(),")


class TypstCode(str):
    """Typst source written by the report itself: emitted verbatim, never from input."""

    __slots__ = ()


def typst_escape(value: object) -> str:
    r"""Text as Typst markup that shows exactly that text.

    Every ASCII punctuation character that markup could read as syntax
    (``# $ * _ ` < > @ [ ] { } \ / = - + ~ ' " . :`` and the rest) is
    backslash-escaped, which Typst allows for any character; letters, digits
    and non-ASCII text pass unchanged (so ``\u`` can never start a Unicode
    escape). Line breaks become ``#linebreak()``; tabs become spaces; other
    control characters are dropped.
    """
    s = str(value).replace("\r\n", "\n").replace("\r", "\n").replace("\t", " ")
    out: list[str] = []
    for ch in s:
        if ch in _TYPST_PUNCT:
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("#linebreak() ")
        elif ord(ch) < 32 or ord(ch) == 127:
            continue
        else:
            out.append(ch)
    return "".join(out)


def typst_string(value: object) -> TypstCode:
    """A Typst string literal (for code positions) holding ``value``."""
    s = str(value)
    s = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "\\r")
    s = "".join(ch for ch in s if ord(ch) >= 32 or ch in "\\")
    return TypstCode('"' + s + '"')


def _typst_finalize(value: object) -> str:
    if isinstance(value, TypstCode):
        return value
    if value is None:
        return ""
    return typst_escape(value)


@functools.cache
def _template_cache(directory: str | None = None) -> jinja2.BytecodeCache | None:
    """jinja2's cache of compiled templates, in ``directory`` (default: jinja2's per-user
    temporary folder).

    Compiling the two report templates to Python took 0.4-0.8 s of every run
    (issue 15); jinja2 keys each cached template on its source's checksum and
    the Python version, so an edited template is compiled again. The cache is
    only a cache: a folder jinja2 deems unsafe, or one that cannot be written,
    means compiling as before, never a failed report.
    """
    import jinja2

    class _Cache(jinja2.FileSystemBytecodeCache):
        def dump_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
            with contextlib.suppress(OSError):
                super().dump_bytecode(bucket)

    try:
        return _Cache(directory)
    except (OSError, RuntimeError):  # RuntimeError: jinja2 finds no safe folder
        return None


@functools.cache
def html_environment() -> jinja2.Environment:
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        bytecode_cache=_template_cache(),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters["svg"] = _svg_markup
    env.filters["breakable"] = breakable
    return env


def breakable(text: object) -> Any:
    """A name escaped for HTML, with a line-break opportunity after each ``.``, ``_`` and ``/``.

    Parameter paths (``vehicle.rotating_mass_in_inertia``) then wrap between
    their parts, never in the middle of a word.
    """
    import markupsafe

    esc = str(markupsafe.escape(str(text)))
    return markupsafe.Markup(re.sub(r"([._/])", r"\1<wbr>", esc))


def _svg_markup(f: ReportFigure) -> Any:
    """A figure's SVG, inline and unescaped: matplotlib escaped every text in it."""
    import markupsafe

    return markupsafe.Markup(f.svg)


@functools.cache
def typst_environment() -> jinja2.Environment:
    """jinja2 for Typst: ``<< x >>`` escapes ``x`` (see :func:`typst_escape`); ``|code`` does not."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        bytecode_cache=_template_cache(),
        autoescape=False,
        finalize=_typst_finalize,
        undefined=jinja2.StrictUndefined,
        block_start_string="<%",
        block_end_string="%>",
        variable_start_string="<<",
        variable_end_string=">>",
        comment_start_string="<#",
        comment_end_string="#>",
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters["code"] = lambda v: TypstCode(str(v))  # for values the report makes (ids, colours)
    env.filters["tstr"] = typst_string
    return env


# --------------------------------------------------------------------------- context


def _unit_of(path: str) -> str:
    """The unit of a parameter path as the report prints it: the vehicle format's own (its
    spec), else the path's suffix (a table's columns). The suffixes alone gave no unit to a
    temperature's ``_c`` and m/s to a coast-down's N/(m/s) (a probe)."""
    node = _override_nodes().get(path)
    while hasattr(node, "item"):  # a list (a table's axis or grid): its numbers' unit
        node = node.item
    unit = getattr(node, "unit", None)
    if unit is not None:
        return _pretty_unit(unit)
    for suf, unit in (
        ("_kg", "kg"),
        ("_m2", "m\u00b2"),
        ("_mps2", "m/s\u00b2"),
        ("_mps", "m/s"),
        ("_kmh", "km/h"),
        ("_s", "s"),
        ("_m", "m"),
        ("_nm", "N m"),
        ("_rpm", "rpm"),
        ("_w", "W"),
        ("_v", "V"),
        ("_ohm", "\u03a9"),
        ("_ah", "Ah"),
        ("_kgpm3", "kg/m\u00b3"),
        ("_pct", "%"),
    ):
        if path.endswith(suf):
            return unit
    return ""


@functools.cache
def _override_nodes() -> dict[str, Any]:
    # lazy: the vehicle format's spec, read once per process
    from evsim.inputs.vehicle import override_paths

    return override_paths()


def _pretty_unit(unit: str) -> str:
    """A spec's unit as printed: ``m^2`` as m², ``ohm`` as Ω, ``-`` (dimensionless) as nothing."""
    if unit == "-":
        return ""
    return unit.replace("^2", "\u00b2").replace("^3", "\u00b3").replace("ohm", "\u03a9")


def _param_value(v: Any) -> str:
    if v is None:
        return DASH + " (not set)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isinf(v):
        return "\u221e (no limit)"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list | tuple):
        return _list_value(v)
    return str(v)


#: A parameter that is a list (a table's axis or grid) is printed whole up to this many
#: values, else summarised: a 1000 x 20 resistance table was a cell of 139,000
#: characters the PDF took 19 s to lay out.
MAX_PRINTED_VALUES = 24


def _list_value(v: list[Any] | tuple[Any, ...]) -> str:
    """A list parameter: itself when short, else its shape and range (results.json has it all)."""
    grid = bool(v) and all(isinstance(r, list | tuple) for r in v)
    flat = [x for r in v for x in r] if grid else list(v)
    if len(flat) <= MAX_PRINTED_VALUES:
        return str(list(v))
    shape = f"{len(v)} \u00d7 {len(v[0])}" if grid else f"{len(v)}"
    nums = [float(x) for x in flat if isinstance(x, int | float) and not isinstance(x, bool)]
    span = f", {min(nums):.6g} to {max(nums):.6g}" if nums else ""
    return f"{shape} values{span} (in full in results.json)"


def _vehicle(sr: ScenarioResult) -> dict[str, Any]:
    v = sr.vehicle
    groups: dict[str, list[dict[str, str]]] = {}
    for path, val in v.parameters.items():
        group = path.split(".", 1)[0]
        groups.setdefault(group, []).append(
            {
                "path": path,
                "value": _param_value(val),
                "unit": _unit_of(path)
                if isinstance(val, int | float | list | tuple) and not isinstance(val, bool)
                else "",
                "source": v.source_of(path),
            }
        )
    derived = [
        {
            "name": "tyre diameter D (from the size)",
            "value": fmt(v.tyres.diameter_m, ".4f"),
            "unit": "m",
        },
        {"name": "motor base speed", "value": fmt(v.motor.base_speed_rpm, ".0f"), "unit": "rpm"},
        {
            "name": "top speed from the motor's speed limit",
            "value": fmt(v.top_speed_from_motor_mps * 3.6, ".2f"),
            "unit": "km/h",
        },
        {
            "name": "pack energy at open-circuit voltage",
            "value": fmt(v.battery.energy_wh / 1000, ".2f"),
            "unit": "kWh",
        },
    ]
    return {
        "name": v.name,
        "file": v.file,
        "groups": [{"name": k, "rows": rows} for k, rows in groups.items()],
        "derived": derived,
        "sourced": sum(1 for p in v.parameters if v.source_of(p)),
        "total": len(v.parameters),
    }


def _check(sr: ScenarioResult) -> dict[str, Any] | None:
    if sr.check is None:
        return None
    rows = []
    for r in sr.check:
        rows.append(
            {
                "symbol": r["symbol"],
                "quantity": r["quantity"],
                "unit": "" if r["unit"] == "-" else r["unit"].replace("^2", "\u00b2"),
                "equation": r["equation"],
                "evsim": fmt(r["value"]),
                "paper": fmt_paper(r["paper"]),
                "dev": dev_cell(r["deviation_pct"]),
                "exact": fmt_paper(r["exact"]),
                "dev_exact": dev_cell(r["deviation_exact_pct"]),
                "flag": r["flag"] or "",
                "slip": bool(r["flag"]),
            }
        )
    return {"speed_kmh": fmt(sr.scenario.analytic_check_kmh, "g"), "rows": rows}


def _labels(runs: Iterable[RunOutcome]) -> list[str]:
    """The runs' range labels, in increasing order ("80" before "100", as the terminal prints)."""
    out: list[str] = []
    for o in runs:
        for t in o.result.thresholds:
            if t.label not in out:
                out.append(t.label)
    return sorted(out, key=float)


def _refs(sr: ScenarioResult) -> dict[str, Any]:
    """What the scenario compares against, so a report shows only the sections and columns it fills.

    ``paper``: the scenario reproduces the paper (its reference names Bhatt);
    ``table2`` / ``table3``: some run or Table III row has a reference value;
    ``word``: what the reference columns are called ("paper" or "reference");
    ``any``: something in the report has a deviation to colour.
    """
    paper = F.is_paper(sr)
    table2 = any(o.summary()["reference_range_km"] for o in sr.runs)
    table3 = any(
        v["reference_change_pct"] is not None or v["reference_after_km"] is not None
        for v in sr.variations
    )
    p = sr.performance or {}
    perf = bool(p.get("maker_accel_time_s") or p.get("maker_top_speed_kmh"))
    return {
        "paper": paper,
        "table2": table2,
        "table3": table3,
        "performance": perf,
        "word": "paper" if paper else "reference",
        "any": table2 or table3 or perf or sr.check is not None or F.validation_rows(sr) != [],
    }


def _table2(sr: ScenarioResult) -> dict[str, Any]:
    labels = _labels(sr.runs)
    rows = []
    for o in sr.runs:
        s = o.summary()
        rng = s["range_km"]
        ref = s["reference_range_km"] or {}
        dev = s["range_deviation_pct"] or {}
        rows.append(
            {
                "id": o.id,
                "name": s["name"] or o.id,
                "input": s["input"]["description"],
                "cells": [
                    {
                        "evsim": fmt(rng.get(lab), ".2f"),
                        "paper": fmt(ref.get(lab), ".2f") if ref.get(lab) is not None else DASH,
                        "dev": dev_cell(dev.get(lab)),
                    }
                    for lab in labels
                ],
                "wh_per_km": fmt(s["energy_wh_per_km"], ".1f"),
                "laps": fmt(s["laps"], ".2f"),
                "source": s["reference_source"] or "",
                "note": s["note"] or "",
            }
        )
    refs = _refs(sr)
    return {
        "labels": labels,
        "rows": rows,
        "ref": refs["table2"],
        "word": refs["word"],
        # the paper's table number only where the scenario reproduces it
        "title": "Table II: driving range" if refs["paper"] and refs["table2"] else "Driving range",
    }


def _table3(sr: ScenarioResult) -> list[dict[str, Any]]:
    rows = []
    for v in sr.variations:
        d_change = (
            None
            if v["change_pct"] is None or v["reference_change_pct"] is None
            else v["change_pct"] - v["reference_change_pct"]
        )
        same_sign = (
            None
            if v["change_pct"] is None or v["reference_change_pct"] is None
            else (v["change_pct"] > 0) == (v["reference_change_pct"] > 0)
        )
        run = next((o for o in sr.runs if o.id == v["run"]), None)
        rows.append(
            {
                "label": v["label"],
                "parameter": v["parameter"],
                "from": fmt(v["from"], "g"),
                "to": fmt(v["to"], "g"),
                "run": (run.spec.name if run is not None else "") or v["run"],
                "before": fmt(v["range_before_km"], ".2f"),
                "before_paper": fmt(v["reference_before_km"], ".2f"),
                "dev_before": dev_cell(v["deviation_before_pct"]),
                "after": fmt(v["range_after_km"], ".2f"),
                "after_paper": fmt(v["reference_after_km"], ".2f"),
                "dev_after": dev_cell(v["deviation_after_pct"]),
                "change": fmt_dev(v["change_pct"]),
                "change_paper": fmt_dev(v["reference_change_pct"]),
                "change_diff": DASH if d_change is None else f"{d_change:+.1f} pp",
                "direction": cell(
                    DASH if same_sign is None else ("agrees" if same_sign else "opposite"),
                    "" if same_sign is None else ("ok" if same_sign else "bad"),
                ),
                "source": v["source"] or "",
            }
        )
    return rows


def _claims(sr: ScenarioResult) -> dict[str, Any] | None:
    """The claims as two tables: the paper's own, and evsim's inferences about the paper."""
    if not sr.claims:
        return None
    rows = _claim_rows(sr.claims)
    paper = [r for r in rows if r["source"] == "paper"]
    evsim = [r for r in rows if r["source"] == "evsim"]

    def count(rs: list[dict[str, Any]]) -> str:
        return f"{sum(r['holds']['text'] == 'holds' for r in rs)} of {len(rs)} hold"

    return {
        "paper": paper,
        "evsim": evsim,
        "paper_count": count(paper),
        "evsim_count": count(evsim),
    }


def _claim_rows(claims: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for c in claims:
        h = c["holds"]
        out.append(
            {
                "claim": c["claim"],
                "paper": c["paper"],
                "evsim": c["evsim"],
                "criterion": c["criterion"],
                "holds": cell(
                    "not checkable" if h is None else ("holds" if h else "fails"),
                    "warn" if h is None else ("ok" if h else "bad"),
                ),
                "source": c.get("source", "paper"),
            }
        )
    return out


def _performance(sr: ScenarioResult) -> dict[str, Any] | None:
    p = sr.performance
    if p is None:
        return None
    rows = []
    acc, maker = p.get("accel_time_s"), p.get("maker_accel_time_s")
    dev = None if acc is None or not maker else (acc / maker - 1.0) * 100.0
    rows.append(
        {
            "quantity": f"acceleration 0-{fmt(p.get('accel_to_kmh'), 'g')} km/h",
            "unit": "s",
            "evsim": fmt(acc, ".2f"),
            "reference": fmt(maker, "g"),
            "dev": dev_cell(dev),
            "note": (
                ""
                if maker is None
                else "maker's figure (quoted in the paper)"
                if F.is_paper(sr)
                else "maker's figure"
            ),
        }
    )
    for ts in p.get("top_speed", []):
        rows.append(
            {
                "quantity": f"top speed on a {fmt(ts['slope_pct'], 'g')} % slope",
                "unit": "km/h",
                "evsim": fmt(ts["top_speed_kmh"], ".2f"),
                "reference": fmt(p.get("maker_top_speed_kmh"), "g")
                if ts["slope_pct"] == 0
                else DASH,
                "dev": dev_cell(
                    (ts["top_speed_kmh"] / p["maker_top_speed_kmh"] - 1.0) * 100.0
                    if ts["slope_pct"] == 0 and p.get("maker_top_speed_kmh")
                    else None
                ),
                "note": f"limited by {ts['limited_by']}",
            }
        )
    rows.append(
        {
            "quantity": "largest climbable slope",
            "unit": "%",
            "evsim": fmt(p.get("max_gradeability_pct"), ".1f"),
            "reference": DASH,
            "dev": dev_cell(None),
            "note": "",
        }
    )
    if p.get("base_speed_kmh") is not None:
        rows.append(
            {
                "quantity": "base speed (end of constant torque)",
                "unit": "km/h",
                "evsim": fmt(p["base_speed_kmh"], ".1f"),
                "reference": DASH,
                "dev": dev_cell(None),
                "note": "",
            }
        )
    known = {
        "accel_to_kmh",
        "accel_time_s",
        "maker_accel_time_s",
        "maker_top_speed_kmh",
        "top_speed",
        "max_gradeability_pct",
        "base_speed_kmh",
    }
    extra = [{"key": k, "value": _generic_value(v)} for k, v in p.items() if k not in known]
    return {"rows": rows, "extra": extra, "ref": _refs(sr)["performance"]}


def _trace(sr: ScenarioResult) -> dict[str, Any]:
    """Trace-miss rows; step-count columns only for the flags some run raises."""
    outs = [*sr.runs, *sr.variation_runs]
    summaries = [o.summary() for o in outs]
    kinds: list[str] = []
    for s in summaries:
        kinds += [k for k in s["flags"] if k not in kinds]
    raised = [k for k in kinds if any(s["flags"].get(k) for s in summaries)]
    quiet = [k for k in kinds if k not in raised]
    policies = sorted({s["trace_miss_policy"] for s in summaries})
    rows = []
    for o, s in zip(outs, summaries, strict=True):
        tr, fl = s["trace"], s["flags"]
        if o.variant_of is not None and tr["reachable"] and not any(fl.values()):
            continue  # variants only when they have something to say
        rows.append(
            {
                "run": _run_name(sr, o),
                "policy": s["trace_miss_policy"],
                "max_target": fmt(tr["max_target_speed_kmh"], ".1f"),
                "top": fmt(tr["top_speed_kmh"], ".1f"),
                "reachable": cell(
                    "yes" if tr["reachable"] else "no", "ok" if tr["reachable"] else "bad"
                ),
                "deficit": fmt(tr["max_speed_deficit_kmh"], ".2f"),
                "distance_deficit": fmt(tr["distance_deficit_km"], ".3f"),
                "time_out": fmt(tr["time_out_of_tolerance_s"], ".1f"),
                "steps": str(s["steps"]),
                "counts": [str(fl.get(k, 0)) for k in raised],
                "variant": o.variant_of is not None,
            }
        )

    def name(k: str) -> str:
        return k.removesuffix("_steps").replace("_", " ")

    return {
        "rows": rows,
        "flag_names": [name(k) for k in raised],
        "quiet": ", ".join(name(k) for k in quiet),
        "policies": ", ".join(policies),
        "show_policy": len(policies) > 1,
    }


def _run_name(sr: ScenarioResult, o: RunOutcome) -> str:
    """A run's display name; a variant as its base run's name and what changed."""
    if o.variant_of is None:
        return o.spec.name or o.id
    base = next((b for b in sr.runs if b.id == o.variant_of), None)
    return f"{(base.spec.name if base is not None else '') or o.variant_of}: {o.label or o.id}"


def _motor_map_header(sr: ScenarioResult) -> list[str]:
    f = sr.vehicle.motor.map_file
    if not f:
        return []
    p = Path(f)
    if not p.is_file():
        return []
    lines = []
    with p.open(encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            lines.append(line[1:].strip())
    return lines


def _assumptions(sr: ScenarioResult) -> list[dict[str, Any]]:
    v = sr.vehicle
    par, src = v.parameters, v.sources
    out: list[dict[str, Any]] = []
    lam = par.get("vehicle.rotating_mass_factor")
    if "vehicle.rotating_mass_in_inertia" in par:
        used = bool(par["vehicle.rotating_mass_in_inertia"])
        out.append(
            {
                "topic": "Rotating masses in the inertia force",
                "text": (
                    f"The inertia force is lambda m a with lambda = {fmt(lam, 'g')}."
                    if used
                    else f"The inertia force is m a; lambda = {fmt(lam, 'g')} enters only the acceleration check."
                ),
                "source": src.get("vehicle.rotating_mass_in_inertia", ""),
                "lines": [],
            }
        )
    rg = v.regen
    unlimited = (
        rg.fraction >= 1.0
        and math.isinf(rg.max_torque_nm)
        and math.isinf(rg.max_power_w)
        and rg.fade_speed_kmh == 0
        and not rg.limit_to_envelope
    )
    out.append(
        {
            "topic": "Recuperation",
            "text": (
                "Unlimited: all braking power at the shaft flows back through gearbox and motor-inverter "
                "(fraction 1, no torque, power or envelope limit, no fade at low speed); friction brakes take only what "
                "a full pack or the pack's charge limit turns away (flagged step by step; a full pack is also a warning)."
                if unlimited
                else f"Fraction {fmt(rg.fraction, 'g')}; torque limit {_param_value(rg.max_torque_nm)} N m; "
                f"power limit {_param_value(rg.max_power_w)} W; fade below {fmt(rg.fade_speed_kmh, 'g')} km/h; "
                f"limited to the motor envelope: {'yes' if rg.limit_to_envelope else 'no'}."
            ),
            "source": src.get("regen.fraction", ""),
            "lines": [],
        }
    )
    m = v.motor
    if m.efficiency_map is not None:
        header = _motor_map_header(sr)
        out.append(
            {
                "topic": "Motor-inverter efficiency map",
                "text": f"Map file {m.efficiency_map.source}. "
                + (
                    "How it was made (the file's header):"
                    if header
                    else "Its file has no header saying how it was made."
                ),
                "source": src.get("motor.map", ""),
                "lines": header,
            }
        )
    elif m.loss_model is not None:
        out.append(
            {
                "topic": "Motor-inverter efficiency",
                "text": "Loss model (no map).",
                "source": src.get("motor.loss_model", ""),
                "lines": [],
            }
        )
    elif m.constant_efficiency is not None:
        out.append(
            {
                "topic": "Motor-inverter efficiency",
                "text": f"Constant {m.constant_efficiency:g}.",
                "source": src.get("motor.constant_efficiency", ""),
                "lines": [],
            }
        )
    policies = sorted({o.spec.trace_miss for o in sr.runs})
    out.append(
        {
            "topic": "Speeds the vehicle cannot reach (trace miss)",
            "text": "Policy "
            + ", ".join(f"'{p}'" for p in policies)
            + ": "
            + (
                "the demanded speed is priced as if driven ("
                + ("the paper's backward model" if F.is_paper(sr) else "a backward model")
                + ") and the steps "
                "beyond the vehicle's envelope are counted and flagged."
                if policies == ["ignore"]
                else "see the trace-miss table for each run's policy ('ignore': priced as demanded and flagged; "
                "'follow': the vehicle drives what it can and catches up)."
            ),
            "source": "",
            "lines": [],
        }
    )
    for path, text in src.items():
        low = text.lower()
        if ("silent" in low or "evsim choice" in low or "assum" in low) and path not in (
            "vehicle.rotating_mass_in_inertia",
        ):
            out.append(
                {
                    "topic": f"Parameter {path}",
                    "text": f"= {_param_value(par.get(path))}",
                    "source": text,
                    "lines": [],
                }
            )
    for o in sr.runs:
        if o.spec.note:
            out.append(
                {
                    "topic": f"Run '{o.spec.name or o.id}'",
                    "text": o.spec.note,
                    "source": "",
                    "lines": [],
                }
            )
    return out


def _repro(sr: ScenarioResult) -> dict[str, Any]:
    import matplotlib
    import numpy

    sc = sr.scenario
    try:
        import typst

        typst_v = typst.__version__
    except ImportError:  # PDF not wanted: HTML only
        typst_v = "not installed"
    cycles: dict[str, dict[str, str]] = {}
    for o in [*sr.runs, *sr.variation_runs]:
        c = o.cycle
        cycles.setdefault(c.sha256, {"name": c.name, "source": c.source, "sha256": c.sha256})
    em = sr.vehicle.motor.efficiency_map
    command = sr.command or f"evsim {sc.file}"
    return {
        "rows": [
            {"key": "evsim version", "value": __version__},
            {"key": "scenario file", "value": sc.file},
            {"key": "scenario sha256", "value": sc.sha256},
            {"key": "vehicle file", "value": sr.vehicle.file or DASH},
            {"key": "motor map", "value": em.source if em is not None else DASH},
            {
                "key": "software",
                "value": f"Python {platform.python_version()}, numpy {numpy.__version__}, "
                f"matplotlib {matplotlib.__version__}, typst {typst_v}",
            },
        ],
        "cycles": list(cycles.values()),
        "command": command,
        "command_note": ""
        if sr.command
        else "(the result was built in Python; this command reproduces it)",
    }


# --------------------------------------------------------------------------- studies


#: A summary key's unit suffix, as a study's tables head it (longest first).
_KEY_UNITS = (
    ("_wh_per_km_per_unit", "Wh/km per unit"),
    ("_km_per_unit", "km per unit"),
    ("_wh_per_km", "Wh/km"),
    ("_km", "km"),
    ("_pct", "%"),
    ("_kg", "kg"),
    ("_s", "s"),
)


def _heading(key: str) -> str:
    """A summary key as a heading: words, its unit in brackets (``range_at_low_km`` is
    "range at low [km]"); an elasticity is a ratio: "elasticity of range 80"."""
    if "." in key:  # a parameter path stays as the scenario spells it
        return key
    if key == "elasticity_step_pct":  # the step of the elasticities, not one of them
        return "elasticity step [%]"
    if key.startswith("elasticity_"):
        rest = key.removeprefix("elasticity_")
        for suffix, _ in _KEY_UNITS:
            rest = rest.removesuffix(suffix)
        return "elasticity of " + rest.replace("_", " ")
    for suffix, unit in _KEY_UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            return f"{key.removesuffix(suffix).replace('_', ' ')} [{unit}]"
    return key.replace("_", " ")


def _generic_value(v: Any) -> str:
    if isinstance(v, float):
        return fmt(v, ".6g") if math.isfinite(v) else fmt(v)
    if isinstance(v, list | tuple) and all(not isinstance(x, dict | list | tuple) for x in v):
        return ", ".join(_generic_value(x) for x in v)
    if (
        isinstance(v, dict)
        and {"start", "stop"} <= set(v)
        and set(v) <= {"start", "stop", "num", "step"}
    ):
        # a parameter's range
        span = f"{_generic_value(v['start'])} to {_generic_value(v['stop'])}"
        if v.get("num") is not None:
            return f"{span}, {v['num']} values"
        return f"{span} by {_generic_value(v.get('step'))}"
    if isinstance(v, dict) and all(not isinstance(x, dict | list | tuple) for x in v.values()):
        return "; ".join(f"{k} = {_generic_value(x)}" for k, x in v.items())
    if isinstance(v, dict | list | tuple):
        import json

        return json.dumps(v, default=str, separators=(", ", ": "))[:2000]
    return fmt(v)


def _empty(v: Any) -> bool:
    """A summary value with nothing to show: None, or an empty list or table."""
    return v is None or (isinstance(v, dict | list | tuple) and not v)


def _study_block(key: str, value: Any, depth: int = 0) -> dict[str, Any]:
    """A summary value as a block: ``kv`` (key/value table), ``table`` (list of dicts), ``text``.

    Keys become headings with their units (:func:`_heading`); values that hold
    nothing (a grid study's samples and seed, an empty list of notes) are left out.
    """
    title = _heading(key) if depth else key  # the top block is the study's own name
    inner_dicts = (
        isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values())
    )
    if inner_dicts and all(
        not isinstance(x, dict | list) for v in value.values() for x in v.values()
    ):
        # a table keyed twice (a correlation matrix, at any depth: it was JSON at the third)
        cols: list[str] = []
        for v in value.values():
            cols += [c for c in v if c not in cols]
        rows = [[str(k), *[_generic_value(v.get(c)) for c in cols]] for k, v in value.items()]
        return {
            "kind": "table",
            "title": title,
            "columns": ["", *map(_heading, cols)],
            "rows": rows[:MAX_STUDY_ROWS],
            "more": max(0, len(rows) - MAX_STUDY_ROWS),
        }
    if isinstance(value, dict) and depth < 2:
        scal = {
            k: v for k, v in value.items() if not isinstance(v, dict | list) and v not in (None, "")
        }
        rest = {k: v for k, v in value.items() if isinstance(v, dict | list) and not _empty(v)}
        blocks = []
        if scal:
            blocks.append(
                {
                    "kind": "kv",
                    "title": "",
                    "rows": [
                        {"key": _heading(k), "value": _generic_value(v)} for k, v in scal.items()
                    ],
                }
            )
        for k, v in rest.items():
            blocks.append(_study_block(k, v, depth + 1))
        return {"kind": "group", "title": title, "blocks": blocks}
    if isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
        cols = []
        for x in value:
            cols += [c for c in x if c not in cols]
        rows = [[_generic_value(x.get(c)) for c in cols] for x in value]
        return {
            "kind": "table",
            "title": title,
            "columns": [_heading(c) for c in cols],
            "rows": rows[:MAX_STUDY_ROWS],
            "more": max(0, len(rows) - MAX_STUDY_ROWS),
        }
    return {
        "kind": "kv",
        "title": "",
        "rows": [{"key": _heading(key), "value": _generic_value(value)}],
    }


def _studies(sr: ScenarioResult) -> list[dict[str, Any]]:
    """Each study's ``summary()`` rendered generically (no shape agreed beyond a dict)."""
    # lazy: a module of the results layer report.py otherwise names for its types only
    from evsim.runs.results import study_summaries

    out = []
    for i, (st, summary) in enumerate(zip(sr.studies, study_summaries(sr), strict=True)):
        if not isinstance(summary, dict):
            raise TypeError(
                f"study {i}: summary() returned {type(summary).__name__}, expected a dict"
            )
        name = str(
            summary.get("name") or summary.get("id") or getattr(st, "name", "") or f"study {i + 1}"
        )
        kind = str(summary.get("kind") or getattr(st, "kind", "") or "")
        top = _study_block(name, summary)
        out.append(
            {
                "name": name,
                "kind": kind,
                "key": f"study-{i + 1}-{slug(name)}",
                "calibration": kind == "calibration"
                or "fitted" in summary
                or "residuals" in summary,
                "blocks": top["blocks"] if top["kind"] == "group" else [top],
                "summary": summary,
            }
        )
    return out


# --------------------------------------------------------------------------- findings


def _trace_miss_meaning(policies: set[str]) -> str:
    """What a run that asks for more than its car can do reports, under each policy it uses."""
    said = {
        "ignore": "under 'ignore' a run prices the speeds the car cannot drive",
        "follow": "under 'follow' a run drives what the car can, slower and shorter than its "
        "input (the largest speed deficit is in the table)",
    }
    text = "; ".join(said[p] for p in sorted(policies) if p in said)
    return text[:1].upper() + text[1:]


def _recovered_pct(o: RunOutcome) -> float | None:
    """Recovered energy as a share of the traction energy [%]; None for a run with no traction
    (downhill all the way: a share of nothing, once printed as 5e17 %)."""
    r = o.result
    if not r.traction_j > 1e-9 * max(abs(r.cell_energy_j), abs(r.recovered_j), 1.0):
        return None
    return r.recovered_j / r.traction_j * 100.0


def _findings(ctx: dict[str, Any], sr: ScenarioResult) -> list[dict[str, str]]:
    out: list[dict[str, str]] = []
    rows = [r for r in sr.check or () if r["deviation_pct"] is not None]
    if sr.check is not None and not rows:
        # another car than the paper's (or another speed): the paper printed no value to compare
        out.append(
            {
                "text": f"Analytic check at {ctx['check']['speed_kmh']} km/h: evsim's values of the "
                f"{len(sr.check)} quantities for this vehicle, with no deviations: the reference "
                "values are the e2o's.",
                "cls": "",
            }
        )
    elif sr.check is not None:
        worst = max(rows, key=lambda r: abs(r["deviation_pct"]))
        ex = [r for r in sr.check if r["deviation_exact_pct"] is not None]
        worst_ex = max(ex, key=lambda r: abs(r["deviation_exact_pct"])) if ex else None
        n_ok = sum(tolerance_class(r["deviation_pct"]) == "ok" for r in rows)
        text = (
            f"Analytic check at {ctx['check']['speed_kmh']} km/h: {n_ok} of {len(rows)} quantities within "
            f"{TOL_OK_PCT:g} % of the paper's printed values (largest: {worst['symbol']} "
            f"{fmt_dev(worst['deviation_pct'])})"
        )
        if worst_ex is not None:
            text += (
                f"; against the paper's formulas evaluated without rounding the largest deviation is "
                f"{fmt_dev(worst_ex['deviation_exact_pct'])} ({worst_ex['symbol']})"
            )
        slips = [r["symbol"] for r in sr.check if r["flag"]]
        if slips:
            text += f". Rows where the paper rounds or slips are flagged ({', '.join(slips)})."
        out.append({"text": text, "cls": tolerance_class(worst["deviation_pct"])})
    cells = []
    for o in sr.runs:
        s = o.summary()
        for lab, d in (s["range_deviation_pct"] or {}).items():
            if d is not None:
                cells.append((d, s["name"] or o.id, lab))
    if cells:
        worst_c = max(cells, key=lambda c: abs(c[0]))
        by = {k: sum(tolerance_class(c[0]) == k for c in cells) for k in ("ok", "warn", "bad")}
        out.append(
            {
                "text": f"{ctx['table2']['title'].split(':')[0]}: of {len(cells)} ranges, "
                f"{by['ok']} within {TOL_OK_PCT:g} % of the {ctx['refs']['word']}, "
                f"{by['warn']} within {TOL_WARN_PCT:g} %, {by['bad']} beyond; the largest deviation is "
                f"{fmt_dev(worst_c[0])} ({worst_c[1]}, {worst_c[2]} %).",
                "cls": tolerance_class(worst_c[0]),
            }
        )
    t3 = [
        v
        for v in sr.variations
        if v["change_pct"] is not None and v["reference_change_pct"] is not None
    ]
    if t3:
        agree = sum((v["change_pct"] > 0) == (v["reference_change_pct"] > 0) for v in t3)
        worst_v = max(t3, key=lambda v: abs(v["change_pct"] - v["reference_change_pct"]))
        out.append(
            {
                "text": f"{ctx['table3_title'].split(':')[0]}: the change has the {ctx['refs']['word']}'s sign "
                f"in {agree} of {len(t3)} rows; "
                f"the largest difference in the change is "
                f"{worst_v['change_pct'] - worst_v['reference_change_pct']:+.1f} percentage points "
                f"({worst_v['label']}, {worst_v['run']}: {fmt_dev(worst_v['change_pct'])} against "
                f"{fmt_dev(worst_v['reference_change_pct'])}).",
                "cls": "ok" if agree == len(t3) else "bad",
            }
        )
    er = [(o, o.result.distance_m / 1000.0) for o in sr.runs if o.result.distance_m > 0]
    if er:
        per_km = [(o.result.cell_energy_j / 3600.0 / km, o) for o, km in er]
        lo, hi = min(per_km, key=lambda p: p[0]), max(per_km, key=lambda p: p[0])
        shares = [(p, o) for o, _ in er if (p := _recovered_pct(o)) is not None]
        share, rec = max(shares, key=lambda x: x[0]) if shares else (None, None)
        if len(er) == 1:
            text = (
                f"Energy from the cells: {lo[0]:.1f} Wh/km ({lo[1].spec.name or lo[1].id}); "
                + (
                    f"recuperation returns {share:.0f} % of the traction energy. "
                    if share is not None
                    else "it delivered no traction energy to the wheels. "
                )
                + f"Where it goes: {ctx['table2']['title']}, the energy table and figure."
            )
        else:
            text = (
                f"Energy from the cells: {lo[0]:.1f} Wh/km ({lo[1].spec.name or lo[1].id}) to "
                f"{hi[0]:.1f} Wh/km ({hi[1].spec.name or hi[1].id}); "
                + (
                    f"recuperation returns up to {share:.0f} % of the traction energy "
                    f"({rec.spec.name or rec.id}). "
                    if share is not None and rec is not None
                    else "no run delivered traction energy to the wheels. "
                )
                + (
                    "Where it goes, run by run: Table II's energy table and figure."
                    if ctx["table2"]["title"].startswith("Table II")
                    else f"Where it goes, run by run: {ctx['table2']['title']}, the energy table and figure."
                )
            )
        out.append({"text": text, "cls": ""})
    for source, what in (("paper", "Claims of the paper"), ("evsim", "evsim's inferences")):
        cs = [c for c in sr.claims or [] if c.get("source", "paper") == source]
        if not cs:
            continue
        held = sum(c["holds"] is True for c in cs)
        failed = [c["claim"] for c in cs if c["holds"] is False]
        out.append(
            {
                "text": f"{what}: {held} of {len(cs)} hold"
                + (f"; failing: {'; '.join(failed)}" if failed else "")
                + ".",
                "cls": "ok" if held == len(cs) else "bad",
            }
        )
    miss = [r for r in ctx["trace"]["rows"] if r["reachable"]["text"] == "no" and not r["variant"]]
    miss_v = [r for r in ctx["trace"]["rows"] if r["reachable"]["text"] == "no" and r["variant"]]
    if miss or miss_v:
        out.append(
            {
                "text": "Trace miss: "
                + "; ".join(
                    f"{r['run']} asks for {r['max_target']} km/h, the vehicle reaches {r['top']} km/h "
                    f"(policy '{r['policy']}')"
                    for r in miss
                )
                + (f"; and {len(miss_v)} Table III variant run(s)" if miss_v else "")
                + ". "
                + _trace_miss_meaning({r["policy"] for r in miss + miss_v})
                + "; see Trace miss.",
                "cls": "warn",
            }
        )
    if sr.performance is not None and ctx["performance"]:
        r0 = ctx["performance"]["rows"][0]
        out.append(
            {
                "text": f"Performance: {r0['quantity']} in {r0['evsim']} s"
                + (
                    f" (reference {r0['reference']} s, {r0['dev']['text']})"
                    if sr.performance.get("maker_accel_time_s")
                    else ""
                )
                + f"; largest climbable slope {fmt(sr.performance.get('max_gradeability_pct'), '.1f')} %.",
                "cls": r0["dev"]["cls"],
            }
        )
    if ctx["studies"]:
        out.append(
            {
                "text": f"{len(ctx['studies'])} parameter stud{'y' if len(ctx['studies']) == 1 else 'ies'}: "
                + ", ".join(s["name"] for s in ctx["studies"])
                + ".",
                "cls": "",
            }
        )
    return out


# --------------------------------------------------------------------------- validation


def _pct(x: float | None) -> str:
    return DASH if x is None or not math.isfinite(x) else f"{x:.2f} %"


def _trip_conditions(o: RunOutcome) -> str:
    """The road and the extra load a trip's run had ("wet road, +160 kg"); a dagger where
    the trip's notes set them (:func:`evsim.runs.runner.apply_trip_notes`)."""
    parts = ["wet road" if o.vehicle.environment.road_wet else "dry road"]
    if o.spec.payload_kg:
        parts.append(f"+{o.spec.payload_kg:g} kg")
    from_notes = bool(o.trip_notes and o.trip_notes["applied"])
    return ", ".join(parts) + (" \u2020" if from_notes else "")


def _validation(sr: ScenarioResult) -> dict[str, Any] | None:
    """The section "Validation against measured trips": None unless some run has a log.

    Every value comes from the runs' ``measured``, ``simulated`` and
    ``deviation_pct`` (what ``results.json`` holds); the season from the trip
    set's index where it says (:func:`evsim.output.figures.trip_season`).
    """
    rows = F.validation_rows(sr)
    if not rows:
        return None
    table = []
    for r in rows:
        d = r.soc_end_diff_pts
        table.append(
            {
                "run": r.run,
                "trip": r.trip,
                "season": r.season or DASH,
                "distance": fmt(r.distance_km, ".2f"),
                "measured": fmt(r.energy_measured_wh, ".0f"),
                "simulated": fmt(r.energy_simulated_wh, ".0f"),
                "dev": dev_cell(r.deviation_pct),
                "soc_measured": fmt(
                    None if r.soc_end_measured is None else r.soc_end_measured * 100.0, ".1f"
                ),
                "soc_simulated": fmt(
                    None if r.soc_end_simulated is None else r.soc_end_simulated * 100.0, ".1f"
                ),
                "soc_diff": DASH if d is None else f"{d:+.1f}",
                "hvac": r.hvac,
                "conditions": _trip_conditions(r.outcome),
            }
        )
    rated = [r for r in rows if r.deviation_pct is not None]
    summary = []
    for label, rs, total in F.summary_groups(rated):
        devs = [float(r.deviation_pct or 0.0) for r in rs]
        soc = [abs(d) for r in rs if (d := r.soc_end_diff_pts) is not None]
        w = F.worst_trip(rs)
        summary.append(
            {
                "group": label,
                "total": total,
                "n": str(len(rs)),
                "mean_abs": _pct(statistics.fmean(abs(x) for x in devs)),
                "bias": fmt_dev(statistics.fmean(devs)),
                "median": fmt_dev(statistics.median(devs)),
                "worst": dev_cell(None if w is None else w.deviation_pct),
                "worst_trip": "" if w is None else w.trip,
                "soc_abs": fmt(statistics.fmean(soc), ".1f") if soc else DASH,
            }
        )
    w = F.worst_trip(rows)
    seasons = sorted({r.season for r in rows if r.season})
    return {
        "rows": table,
        "summary": summary,
        "n_trips": len({r.trip for r in rows}),
        "n_runs": len(rows),
        "n_rated": len(rated),
        "band_pct": fmt(F.VALIDATION_BAND_PCT, "g"),
        "worst": None
        if w is None
        else {
            "trip": w.trip,
            "run": w.run,
            "dev": fmt_dev(w.deviation_pct),
            "dev_pct": w.deviation_pct,
        },
        "seasons": ", ".join(seasons),
    }


def _validation_finding(v: dict[str, Any]) -> dict[str, str]:
    parts = [
        f"{s['group']}: mean |dev| {s['mean_abs']}, median {s['median']}, worst "
        f"{s['worst']['text']} ({s['worst_trip']})"
        for s in v["summary"]
        if s["total"]
    ]
    w = v["worst"]
    if not parts:
        return {
            "text": f"Validation: {v['n_runs']} run(s) of logged trips, none with a like-for-like "
            "reference (a run that repeats its log has none). See Validation against measured trips.",
            "cls": "",
        }
    return {
        "text": f"Validation against {v['n_trips']} measured trip(s) ({v['n_runs']} run(s)), pack "
        f"energy simulated against measured: " + "; ".join(parts) + ". "
        "See Validation against measured trips.",
        "cls": tolerance_class(w["dev_pct"] if w else None),
    }


def report_context(sr: ScenarioResult) -> dict[str, Any]:
    """Everything the templates print, formatted once (HTML and PDF show the same strings)."""
    sc = sr.scenario
    ctx: dict[str, Any] = {
        "title": sc.title or sc.name,
        "name": sc.name,
        "description": sc.description,
        "reference": sc.reference,
        "version": __version__,
        "tol_legend": TOL_LEGEND if F.is_paper(sr) else TOL_LEGEND_OWN,
        "tol_colours": TOL_COLOURS,
        "vehicle": _vehicle(sr),
        "check": _check(sr),
        "table2": _table2(sr),
        "table3": _table3(sr),
        "refs": _refs(sr),
        "claims": _claims(sr),
        "performance": _performance(sr),
        "trace": _trace(sr),
        "assumptions": _assumptions(sr),
        "repro": _repro(sr),
        "studies": _studies(sr),
        "energy": _energy(sr),
        "validation": _validation(sr),
    }
    paper = ctx["refs"]["paper"]
    ctx["table3_title"] = (
        "Table III: one parameter changed"
        if paper and ctx["refs"]["table3"]
        else "One parameter changed"
    )
    ctx["assumptions_title"] = (
        "Assumptions where the paper is silent" if paper else "Assumptions and modelling choices"
    )
    ctx["timeseries_intro"] = (
        "evsim's versions of the paper's Fig. 12\u201317, for every drive cycle"
        if paper
        else "Every drive cycle"
    )
    ctx["findings"] = _findings(ctx, sr)
    # every warning results.json carries, scenario's first (issue 14: never only in the JSON)
    ctx["warnings"] = [{"run": run or "scenario", "text": line} for run, line in sr.all_warnings()]
    if ctx["validation"] is not None:
        ctx["findings"].append(_validation_finding(ctx["validation"]))
    return ctx


def _energy(sr: ScenarioResult) -> dict[str, Any]:
    kinds = [
        (k, lab)
        for k, lab in ENERGY_ORDER
        if any(
            abs(o.result.totals_j.get(k, 0.0)) > 1e-6 * max(o.result.cell_energy_j, 1.0)
            for o in sr.runs
        )
    ]
    rows = []
    for o in sr.runs:
        km = o.result.distance_m / 1000.0
        if km <= 0:
            continue
        rows.append(
            {
                "run": o.spec.name or o.id,
                "values": [fmt(o.result.totals_j[k] / 3600.0 / km, ".1f") for k, _ in kinds],
                "total": fmt(o.result.cell_energy_j / 3600.0 / km, ".1f"),
                "recovered": fmt(o.result.recovered_j / 3600.0 / km, ".1f"),
                "recovered_pct": fmt(_recovered_pct(o), ".0f"),
            }
        )
    note = (
        "Energy drawn from the cells per km over the whole run, by where it ends up (the engine's "
        "energy balance): aero = aerodynamic drag, rolling = rolling resistance, bearing = bearing "
        "friction, grade = climbing, kinetic = net change of kinetic energy, brakes = friction brakes, "
        "battery R = loss in the internal resistance, unmet = demand the pack could not deliver. "
        "Recovered: energy recuperation fed into the motor at its shaft (before the motor's and "
        "the pack's losses), already netted in the columns; recovered / traction: its share of "
        "the energy delivered to the wheels (\u2013 for a run that delivered none)."
    )
    return {"kinds": [lab for _, lab in kinds], "rows": rows, "note": note}


# --------------------------------------------------------------------------- figures

#: Where figures go: sections of the report in the order they appear ("other" last).
FIGURE_SECTIONS = ("vehicle", "table2", "validation", "timeseries", "table3", "other")


def prepare_figures() -> None:
    """Load what drawing the figures needs (matplotlib, its SVG writer: about 1 s of import):
    what a process forked before the runs does while they run (:func:`evsim.output.alongside.early`)."""
    import cycler  # noqa: F401
    import matplotlib.backends.backend_svg
    import matplotlib.figure  # noqa: F401


def draw_scenario_figures(sr: ScenarioResult) -> tuple[list[ReportFigure], dict[str, float]]:
    """The scenario's figures (:func:`evsim.output.figures.scenario_figures`) and the time
    each took [s]: what a process drawing them for :func:`render_report` hands back."""
    timings: dict[str, float] = {}
    return F.scenario_figures(sr, timings), timings


def report_figures(
    sr: ScenarioResult,
    ctx: dict[str, Any],
    timings: dict[str, float] | None = None,
    drawn: Callable[[], tuple[list[ReportFigure], dict[str, float]]] | None = None,
) -> dict[str, list[ReportFigure]]:
    """The figures of each section: ``{"vehicle": [...], "table2": [...], ...}``.

    ``drawn``: where the scenario's figures come from when another process draws
    them (it returns :func:`draw_scenario_figures`'s pair); None: drawn here.
    """
    figs, drawn_times = draw_scenario_figures(sr) if drawn is None else drawn()
    if timings is not None:
        timings.update(drawn_times)
    by: dict[str, list[ReportFigure]] = {k: [] for k in FIGURE_SECTIONS}
    place = {
        "motor_map": "vehicle",
        "soc-full": "table2",
        "energy-split": "table2",
        "table3": "table3",
        "gear-ratio": "table3",
    }
    for f in figs:
        default = "validation" if f.key.startswith("val-") else "other"
        by[place.get(f.key, "timeseries" if f.key.startswith("ts-") else default)].append(f)
    for st in ctx["studies"]:
        t = time.perf_counter()
        sf = F.with_rc(lambda st=st: F.study_figures(st["name"], st["key"], st["summary"]))
        if timings is not None:
            timings[f"figure:{st['key']}"] = time.perf_counter() - t
        st["figures"] = sf
    return by


def _numbered(ctx: dict[str, Any], by: dict[str, list[ReportFigure]]) -> dict[str, int]:
    """Figure numbers in the order the templates place them."""
    order = [
        *by["vehicle"],
        *by["table2"],
        *by["validation"],
        *by["timeseries"],
        *by["table3"],
        *(f for st in ctx["studies"] for f in st.get("figures", [])),
        *by["other"],
    ]
    return {f.key: i for i, f in enumerate(order, start=1)}


# --------------------------------------------------------------------------- render


def render_html(
    ctx: dict[str, Any], figs: dict[str, list[ReportFigure]], nums: dict[str, int]
) -> str:
    return (
        html_environment()
        .get_template("report.html.j2")
        .render(
            **ctx,
            figs=figs,
            fignum=nums,
            css=(TEMPLATES / "report.css").read_text(encoding="utf-8"),
        )
    )


def render_typst(
    ctx: dict[str, Any], figs: dict[str, list[ReportFigure]], nums: dict[str, int]
) -> str:
    env = typst_environment()
    return env.get_template("report.typ.j2").render(**ctx, figs=figs, fignum=nums)


def font_dirs() -> list[str]:
    """Fonts for the PDF: matplotlib's DejaVu files (the figures' font), nothing from the system."""
    import matplotlib

    return [str(Path(matplotlib.get_data_path()) / "fonts" / "ttf")]


def compile_pdf(source: str, figures: Iterable[ReportFigure], out: Path) -> None:
    """Typst source + SVG figures -> ``out`` (fonts embedded, no date: identical inputs, identical bytes)."""
    import typst

    with tempfile.TemporaryDirectory(prefix="evsim-typst-") as d:
        root = Path(d)
        for f in figures:
            (root / f"{f.key}.svg").write_text(f.svg, encoding="utf-8")
        main = root / "report.typ"
        main.write_text(source, encoding="utf-8")
        pdf, warns = typst.compile_with_warnings(
            str(main),
            root=str(root),
            font_paths=font_dirs(),
            ignore_system_fonts=True,
            format="pdf",
        )
    for w in warns:  # the template compiles without warnings: a new one is worth seeing
        warnings.warn(f"typst: {w.message}", stacklevel=2)
    out.write_bytes(pdf)


def _all_figures(figs: dict[str, list[ReportFigure]], ctx: dict[str, Any]) -> list[ReportFigure]:
    out = [f for fs in figs.values() for f in fs]
    for st in ctx["studies"]:
        out += st.get("figures", [])
    return out


def render_report(
    sr: ScenarioResult,
    html_path: Path | str | None,
    pdf_path: Path | str | None,
    *,
    timings: dict[str, float] | None = None,
    figures: Callable[[], tuple[list[ReportFigure], dict[str, float]]] | None = None,
) -> dict[str, float]:
    """Write ``report.html`` and/or ``report.pdf`` for ``sr``; return the time of each stage [s].

    Either path may be ``None`` to skip that file. Figures are drawn once and
    shared by both: here, or by ``figures`` (a process drawing them alongside,
    see :func:`draw_scenario_figures`), asked for once the tables are made.
    ``timings["figures"]`` is then the wait for them.
    """
    tm: dict[str, float] = {} if timings is None else timings
    if html_path is None and pdf_path is None:
        return tm
    t0 = time.perf_counter()
    ctx = report_context(sr)
    tm["context"] = time.perf_counter() - t0
    t = time.perf_counter()
    ftimes: dict[str, float] = {}
    figs = report_figures(sr, ctx, ftimes, figures)
    nums = _numbered(ctx, figs)
    tm["figures"] = time.perf_counter() - t
    tm.update(ftimes)
    if html_path is not None:
        t = time.perf_counter()
        Path(html_path).write_text(render_html(ctx, figs, nums), encoding="utf-8")
        tm["html"] = time.perf_counter() - t
    if pdf_path is not None:
        t = time.perf_counter()
        src = render_typst(ctx, figs, nums)
        compile_pdf(src, _all_figures(figs, ctx), Path(pdf_path))
        tm["pdf"] = time.perf_counter() - t
    tm["total"] = time.perf_counter() - t0
    return tm
