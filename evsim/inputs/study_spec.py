"""The ``[[studies]]`` section of a scenario: its form (:data:`STUDY_SPEC`) and its checks.

Part of the scenario format, so it lives with the readers: :mod:`evsim.inputs.scenario`
validates a scenario's studies with it before anything runs, and
:mod:`evsim.studies.study` runs them. Imports: the spec nodes and the foundation only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from evsim.errors import ScenarioError, did_you_mean
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.spec import MAX_NAME_CHARS, AnyOf, Bool, List, Num, Str, Table
from evsim.model.components import BOOL_PATHS

KINDS = ("oat", "grid", "random", "calibration")
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "triangular")
#: Largest number of variants one study may ask for (per base run), whatever its kind:
#: the values of an oat study (summed), of a grid (multiplied), a random study's samples.
#: A million summaries fit in well under a gigabyte; the memory budget
#: (:mod:`evsim.runs.cost`) may refuse less.
MAX_VARIANTS = 1_000_000
#: Most values one parameter's ``range`` may expand to (``num``, or (stop - start) / step + 1).
MAX_RANGE_VALUES = 1_000_000
#: A Dask scheduler's address as Dask parses it: an optional scheme of those that reach
#: another process (tcp, tls, ws, wss, ucx), a host name, IPv4 or bracketed IPv6 address,
#: and a port. Checked before anything runs; an address Dask then cannot reach, or a
#: server that is not a Dask scheduler, is refused when the study connects.
SCHEDULER_PATTERN = (
    r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]):[0-9]{1,5}"
)
SCHEDULER_EXPECTED = (
    "a Dask scheduler address, [SCHEME://]HOST:PORT with SCHEME tcp, tls, ws, wss or ucx "
    "(e.g. tcp://host:8786)"
)

PARAMETER_SPEC = Table(
    doc="A parameter of a study, by path",
    fields={
        "path": Str(doc="Parameter path, e.g. drivetrain.gear_ratio or road.slope_pct"),
        "values": List(
            item=AnyOf(options=(Num(allow_inf=True), Bool()), expected="a number or a boolean"),
            doc="Values (oat, grid)",
            default=None,
            min_items=1,
        ),
        "range": Table(
            doc="Evenly spaced values from start to stop (oat, grid): num values, or every step",
            default=None,
            fields={
                "start": Num(),
                "stop": Num(),
                "num": Num(integer=True, minimum=2, maximum=MAX_RANGE_VALUES, default=None),
                "step": Num(minimum=0.0, exclusive_minimum=True, default=None),
            },
        ),
        "distribution": Str(
            doc="Sampling distribution (random)", choices=DISTRIBUTIONS, default=None
        ),
        "mean": Num(doc="normal: mean", default=None),
        "std": Num(
            doc="normal: standard deviation", minimum=0.0, exclusive_minimum=True, default=None
        ),
        "median": Num(doc="lognormal: median", minimum=0.0, exclusive_minimum=True, default=None),
        "sigma": Num(
            doc="lognormal: standard deviation of the logarithm",
            minimum=0.0,
            exclusive_minimum=True,
            default=None,
        ),
        "mode": Num(doc="triangular: mode", default=None),
        "low": Num(
            doc="Lower bound: uniform/triangular support, truncation (normal, lognormal), calibration bound",
            default=None,
        ),
        "high": Num(doc="Upper bound (as low)", default=None),
        "initial": Num(doc="calibration: start value (default: the base run's)", default=None),
        "label": Str(doc="Display name", default=""),
    },
)
TARGET_SPEC = Table(
    doc="A reference result a calibration fits to",
    fields={
        "run": Str(doc="Run id"),
        "set": Table(
            doc="Parameters set for this target only (a Table III row), by path",
            values=AnyOf(options=(Num(allow_inf=True), Bool()), expected="a number or a boolean"),
            default=None,
        ),
        "range_km": Table(
            doc='Reference range by consumption label ("80" = SOC 0.2)',
            values=Num(unit="km", minimum=0.0, exclusive_minimum=True),
            key_pattern=r"\d+(\.\d+)?",
            default=None,
        ),
        "energy_wh_per_km": Num(
            unit="Wh/km", doc="Reference energy per km at the terminals", minimum=0.0, default=None
        ),
        "weight": Num(
            doc="Weight of the residual", minimum=0.0, exclusive_minimum=True, default=1.0
        ),
        "label": Str(default=""),
        "source": Str(default=""),
    },
)
STUDY_SPEC = Table(
    doc="A parameter study: oat, grid, random or calibration, on base runs of this scenario",
    fields={
        "name": Str(
            doc="Name (letters, digits, _ and -); names the output files",
            max_chars=MAX_NAME_CHARS,
        ),
        "kind": Str(choices=KINDS, doc="oat, grid, random or calibration"),
        "runs": List(item=Str(), doc="Base run ids", min_items=1),
        "parameters": List(item=PARAMETER_SPEC, doc="The parameters, by path", min_items=1),
        "description": Str(default=""),
        "samples": Num(
            doc="random: number of draws",
            integer=True,
            minimum=1,
            maximum=MAX_VARIANTS,
            default=None,
        ),
        "seed": Num(
            doc="random: seed of the generator (default 0)", integer=True, minimum=0, default=None
        ),
        "record": List(
            item=AnyOf(
                options=(
                    Num(integer=True, minimum=0),
                    Table(
                        values=AnyOf(
                            options=(Num(allow_inf=True), Bool()), expected="a number or a boolean"
                        )
                    ),
                ),
                expected="a variant index or a table of parameter values",
            ),
            doc="Variants whose time series are kept (an index, or {path = value, ...})",
            default=[],
        ),
        "elasticity_step_pct": Num(
            unit="%",
            doc="Step of the central differences around the base",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=50.0,
            default=1.0,
        ),
        "threshold": Str(
            doc='Range label ranked in the tornado, one of its runs\' (default "80" where they '
            "have it, else their first)",
            default=None,
        ),
        "workers": Num(
            doc="Local processes (default: evsim --workers or all cores; more than the cores share them)",
            integer=True,
            minimum=1,
            default=None,
        ),
        "scheduler": Str(
            doc="Dask scheduler address, e.g. tcp://host:8786 (evsim --scheduler wins)",
            default=None,
            pattern=SCHEDULER_PATTERN,
            pattern_doc=SCHEDULER_EXPECTED,
            max_chars=1000,
        ),
        "chunk_cells": Num(
            doc="Kernel cells per chunk (bounds memory per worker)",
            integer=True,
            minimum=1000,
            default=None,
        ),
        "targets": List(item=TARGET_SPEC, doc="calibration: reference results", default=None),
        "targets_from": List(
            item=Str(choices=("references", "variations")),
            doc="calibration: also fit the runs' references and the scenario's variations (Table III rows) on these runs",
            default=["references", "variations"],
        ),
        "residual": Str(
            choices=("relative", "absolute"), doc="calibration: residual form", default="relative"
        ),
        "max_evaluations": Num(integer=True, minimum=1, default=200),
        "vehicle_name": Str(doc="calibration: name of the calibrated vehicle", default=None),
    },
)


# --------------------------------------------------------------------------- checking


#: A parameter's keys that say how it is varied, by study kind (path and label are any
#: kind's): a key of another kind would be ignored, so it is refused (a probe's random
#: parameter with values = [1, 2] ran on, its values never read nor checked).
_PARAMETER_KEYS_OF = {
    "oat": ("values", "range"),
    "grid": ("values", "range"),
    "random": ("distribution", "mean", "std", "median", "sigma", "mode", "low", "high"),
    "calibration": ("low", "high", "initial"),
}
_PARAMETER_KEYS_ANY = tuple(dict.fromkeys(k for ks in _PARAMETER_KEYS_OF.values() for k in ks))
#: A study's keys that only some kinds read (those without a default; the others' defaults
#: cannot be told from a value written out).
_STUDY_KEYS_OF = {
    "samples": ("random",),
    "seed": ("random",),
    "targets": ("calibration",),
    "vehicle_name": ("calibration",),
}


def _an(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def same_label(a: str, b: str) -> bool:
    """Whether two range labels ("80", "80.0", "99.5") name one threshold."""
    try:
        return abs(float(a) - float(b)) < 1e-9
    except ValueError:
        return False


def labels_expected(labels: list[str], otherwise: str) -> str:
    """What a label must be, for a refusal: one of the run's ``labels``, or ``otherwise``
    when it reports none."""
    if not labels:
        return otherwise
    return f"one of {', '.join(map(repr, labels))} (its stop.soc as % consumed)"


def check_studies(
    studies: list[dict[str, Any]],
    run_ids: list[str],
    file: str,
    run_labels: dict[str, list[str]] | None = None,
) -> None:
    """Semantic checks of the studies of a scenario (the spec has checked the form).

    ``run_labels``: each run's range labels (its SOC thresholds as % consumed), against
    which a study's ``threshold`` is checked (None: not checked).
    """
    paths = all_parameter_paths()
    names: set[str] = set()
    for i, st in enumerate(studies):
        key = f"studies[{i}]"
        name = st["name"]
        if not name or not all(c.isalnum() or c in "_-" for c in name):
            raise ScenarioError(
                "study name may hold only letters, digits, '_' and '-'",
                file=file,
                key=f"{key}.name",
                value=name,
                expected="e.g. gear_sweep",
            )
        if name in names:
            raise ScenarioError(
                "duplicate study name",
                file=file,
                key=f"{key}.name",
                value=name,
                expected="unique names",
            )
        names.add(name)
        for j, rid in enumerate(st["runs"]):
            if rid not in run_ids:
                raise ScenarioError(
                    f"unknown run id{did_you_mean(rid, run_ids)}",
                    file=file,
                    key=f"{key}.runs[{j}]",
                    value=rid,
                    expected=f"one of {', '.join(run_ids)}",
                )
        if run_labels is not None:
            # the tornado's label, and a calibration target's ranges (a probe: validate
            # passed a target label the run refused after its runs), against the runs'
            wanted = [
                (rid, st["threshold"], f"{key}.threshold", "or no threshold")
                for rid in st["runs"]
                if st.get("threshold") is not None
            ] + [
                (t.get("run"), lab, f"{key}.targets[{j}].range_km", "at that threshold")
                for j, t in enumerate(st.get("targets") or [])
                for lab in t.get("range_km") or {}
            ]
            for rid, lab, at, otherwise in wanted:
                labels = run_labels.get(rid, [])
                if not any(same_label(lab, have) for have in labels):
                    raise ScenarioError(
                        f"run {rid!r} reports no range at this label",
                        file=file,
                        key=at,
                        value=lab,
                        expected=labels_expected(
                            labels, f"a run with a SOC stop (stop.soc), {otherwise}"
                        ),
                    )
        seen: set[str] = set()
        kind = st["kind"]
        for k, kinds in _STUDY_KEYS_OF.items():
            if st.get(k) is not None and kind not in kinds:
                raise ScenarioError(
                    f"{k} does not apply to {_an(kind)} study",
                    file=file,
                    key=f"{key}.{k}",
                    value=st[k],
                    expected=f"{k} in a study of kind {' or '.join(map(repr, kinds))}, or no {k}",
                )
        for j, p in enumerate(st["parameters"]):
            pk = f"{key}.parameters[{j}]"
            path = p["path"]
            unused = [k for k in _PARAMETER_KEYS_ANY if p.get(k) is not None]
            unused = [k for k in unused if k not in _PARAMETER_KEYS_OF[kind]]
            if unused:
                raise ScenarioError(
                    f"{unused[0]} does not apply to a parameter of {_an(kind)} study",
                    file=file,
                    key=f"{pk}.{unused[0]}",
                    value=p[unused[0]],
                    expected=f"for kind = {kind!r}: {', '.join(_PARAMETER_KEYS_OF[kind])}",
                )
            if path not in paths and path not in BOOL_PATHS:
                raise ScenarioError(
                    f"unknown parameter{did_you_mean(path, [*paths, *BOOL_PATHS])}",
                    file=file,
                    key=f"{pk}.path",
                    value=path,
                    expected="a parameter path such as vehicle.mass_kg, drivetrain.gear_ratio or road.slope_pct",
                )
            if path in seen:
                raise ScenarioError(
                    "parameter listed twice",
                    file=file,
                    key=f"{pk}.path",
                    value=path,
                    expected="each path once",
                )
            seen.add(path)
            _check_parameter(kind, p, path, paths.get(path), file, pk)
        if kind == "random" and st["samples"] is None:
            raise ScenarioError(
                "a random study needs a number of samples",
                file=file,
                key=f"{key}.samples",
                expected="e.g. samples = 1000",
            )
        if kind in ("grid", "oat"):
            total = variant_count(st)
            if total > MAX_VARIANTS:
                raise ScenarioError(
                    f"the {'grid' if kind == 'grid' else 'oat study'} has {total:.0f} variants per run",
                    file=file,
                    key=f"{key}.parameters",
                    expected=f"at most {MAX_VARIANTS} (fewer values"
                    + (", or kind = random)" if kind == "grid" else ")"),
                )
        if kind == "calibration":
            for j, t in enumerate(st["targets"] or []):
                tk = f"{key}.targets[{j}]"
                if t["run"] not in run_ids:
                    raise ScenarioError(
                        f"unknown run id{did_you_mean(t['run'], run_ids)}",
                        file=file,
                        key=f"{tk}.run",
                        value=t["run"],
                        expected=f"one of {', '.join(run_ids)}",
                    )
                if not t["range_km"] and t["energy_wh_per_km"] is None:
                    raise ScenarioError(
                        "a target needs a value",
                        file=file,
                        key=tk,
                        expected="range_km or energy_wh_per_km",
                    )
                for pth in t["set"] or {}:
                    if pth not in paths and pth not in BOOL_PATHS:
                        raise ScenarioError(
                            f"unknown parameter{did_you_mean(pth, list(paths))}",
                            file=file,
                            key=f"{tk}.set.{pth}",
                            expected="a parameter path",
                        )
        for j, r in enumerate(st["record"]):
            if isinstance(r, dict):
                for pth in r:
                    if pth not in seen:
                        raise ScenarioError(
                            f"not a parameter of this study{did_you_mean(pth, seen)}",
                            file=file,
                            key=f"{key}.record[{j}].{pth}",
                            expected=f"one of {', '.join(sorted(seen))}",
                        )


def _check_parameter(
    kind: str, p: dict[str, Any], path: str, node: Num | None, file: str, key: str
) -> None:
    def fail(msg: str, expected: str, value: Any = None) -> ScenarioError:
        return ScenarioError(msg, file=file, key=key, value=value, expected=expected)

    is_bool = path in BOOL_PATHS
    if kind in ("oat", "grid"):
        if (p["values"] is None) == (p["range"] is None):
            raise fail(
                "give the values or a range",
                "values = [...] or range = { start, stop, num | step }",
            )
        if p["range"] is not None:
            r = p["range"]
            if (r["num"] is None) == (r["step"] is None):
                raise fail(
                    "a range needs num or step (one of them)",
                    "range = { start = 7, stop = 11, num = 9 }",
                )
            if is_bool:
                raise fail("a switch takes values, not a range", "values = [true, false]")
        vals = p["values"] if p["values"] is not None else []
        for v in vals:
            if is_bool != isinstance(v, bool):
                raise fail("wrong kind of value", "true/false" if is_bool else "numbers", v)
        if p["range"] is not None:
            _check_range(p["range"], file, f"{key}.range")
        if node is not None:
            # a range's values lie between its first and last: those two stand for all of them
            checked = vals if p["range"] is None else _range_ends(p["range"])
            for v in checked:
                node.check(float(v), f"{key}.values", file)
    elif kind == "random":
        if is_bool:
            raise fail("a switch cannot be sampled", "a numeric parameter")
        d = p["distribution"]
        need = {
            "uniform": ("low", "high"),
            "normal": ("mean", "std"),
            "lognormal": ("median", "sigma"),
            "triangular": ("low", "mode", "high"),
            None: (),
        }[d]
        if d is None:
            raise fail("a random study needs a distribution", f"one of {', '.join(DISTRIBUTIONS)}")
        missing = [k for k in need if p[k] is None]
        if missing:
            raise fail(f"distribution {d} needs {', '.join(missing)}", ", ".join(need))
        lo, hi = p["low"], p["high"]
        if lo is not None and hi is not None and not lo < hi:
            raise fail("bounds not increasing", "low < high", (lo, hi))
        if d == "triangular" and not lo <= p["mode"] <= hi:
            raise fail("mode outside [low, high]", "low <= mode <= high", p["mode"])
        if d == "lognormal" and lo is not None and lo < 0:
            raise fail("a lognormal draw is positive", "low >= 0", lo)
        if node is not None:
            for b in (lo, hi):
                if b is not None:
                    node.check(float(b), f"{key}.low/high", file)
    elif kind == "calibration":
        if is_bool:
            raise fail(
                "a switch cannot be fitted",
                "a numeric parameter (compare the switch's settings as separate studies)",
            )
        if p["low"] is None or p["high"] is None:
            raise fail("a free parameter needs bounds", "low = ..., high = ...")
        if not p["low"] < p["high"]:
            raise fail("bounds not increasing", "low < high", (p["low"], p["high"]))
        if node is not None:
            node.check(float(p["low"]), f"{key}.low", file)
            node.check(float(p["high"]), f"{key}.high", file)
        if p["initial"] is not None and not p["low"] <= p["initial"] <= p["high"]:
            raise fail("start value outside the bounds", "low <= initial <= high", p["initial"])


def range_count(r: dict[str, Any]) -> float:
    """How many values a ``range`` expands to, counted without expanding it.

    ``num``, or ``floor((stop - start) / step) + 1`` (a float: a tiny step
    gives a count far beyond any list, e.g. 2e11 for 900 to 1100 by 1e-9).
    """
    if r["num"] is not None:
        return float(r["num"])
    return math.floor(abs(r["stop"] - r["start"]) / r["step"] + 1e-9) + 1.0


def value_count(p: dict[str, Any]) -> float:
    """How many values an oat/grid parameter takes (its list, or its range), without building them."""
    return float(len(p["values"])) if p["values"] is not None else range_count(p["range"])


def variant_count(st: dict[str, Any]) -> float:
    """The variants a study asks for per base run, counted arithmetically.

    oat: the sum of its parameters' values; grid: their product; random:
    ``samples``; calibration: ``max_evaluations``. (The base, elasticity and
    tornado variants every sweep adds are a few per parameter, not counted.)
    """
    kind = st["kind"]
    if kind == "oat":
        return float(sum(value_count(p) for p in st["parameters"]))
    if kind == "grid":
        return float(math.prod(value_count(p) for p in st["parameters"]))
    if kind == "random":
        return float(st["samples"] or 0)
    return float(st["max_evaluations"])


def _check_range(r: dict[str, Any], file: str, key: str) -> None:
    """Refuse a range of more than :data:`MAX_RANGE_VALUES` values before it is expanded."""
    n = range_count(r)
    if n > MAX_RANGE_VALUES:
        raise ScenarioError(
            f"the range from {r['start']:g} to {r['stop']:g} by {r['step']:g} has {n:.3g} values",
            file=file,
            key=f"{key}.step",
            value=r["step"],
            expected=f"at most {MAX_RANGE_VALUES} values (a step of at least "
            f"{abs(r['stop'] - r['start']) / (MAX_RANGE_VALUES - 1):.3g}, or num = ...)",
        )


def _range_ends(r: dict[str, Any]) -> tuple[float, float]:
    """The first and last value of a range (as :func:`parameter_values` expands it)."""
    if r["num"] is not None:
        return float(r["start"]), float(r["stop"])
    step = r["step"] if r["stop"] >= r["start"] else -r["step"]
    return float(r["start"]), float(r["start"] + (range_count(r) - 1) * step)


def parameter_values(p: dict[str, Any]) -> list[Any]:
    """The values of an oat/grid parameter: its list, or its range (at most MAX_RANGE_VALUES)."""
    if p["values"] is not None:
        return list(p["values"])
    r = p["range"]
    if r["num"] is not None:
        return [float(x) for x in np.linspace(r["start"], r["stop"], int(r["num"]))]
    n = int(range_count(r))
    if n > MAX_RANGE_VALUES:  # check_studies refuses it first, naming the key
        raise ScenarioError(
            "range too long", key="range.step", expected=f"at most {MAX_RANGE_VALUES} values"
        )
    step = r["step"] if r["stop"] >= r["start"] else -r["step"]
    return [float(r["start"] + k * step) for k in range(n)]
