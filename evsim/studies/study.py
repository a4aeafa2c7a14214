"""Parameter studies: one at a time, full-factorial grids, seeded random sampling, calibration.

A study names its base runs (run ids of the scenario) and its parameters by
path: every vehicle parameter (``drivetrain.gear_ratio``,
``motor.loss_model.copper_w_per_nm2``, ...), the switches
``vehicle.rotating_mass_in_inertia`` and ``regen.limit_to_envelope``, and
the loads ``road.slope_pct``, ``loads.payload_kg``, ``loads.auxiliary_w``.

Kinds
-----
``oat``
    One at a time: each parameter over its ``values`` (or ``range``), the
    others at the run's values.
``grid``
    The full factorial product of every parameter's values.
``random``
    ``samples`` draws (seeded by ``seed``) from each parameter's
    ``distribution``: ``uniform`` (low, high), ``normal`` (mean, std),
    ``lognormal`` (median, sigma of the logarithm) or ``triangular`` (low,
    mode, high); ``low``/``high`` truncate normal and lognormal draws.
``calibration``
    Fit the parameters within ``[low, high]`` to reference results
    (:mod:`evsim.studies.calibration`); writes the calibrated vehicle file.

Every sweep study also evaluates the base, a central difference around it
for each numeric parameter (``elasticity_step_pct``) and each parameter's
low and high value: from these come the elasticities (% change of range per
% change of the parameter) and the tornado ranking. All variants of a run
are evaluated as one batch (:func:`evsim.sim.batch.run_batch`): vectorised,
across local processes or on a Dask cluster (``scheduler``, or ``evsim
--scheduler``); only the variants named in ``record`` keep their time series.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from evsim import __version__
from evsim.errors import InputError, ScenarioError
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.study_spec import check_studies, parameter_values
from evsim.inputs.vehicle import resolve_vehicle_path
from evsim.jsonutil import jsonable
from evsim.model.components import BOOL_PATHS
from evsim.sim.batch import CHUNK_CELLS, parameter_value, run_batch, variant_set
from evsim.sim.engine import MODE_NAMES, Trace, simulate
from evsim.studies.calibration import (
    Case,
    FreeParameter,
    Target,
    calibrate,
    describe_identifiability,
    vehicle_toml,
)

if TYPE_CHECKING:
    from evsim.inputs.scenario import Scenario
    from evsim.runs.results import RunOutcome, ScenarioResult


def sample(params: list[dict[str, Any]], n: int, seed: int) -> dict[str, np.ndarray]:
    """Seeded draws of each parameter (independent, in the order listed)."""
    from scipy import stats

    rng = np.random.default_rng(seed)
    out: dict[str, np.ndarray] = {}
    for p in params:
        d, lo, hi = p["distribution"], p["low"], p["high"]
        if d == "uniform":
            x = rng.uniform(lo, hi, n)
        elif d == "triangular":
            x = rng.triangular(lo, p["mode"], hi, n)
        elif d == "normal":
            a = -np.inf if lo is None else (lo - p["mean"]) / p["std"]
            b = np.inf if hi is None else (hi - p["mean"]) / p["std"]
            x = stats.truncnorm.rvs(a, b, loc=p["mean"], scale=p["std"], size=n, random_state=rng)
        else:  # lognormal: log x ~ N(log median, sigma), truncated in log space
            mu = math.log(p["median"])
            a = -np.inf if not lo else (math.log(lo) - mu) / p["sigma"]
            b = np.inf if hi is None else (math.log(hi) - mu) / p["sigma"]
            z = stats.truncnorm.rvs(a, b, loc=mu, scale=p["sigma"], size=n, random_state=rng)
            with np.errstate(over="ignore"):  # an overflow is refused below, with the reason
                x = np.exp(z)
        x = np.asarray(x, dtype=float)
        if not np.isfinite(x).all():  # exp past 1.8e308: 'out of bounds, got inf' said nothing
            shape = (
                f"median {p['median']:g}, sigma {p['sigma']:g}"
                if d == "lognormal"
                else f"mean {p['mean']:g}, std {p['std']:g}"
                if d == "normal"
                else f"low {lo:g}, high {hi:g}"
            )
            raise InputError(
                f"{np.count_nonzero(~np.isfinite(x))} of {n} draws of its {d} distribution "
                f"({shape}) overflow to infinity",
                key=p["path"],
                expected="a narrower distribution (a smaller sigma or median), or low and high "
                "bounds to truncate it",
            )
        out[p["path"]] = x
    return out


def low_high(p: dict[str, Any], kind: str) -> tuple[Any, Any]:
    """The tornado's low and high value of a parameter."""
    if kind in ("oat", "grid"):
        vals = parameter_values(p)
        return min(vals), max(vals)
    if p["low"] is not None and p["high"] is not None:
        return p["low"], p["high"]
    from scipy import stats

    d = p["distribution"]
    if d == "normal":
        q = stats.truncnorm.ppf(
            [0.05, 0.95],
            -np.inf if p["low"] is None else (p["low"] - p["mean"]) / p["std"],
            np.inf if p["high"] is None else (p["high"] - p["mean"]) / p["std"],
            loc=p["mean"],
            scale=p["std"],
        )
        return float(q[0]), float(q[1])
    mu = math.log(p["median"])
    q = np.exp(
        stats.truncnorm.ppf(
            [0.05, 0.95],
            -np.inf if not p["low"] else (math.log(p["low"]) - mu) / p["sigma"],
            np.inf if p["high"] is None else (math.log(p["high"]) - mu) / p["sigma"],
            loc=mu,
            scale=p["sigma"],
        )
    )
    return float(q[0]), float(q[1])


# --------------------------------------------------------------------------- helpers shared by kinds


def base_value(o: RunOutcome, path: str) -> Any:
    """A parameter's value in a base run (vehicle paths from its vehicle, loads from its spec)."""

    if path == "road.slope_pct":
        return o.spec.slope_pct
    if path == "loads.payload_kg":
        return o.spec.payload_kg
    if path == "loads.auxiliary_w":
        return o.spec.auxiliary_w if o.spec.auxiliary_w is not None else o.vehicle.auxiliary_w
    return parameter_value(o.vehicle, path)


def _trace_settings(sc: Scenario, o: RunOutcome) -> tuple[Any, Any]:

    cyc = o.cycle
    aux = o.vehicle.auxiliary_w if o.spec.auxiliary_w is None else o.spec.auxiliary_w
    settings = replace(o.spec.settings(aux, sc.tolerance_mps), keep_series=False)
    # a logged trip's HVAC power and temperatures, as the run had them
    return Trace(cyc.time_s, cyc.speed_mps, cyc.grade_pct, cyc.name, o.channels), settings


def _execution(st: dict[str, Any]) -> tuple[int | None, str | None, int]:
    """(workers, scheduler, chunk cells): the command line wins over the study."""

    env_sched = os.environ.get("EVSIM_DASK_SCHEDULER", "").strip() or None
    scheduler = env_sched or st.get("scheduler")
    env_w = os.environ.get("EVSIM_WORKERS", "").strip()
    workers = int(env_w) if env_w else st.get("workers")
    return workers, scheduler, int(st.get("chunk_cells") or CHUNK_CELLS)


#: The limit flags a variant may reach, with what a variant that reaches them reports.
_LIMIT_NOTES = (
    (
        "over_torque_steps",
        "demand more torque than the motor has",
        "under 'ignore' they are priced anyway: their results are those of a car that cannot "
        "drive the input",
    ),
    (
        "over_battery_steps",
        "demand more power than the battery can deliver",
        "their energy is cut at the pack's limit, so their energy and range are not those of "
        "the drive",
    ),
    (
        "outside_map_steps",
        "run outside the motor map",
        "their motor losses are the map's edge values",
    ),
)


def _limit_notes(rid: str, df: pl.DataFrame) -> list[str]:
    """A note per limit some of a run's variants reach (their flags are in the study table).

    A plain run says so in its warnings; a variant of a study said nothing, and a car with
    175 kW of auxiliary load fed the study's statistics with a range of 0.95 km (a probe).
    The variants stay in the statistics, flagged: the note says how many, and the study
    table's columns which.
    """
    from evsim.runs.results import BATTERY_WARNING_SHARE  # lazy: the results layer, once

    out = []
    steps = df["steps"].cast(pl.Float64)
    is_base = df["role"] == "base"
    for col, what, meaning in _LIMIT_NOTES:
        if col not in df.columns:
            continue
        # as a run's warnings count them: any step over the torque, 1 % of them for the rest
        share = 0.0 if col == "over_torque_steps" else BATTERY_WARNING_SHARE
        hit = (df[col] > 0) & (df[col].cast(pl.Float64) >= share * steps)
        n = int(hit.sum())
        if not n:
            continue
        base = "the base run among them" if bool((hit & is_base).any()) else "not the base run"
        out.append(
            f"run {rid}: {n} of {df.height} variants ({base}) have steps that {what} ({col} "
            f"in the study table): {meaning}"
        )
    return out


def _swing_bars(
    rid: str,
    df: pl.DataFrame,
    b: dict[str, Any],
    params: list[dict[str, Any]],
    col: str,
    what: tuple[str, str],
    extra: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Each parameter's ``col`` at its low and high value beside the base's, ranked by
    |swing| (largest first); ``what`` names the keys: ``("range", "km")`` gives
    ``range_at_low_km``, ``range_at_high_km``, ``base_range_km`` and ``swing_km``.

    A bar without a swing (its run ends before the threshold) is not ranked: it was
    printed as rank 1 with '-' for both ends (a probe).
    """
    pre, unit = what
    swing_key = f"swing_{unit}"
    bars = []
    for p in params:
        lo = _variant_row(df, "tornado", p["path"], "low")
        hi = _variant_row(df, "tornado", p["path"], "high")
        vl, vh = lo[col], hi[col]
        bars.append(
            {
                "run": rid,
                "parameter": p["path"],
                "low": _scalar(lo[p["path"]]),
                "high": _scalar(hi[p["path"]]),
                f"{pre}_at_low_{unit}": vl,
                f"{pre}_at_high_{unit}": vh,
                f"base_{pre}_{unit}": b[col],
                swing_key: None if None in (vl, vh) else vh - vl,
                **(extra or {}),
            }
        )
    bars.sort(key=lambda r: (r[swing_key] is None, -abs(r[swing_key] or 0.0)))
    for k, r in enumerate(bars, start=1):
        r["rank"] = k if r[swing_key] is not None else None
    return bars


def _event_notes(rid: str, o: RunOutcome, paths: list[str]) -> list[str]:
    """A note per load the study varies that the run's scheduled events set: from the first
    such event on, every variant drives the event's value, not its own (a probe: a study's
    payload silently replaced from 3000 s)."""
    out = []
    for path in paths:
        key = path.split(".", 1)[1] if path.split(".", 1)[0] in ("road", "loads") else None
        hits = [e for e in o.spec.events if key is not None and key in e.set]
        if not hits:
            continue
        first = min(hits, key=lambda e: (e.at != "time", e.value))
        unit = {"time": "s", "distance": "m", "lap": ""}[first.at]
        where = (
            f"lap {first.value:g}" if first.at == "lap" else f"{first.at} {first.value:g} {unit}"
        )
        out.append(
            f"run {rid}: its scheduled events set {key} (first at {where}): from there on every "
            f"variant drives the event's {key}, not the study's {path}"
        )
    return out


def _idle_notes(rid: str, df: pl.DataFrame, params: list[dict[str, Any]]) -> list[str]:
    """A note per parameter whose tornado variants give the same results as each other.

    Some parameters do not enter every run's physics (a temperature without a
    temperature-dependent pack, the 0-60 time, which is checked, not simulated): their
    elasticities and swings were 0 without a word (a probe).
    """
    out = []
    cols = [c for c in ("energy_terminal_wh", "distance_km", "final_soc") if c in df.columns]
    for p in params:
        rows = df.filter((pl.col("role") == "tornado") & (pl.col("varied") == p["path"]))
        if rows.height < 2 or not cols:
            continue
        if all(rows[c].n_unique() == 1 for c in cols):
            out.append(
                f"run {rid}: {p['path']} changes none of its results (energy, distance, SOC): "
                "the run's physics does not use it here"
            )
    return out


def _fmt(x: Any, spec: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def _study_key(sc: Scenario, spec: dict[str, Any], leaf: str) -> str:
    """The key path of ``spec``'s ``leaf`` in the scenario file, e.g. ``studies[0].record``."""
    i = next((i for i, st in enumerate(sc.studies) if st is spec), None)
    return leaf if i is None else f"studies[{i}].{leaf}"


def _write_parquet(df: pl.DataFrame, path: Path) -> None:
    """As evsim.output.tables.write_parquet (byte-identical files for identical inputs)."""
    df.write_parquet(path, compression="zstd", statistics=False, row_group_size=max(df.height, 1))


# --------------------------------------------------------------------------- sweeps: oat, grid, random


class SweepStudy:
    """An oat, grid or random study: every variant's results, elasticities, tornado, records."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self.spec = spec
        self.name: str = spec["name"]
        self.kind: str = spec["kind"]
        self.table: pl.DataFrame = pl.DataFrame()
        self.elasticities: list[dict[str, Any]] = []
        self.tornado: list[dict[str, Any]] = []
        self.statistics: list[dict[str, Any]] = []
        self.series: dict[tuple[str, str], dict[str, np.ndarray]] = {}
        self.recorded: list[dict[str, Any]] = []
        self.throughput: dict[str, Any] = {}
        self.notes: list[str] = []

    # -- variants
    def main_variants(self) -> tuple[dict[str, list[Any]], list[str], list[str]]:
        """Columns of the study's own variants (None = the run's value), their roles and labels."""
        params = self.spec["parameters"]
        cols: dict[str, list[Any]] = {p["path"]: [] for p in params}
        labels: list[str] = []
        if self.kind == "oat":
            for p in params:
                for v in parameter_values(p):
                    for q in params:
                        cols[q["path"]].append(v if q is p else None)
                    labels.append(f"{p['path']} = {_show(v)}")
            roles = ["oat"] * len(labels)
        elif self.kind == "grid":
            vals = [parameter_values(p) for p in params]
            for combo in itertools.product(*vals):
                for p, v in zip(params, combo, strict=True):
                    cols[p["path"]].append(v)
                labels.append(
                    ", ".join(
                        f"{p['path']} = {_show(v)}" for p, v in zip(params, combo, strict=True)
                    )
                )
            roles = ["grid"] * len(labels)
        else:
            n = int(self.spec["samples"])
            draws = sample(params, n, int(self.spec["seed"] or 0))
            for p in params:
                cols[p["path"]] = list(draws[p["path"]])
            labels = [f"sample {i}" for i in range(n)]
            roles = ["sample"] * n
        return cols, roles, labels

    def run(self, sc: Scenario, sr: ScenarioResult, log: Callable[[str], None]) -> None:
        """Evaluate the study on each of its base runs (one batch a run) and derive its results."""
        params = self.spec["parameters"]
        paths = [p["path"] for p in params]
        workers, scheduler, chunk = _execution(self.spec)
        try:
            main_cols, main_roles, main_labels = self.main_variants()
        except InputError as e:  # a random study's draws: the parameter's path is its key
            raise ScenarioError(f"study {self.name!r}: {e}", file=sc.file) from None
        n_main = len(main_roles)
        frames = []
        cells = steps = 0
        seconds = 0.0
        for rid in self.spec["runs"]:
            o = sr.outcome(rid)
            trace, settings = _trace_settings(sc, o)
            base = {p: base_value(o, p) for p in paths}
            rows = _VariantRows.of_main(paths, main_cols, main_roles, main_labels, self.kind)
            steps_used = self._add_derived_variants(rows, base)
            table = self._variant_table(rid, o, rows, base)
            stats: dict[str, Any] = {}
            df = self._evaluate(
                sc, rid, o, table, trace, settings, (workers, scheduler, chunk), log, stats
            )
            cells += stats["cells"]
            steps += stats["steps"]
            seconds += stats["seconds"]
            df = rows.label_frame(df, self.name, rid)
            frames.append(df)
            self.notes += _limit_notes(rid, df)
            self.notes += _event_notes(rid, o, paths)
            self._derive(rid, df, base, params, steps_used)
            self.notes += _idle_notes(rid, df, params)
            self._record(sc, o, df, n_main, main_cols, paths, log)
        self.table = pl.concat(frames, how="diagonal_relaxed")
        self.throughput = {
            "variants": n_main,
            "runs": len(self.spec["runs"]),
            "evaluations": self.table.height,
            "kernel_cells": cells,
            "engine_steps": steps,
            "seconds": seconds,
            "workers": workers,
            "scheduler": scheduler,
        }

    def _add_derived_variants(
        self, rows: _VariantRows, base: dict[str, Any]
    ) -> dict[str, tuple[float, float]]:
        """Add the base, the central-difference pair of each numeric parameter and each one's low and high.

        The elasticity step is ``elasticity_step_pct`` of the base value, or of
        the parameter's span where the base is 0 or not finite; it is kept
        inside the parameter's bounds. Returns the steps by path.
        """
        params = self.spec["parameters"]
        h = float(self.spec["elasticity_step_pct"]) / 100.0
        rows.add({}, "base", "base", "", "")
        steps_used: dict[str, tuple[float, float]] = {}
        for p in params:
            path = p["path"]
            x0 = base[path]
            if path in BOOL_PATHS or x0 is None:
                continue
            x0 = float(x0)
            if x0 != 0.0 and math.isfinite(x0):
                lo_x, hi_x = x0 * (1 - h), x0 * (1 + h)
            else:
                lo_v, hi_v = low_high(p, self.kind)
                span = abs(float(hi_v) - float(lo_v)) or 1.0
                lo_x, hi_x = x0 - h * span, x0 + h * span
            lo_x, hi_x = _inside(path, lo_x, hi_x, x0)
            steps_used[path] = (lo_x, hi_x)
            rows.add({path: lo_x}, "elasticity", f"{path} = {_show(lo_x)}", path, "-")
            rows.add({path: hi_x}, "elasticity", f"{path} = {_show(hi_x)}", path, "+")
        for p in params:
            lo_v, hi_v = low_high(p, self.kind)
            rows.add({p["path"]: lo_v}, "tornado", f"{p['path']} = {_show(lo_v)}", p["path"], "low")
            rows.add(
                {p["path"]: hi_v}, "tornado", f"{p['path']} = {_show(hi_v)}", p["path"], "high"
            )
        return steps_used

    def _variant_table(
        self, rid: str, o: RunOutcome, rows: _VariantRows, base: dict[str, Any]
    ) -> dict[str, np.ndarray]:
        """The batch's parameter table: every variant's values, the run's where a variant leaves one unset.

        A run's own ``loads.auxiliary_w`` overrides ``auxiliary.power_w`` (noted).
        """
        table: dict[str, np.ndarray] = {}
        for p in rows.paths:
            b = base[p]
            arr = [b if v is None else v for v in rows.cols[p]]
            table[p] = np.asarray(arr, dtype=bool if p in BOOL_PATHS else float)
        if "auxiliary.power_w" in rows.paths and o.spec.auxiliary_w is not None:
            table["loads.auxiliary_w"] = np.full(len(rows.roles), float(o.spec.auxiliary_w))
            self.notes.append(
                f"run {rid} sets loads.auxiliary_w = {o.spec.auxiliary_w:g} W, which overrides auxiliary.power_w"
            )
        return table

    def _evaluate(
        self,
        sc: Scenario,
        rid: str,
        o: RunOutcome,
        table: dict[str, np.ndarray],
        trace: Trace,
        settings: Any,
        execution: tuple[int | None, str | None, int],
        log: Callable[[str], None],
        stats: dict[str, Any],
    ) -> pl.DataFrame:
        """Run the table as one batch; bad input becomes a scenario error naming the study and run."""
        workers, scheduler, chunk = execution
        try:
            return run_batch(
                table,
                trace,
                settings,
                vehicle=o.vehicle,
                workers=workers,
                scheduler=scheduler,
                chunk_cells=chunk,
                log=log,
                label=f"study {self.name} run {rid}",
                stats=stats,
                bounds=all_parameter_paths(),
            )
        except ScenarioError:
            raise
        except Exception as e:
            if isinstance(e, InputError):
                raise ScenarioError(
                    f"study {self.name!r}, run {rid!r}: {e}", file=sc.file
                ) from None
            raise

    # -- results
    def _derive(
        self,
        rid: str,
        df: pl.DataFrame,
        base: dict[str, Any],
        params: list[dict[str, Any]],
        steps_used: dict[str, tuple[float, float]],
    ) -> None:
        """Elasticities, tornado bars and (grid, random) statistics of one run's variants."""
        labels = [
            c[len("range_") : -len("_km")]
            for c in df.columns
            if c.startswith("range_") and c.endswith("_km")
        ]
        b = df.filter(pl.col("role") == "base").row(0, named=True)
        for p in params:
            path = p["path"]
            if path in steps_used:
                self.elasticities.append(
                    _elasticity_row(rid, df, b, path, float(base[path]), steps_used[path], labels)
                )
        self.tornado.extend(self._tornado_bars(rid, df, b, params, labels))
        if self.kind in ("grid", "random"):
            self.statistics.extend(_sample_statistics(rid, df, params, labels))

    def _tornado_bars(
        self,
        rid: str,
        df: pl.DataFrame,
        b: dict[str, Any],
        params: list[dict[str, Any]],
        labels: list[str],
    ) -> list[dict[str, Any]]:
        """Each parameter's range at its low and high value, ranked by swing (largest first).

        At the study's ``threshold``, or the first one the runs report. A run that
        reports no range at all (a logged trip, a distance or time stop without a
        SOC threshold, a one-pass input short of it) is ranked by its energy per km
        at the terminals instead (:func:`_swing_bars`): a study of a real trip had
        no tornado (a probe).
        """
        thr = self.spec["threshold"] or "80"  # checked against the runs' labels at load
        by_energy = ("energy_wh_per_km", ("energy", "wh_per_km"))
        if f"range_{thr}_km" not in df.columns and not labels:
            return _swing_bars(rid, df, b, params, *by_energy)
        col = f"range_{thr}_km" if f"range_{thr}_km" in df.columns else f"range_{labels[0]}_km"
        if b[col] is None:  # the base run ends before the threshold: no range to swing
            return _swing_bars(rid, df, b, params, *by_energy)
        label = col[len("range_") : -len("_km")]
        return _swing_bars(rid, df, b, params, col, ("range", "km"), {"threshold": label})

    def _record(
        self,
        sc: Scenario,
        o: RunOutcome,
        df: pl.DataFrame,
        n_main: int,
        main_cols: dict[str, list[Any]],
        paths: list[str],
        log: Callable[[str], None],
    ) -> None:
        """Simulate the recorded variants with their time series (the others are summaries only)."""

        wanted: list[int] = []
        for r in self.spec["record"]:
            if isinstance(r, int):
                if r >= n_main:
                    raise ScenarioError(
                        f"study {self.name!r}: record index {r} beyond its {n_main} variants",
                        file=sc.file,
                        key=_study_key(sc, self.spec, "record"),
                        value=r,
                        expected=f"0 .. {n_main - 1}",
                    )
                wanted.append(r)
                continue
            hits = [
                i for i in range(n_main) if all(_matches(main_cols[p][i], v) for p, v in r.items())
            ]
            if not hits:
                raise ScenarioError(
                    f"study {self.name!r}: no variant has {r}",
                    file=sc.file,
                    key="record",
                    value=r,
                    expected="values the study evaluates",
                )
            wanted.extend(hits)
        if not wanted:
            return
        trace, settings = _trace_settings(sc, o)
        table = df.select([p for p in paths if p in df.columns])
        extra = {p: df[p].to_numpy() for p in ("loads.auxiliary_w",) if p in df.columns}
        if extra:
            table = table.with_columns(*(pl.Series(k, v) for k, v in extra.items()))
        vs = variant_set(table, o.vehicle, all_parameter_paths())
        keep = replace(settings, keep_series=True)
        base_idx = int(df.filter(pl.col("role") == "base")["variant"][0])
        for i in [base_idx, *dict.fromkeys(wanted)]:
            res = simulate(vs.vehicle(i), trace, vs.settings(i, keep))
            label = df["label"][i]
            self.series[(o.id, label)] = res.series or {}
            self.recorded.append(
                {
                    "run": o.id,
                    "variant": i,
                    "label": label,
                    "role": df["role"][i],
                    "steps": res.n_steps,
                }
            )
        log(
            f"  study {self.name}: kept the time series of {len(dict.fromkeys(wanted)) + 1} variant(s) of run {o.id}"
        )

    def series_frame(self) -> pl.DataFrame:
        """The recorded variants' time series, long form (``run``, ``variant_label`` + signals)."""

        frames = []
        for (rid, label), s in self.series.items():
            if not s:
                continue
            cols: dict[str, Any] = {}
            for k, v in s.items():
                if k == "mode":
                    cols[k] = pl.Series(
                        k, np.asarray(MODE_NAMES)[v], dtype=pl.Enum(list(MODE_NAMES))
                    )
                else:
                    cols[k] = pl.Series(k, v)
            df = pl.DataFrame(cols)
            frames.append(
                df.with_columns(pl.lit(rid).alias("run"), pl.lit(label).alias("variant_label"))
            )
        return pl.concat(frames, how="diagonal_relaxed") if frames else pl.DataFrame()

    def summary(self) -> dict[str, Any]:
        tp = dict(self.throughput)
        tp.pop("seconds", None)  # results.json is deterministic: no wall-clock times
        return jsonable(
            {
                "name": self.name,
                "kind": self.kind,
                "description": self.spec["description"],
                "runs": self.spec["runs"],
                "parameters": [
                    {k: v for k, v in p.items() if v is not None and v != ""}
                    for p in self.spec["parameters"]
                ],
                "samples": self.spec["samples"],
                "seed": (self.spec["seed"] or 0) if self.kind == "random" else None,
                "variants": tp.get("variants"),
                "evaluations": tp.get("evaluations"),
                "kernel_cells": tp.get("kernel_cells"),
                "engine_steps": tp.get("engine_steps"),
                "elasticity_step_pct": self.spec["elasticity_step_pct"],
                "elasticities": self.elasticities,
                "tornado": self.tornado,
                "statistics": self.statistics,
                "recorded": self.recorded,
                "files": self.files(),
                "notes": self.notes,
            }
        )

    def files(self) -> list[str]:
        out = [f"studies/{self.name}.parquet"]
        if self.series:
            out.append(f"studies/{self.name}_series.parquet")
        return out

    def write(self, stage: Any) -> None:
        _write_parquet(self.table, stage.path(f"studies/{self.name}.parquet"))
        if self.series:
            _write_parquet(self.series_frame(), stage.path(f"studies/{self.name}_series.parquet"))

    def print_summary(self) -> None:
        tp = self.throughput
        print(
            f"\nstudy {self.name} ({self.kind}): {tp.get('variants')} variants x {tp.get('runs')} run(s), {tp.get('evaluations')} evaluations"
        )
        sec = tp.get("seconds") or 0.0
        if sec > 0:
            print(
                f"  {tp['kernel_cells']:.3g} kernel cells, {tp['engine_steps']:.3g} engine steps in {sec:.2f} s: "
                f"{tp['engine_steps'] / sec:.3g} variant-steps/s ({tp['kernel_cells'] / sec:.3g} kernel cells/s)"
            )
        if self.elasticities:
            # the tornado's label: the study's threshold, or the one it fell back to
            lab = self.spec["threshold"] or next(
                (t["threshold"] for t in self.tornado if "threshold" in t), "80"
            )
            key = f"elasticity_range_{lab}"
            # a run that reports no range (a logged trip, a one-pass input short of the
            # threshold) has no range column to show, only its energy's
            ranged = any(e.get(key) is not None for e in self.elasticities)
            head = f"{'elasticity ' + lab + ' %':>18}" if ranged else ""
            print(f"  {'run':<10}{'parameter':<36}{'base':>10}{head}{'Wh/km':>9}")
            for e in self.elasticities:
                cell = f"{_fmt(e.get(key), '+.3f'):>18}" if ranged else ""
                print(
                    f"  {e['run']:<10}{e['parameter']:<36}{e['base_value']:>10.4g}{cell}"
                    f"{_fmt(e.get('elasticity_energy_wh_per_km'), '+.3f'):>9}"
                )
        ranked = [t for t in self.tornado if t["rank"] is not None]
        by_energy = [t for t in ranked if "swing_wh_per_km" in t]
        ranked = [t for t in ranked if "swing_km" in t]
        if by_energy:
            print("  tornado (energy at the terminals at the parameter's low and high value):")
            for t in by_energy:
                print(
                    f"  {t['rank']:>3} {t['run']:<10}{t['parameter']:<36}{_show(t['low']):>9} -> "
                    f"{_show(t['high']):<9}{_fmt(t['energy_at_low_wh_per_km'], '.1f'):>9}"
                    f"{_fmt(t['energy_at_high_wh_per_km'], '.1f'):>9} Wh/km  swing "
                    f"{_fmt(t['swing_wh_per_km'], '+.1f')} Wh/km"
                )
        if ranked:
            print("  tornado (range at the parameter's low and high value):")
            for t in ranked:
                print(
                    f"  {t['rank']:>3} {t['run']:<10}{t['parameter']:<36}{_show(t['low']):>9} -> {_show(t['high']):<9}"
                    f"{_fmt(t['range_at_low_km']):>9}{_fmt(t['range_at_high_km']):>9} km  swing {_fmt(t['swing_km'], '+.2f')} km"
                )
        for s in self.statistics:
            if not s["quantity"].startswith("range_"):
                continue
            rho = ", ".join(f"{k} {v:+.2f}" for k, v in s["spearman"].items())
            print(
                f"  {s['run']:<10}{s['quantity']:<16} mean {s['mean']:.2f}  p5 {s['p5']:.2f}  p50 {s['p50']:.2f}  "
                f"p95 {s['p95']:.2f}" + (f"  (Spearman: {rho})" if rho else "")
            )
        for n in self.notes:
            print(f"  note: {n}")


@dataclass
class _VariantRows:
    """A run's variants being built: parameter columns (None = the run's value), and each one's role, label, varied parameter and side."""

    paths: list[str]
    cols: dict[str, list[Any]]
    roles: list[str]
    labels: list[str]
    varied: list[str]
    sides: list[str]

    @classmethod
    def of_main(
        cls,
        paths: list[str],
        main_cols: dict[str, list[Any]],
        main_roles: list[str],
        main_labels: list[str],
        kind: str,
    ) -> _VariantRows:
        """The study's own variants (an oat variant names the parameter it varies)."""
        n_main = len(main_roles)
        return cls(
            paths=paths,
            cols={p: list(main_cols[p]) for p in paths},
            roles=list(main_roles),
            labels=list(main_labels),
            varied=[""] * n_main if kind != "oat" else [lab.split(" = ")[0] for lab in main_labels],
            sides=[""] * n_main,
        )

    def add(self, values: dict[str, Any], role: str, label: str, what: str, side: str) -> None:
        """Add a variant that sets ``values`` (the other parameters at the run's values)."""
        for p in self.paths:
            self.cols[p].append(values.get(p))
        for lst, val in zip(
            (self.roles, self.labels, self.varied, self.sides),
            (role, label, what, side),
            strict=True,
        ):
            lst.append(val)

    def label_frame(self, df: pl.DataFrame, study: str, rid: str) -> pl.DataFrame:
        """The batch's rows with the study, run, role, label, varied and side columns in front."""
        df = df.with_columns(
            pl.lit(study).alias("study"),
            pl.lit(rid).alias("run"),
            pl.Series("role", self.roles),
            pl.Series("label", self.labels),
            pl.Series("varied", self.varied),
            pl.Series("side", self.sides),
        )
        front = ["study", "run", "variant", "role", "label", "varied", "side"]
        return df.select([*front, *[c for c in df.columns if c not in front]])


def _variant_row(df: pl.DataFrame, role: str, varied: str, side: str) -> dict[str, Any]:
    """The first variant of ``role`` that varies ``varied`` on ``side``, by column."""
    return df.filter(
        (pl.col("role") == role) & (pl.col("varied") == varied) & (pl.col("side") == side)
    ).row(0, named=True)


def _elasticity_row(
    rid: str,
    df: pl.DataFrame,
    b: dict[str, Any],
    path: str,
    x0: float,
    step: tuple[float, float],
    labels: list[str],
) -> dict[str, Any]:
    """A parameter's sensitivities and elasticities from its central difference.

    ``sensitivity = (r(x_hi) - r(x_lo)) / (x_hi - x_lo)`` [unit of r per unit
    of x]; ``elasticity = sensitivity x0 / r(x0)`` (% change of r per % change
    of x), None where r is missing or zero, or x0 is 0.
    """
    lo_x, hi_x = step
    rm = _variant_row(df, "elasticity", path, "-")
    rp = _variant_row(df, "elasticity", path, "+")
    row: dict[str, Any] = {
        "run": rid,
        "parameter": path,
        "base_value": x0,
        "step_low": lo_x,
        "step_high": hi_x,
    }
    for q in [*(f"range_{lab}_km" for lab in labels), "energy_wh_per_km"]:
        r0, a, c = b[q], rm[q], rp[q]
        key = q.replace("_km", "").replace("range_", "range_") if q.startswith("range") else q
        if None in (r0, a, c) or r0 == 0:
            row[f"elasticity_{key}"] = None
            row[f"sensitivity_{q}_per_unit"] = None
            continue
        sens = (c - a) / (hi_x - lo_x)
        row[f"sensitivity_{q}_per_unit"] = sens
        row[f"elasticity_{key}"] = sens * x0 / r0 if x0 != 0 else None
    return row


def _sample_statistics(
    rid: str, df: pl.DataFrame, params: list[dict[str, Any]], labels: list[str]
) -> list[dict[str, Any]]:
    """Distribution of each range and the consumption over a grid's or sample's own variants.

    Mean, standard deviation (ddof 1), extremes, 5/50/95 percentiles, and the
    Spearman rank correlation with each numeric parameter that varies.
    """
    out = []
    own = df.filter(pl.col("role").is_in(["grid", "sample"]))
    for q in [*(f"range_{lab}_km" for lab in labels), "energy_wh_per_km"]:
        s = own[q].drop_nulls().to_numpy()
        if s.size == 0:
            continue
        stat = {
            "run": rid,
            "quantity": q,
            "n": int(s.size),
            "mean": float(s.mean()),
            "std": float(s.std(ddof=1)) if s.size > 1 else 0.0,
            "min": float(s.min()),
            "p5": float(np.percentile(s, 5)),
            "p50": float(np.percentile(s, 50)),
            "p95": float(np.percentile(s, 95)),
            "max": float(s.max()),
        }
        rho = {}
        for p in params:
            if p["path"] in BOOL_PATHS:
                continue
            x = own[p["path"]].to_numpy().astype(float)
            y = own[q].to_numpy().astype(float)
            ok = np.isfinite(y)
            if ok.sum() > 2 and np.ptp(x[ok]) > 0:
                rho[p["path"]] = _spearman(x[ok], y[ok])
        stat["spearman"] = rho
        out.append(stat)
    return out


def _inside(path: str, lo_x: float, hi_x: float, x0: float) -> tuple[float, float]:
    """Keep a central-difference pair inside the parameter's valid range (one-sided at a bound)."""
    node = all_parameter_paths().get(path)
    if node is None:
        return lo_x, hi_x
    if node.maximum is not None and hi_x > node.maximum:
        hi_x = x0
    if node.minimum is not None and (
        lo_x < node.minimum or (node.exclusive_minimum and lo_x <= node.minimum)
    ):
        lo_x = x0
    return lo_x, hi_x


def _show(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, float | int | np.floating):
        return f"{float(v):.6g}"
    return str(v)


def _scalar(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def _matches(a: Any, b: Any) -> bool:
    if a is None:
        return False
    if isinstance(b, bool) or isinstance(a, bool):
        return bool(a) == bool(b)
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import rankdata

    rx, ry = rankdata(x), rankdata(y)
    c = np.corrcoef(rx, ry)[0, 1]
    return float(c) if np.isfinite(c) else 0.0


# --------------------------------------------------------------------------- calibration


class CalibrationStudy:
    """Fit parameters to reference results; residuals, identifiability and the calibrated vehicle."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self.spec = spec
        self.name: str = spec["name"]
        self.kind = "calibration"
        self.result: Any = None
        self.targets: list[Any] = []
        self.free: list[Any] = []
        self.seconds = 0.0
        self._vehicle_args: dict[str, Any] = {}

    def run(self, sc: Scenario, sr: ScenarioResult, log: Callable[[str], None]) -> None:
        """Gather the targets and their cases, fit the free parameters, keep what the vehicle file needs."""
        runs = list(self.spec["runs"])
        first = sr.outcome(runs[0])
        free = self._free_parameters(sc, first)
        self.free = free
        cases = _Cases(sc, sr)
        want = set(self.spec["targets_from"] or [])
        targets: list[Any] = []
        if "references" in want:
            targets += _reference_targets(sr, runs, cases)
        if "variations" in want:
            targets += _variation_targets(sc, sr, runs, cases)
        targets += _explicit_targets(self.spec["targets"] or [], cases)
        self._check_targets(sc, targets, free, cases)
        self.targets = targets
        workers, scheduler, _ = _execution(self.spec)
        t0 = time.perf_counter()
        try:
            self.result = calibrate(
                list(cases.cases.values()),
                free,
                targets,
                residual=self.spec["residual"],
                workers=1 if workers is None else workers,
                scheduler=scheduler,
                max_evaluations=int(self.spec["max_evaluations"]),
                log=log,
            )
        except InputError as e:
            if isinstance(e, ScenarioError):
                raise
            raise ScenarioError(f"study {self.name!r}: {e}", file=sc.file) from None
        self.seconds = time.perf_counter() - t0

        self._vehicle_args = {
            "base_file": resolve_vehicle_path(sc.vehicle_preset, sc.base_dir, file=sc.file),
            "overrides": dict(sc.vehicle_overrides),
            "scenario": f"{Path(sc.file).parent.name}/{Path(sc.file).name}",
            "base_name": first.vehicle.name,
        }

    def _free_parameters(self, sc: Scenario, first: RunOutcome) -> list[FreeParameter]:
        """The parameters to fit, each started at its ``initial`` (or the first run's value) clipped to its bounds."""
        free = []
        for p in self.spec["parameters"]:
            x0 = p["initial"] if p["initial"] is not None else base_value(first, p["path"])
            if x0 is None:
                raise ScenarioError(
                    f"study {self.name!r}: the vehicle has no {p['path']}",
                    file=sc.file,
                    key=f"studies.{self.name}.parameters",
                    value=p["path"],
                    expected="a parameter the base vehicle has (a loss model for motor.loss_model.*)",
                )
            free.append(
                FreeParameter(
                    p["path"],
                    float(p["low"]),
                    float(p["high"]),
                    float(np.clip(x0, p["low"], p["high"])),
                )
            )
        return free

    def _check_targets(
        self, sc: Scenario, targets: list[Any], free: list[FreeParameter], cases: _Cases
    ) -> None:
        """Reject a study with no targets, or a case that sets a fitted parameter (ill-posed)."""
        if not targets:
            raise ScenarioError(
                f"study {self.name!r}: no targets",
                file=sc.file,
                key=_study_key(sc, self.spec, "targets"),
                expected="references on the runs, variations with references, or targets = [...]",
            )
        freep = {p.path for p in free}
        for c in cases.cases.values():
            clash = freep & set(c.fixed)
            if clash:
                raise ScenarioError(
                    f"study {self.name!r}: case {c.key} sets a fitted parameter",
                    file=sc.file,
                    key="targets",
                    value=sorted(clash),
                    expected="targets that do not set free parameters",
                )

    # -- the calibrated vehicle
    def vehicle_text(self, out_dir: Path | None = None) -> str:
        """The calibrated vehicle file (TOML), each fitted value commented with what it was fitted to."""

        a = self._vehicle_args
        res = self.result
        rms = float(np.sqrt(np.mean(res.residuals["residual_pct"].to_numpy() ** 2)))
        what = _targets_phrase(self.targets)
        comments: dict[str, str] = {}
        sources: dict[str, str] = {}
        insensitive = set(res.identifiability["insensitive"])
        for p in self.free:
            v = res.values[p.path]
            se = res.identifiability["standard_errors"].get(p.path)
            if p.path in insensitive:  # said "fitted" while no target depended on it (a probe)
                sources[p.path] = (
                    f"not fitted by study '{self.name}' of {a['scenario']}: none of its "
                    f"targets depends on it; kept at {v:.6g}"
                )
                comments[p.path] = f"not fitted ({v:.6g}): no target depends on it"
                continue
            sources[p.path] = (
                f"calibrated by study '{self.name}' of {a['scenario']} to {what}; "
                f"start {p.initial:.6g}, bounds [{p.low:g}, {p.high:g}]"
                + (f", standard error {se:.3g}" if se is not None else ", no standard error")
                + (" (ended on a bound)" if p.path in res.identifiability["at_bounds"] else "")
            )
            comments[p.path] = f"fitted ({v:.6g}): {what}"
        for path, val in a["overrides"].items():
            sources.setdefault(path, f"set by {a['scenario']} (vehicle.overrides = {_show(val)})")
        header = (
            f"{self.spec['vehicle_name'] or a['base_name'] + ' (calibrated)'}\n"
            f"Written by evsim {__version__}: study '{self.name}' (kind calibration) of {a['scenario']}.\n"
            f"Base: {a['base_file'].name}; fitted: "
            f"{', '.join(p.path for p in self.free if p.path not in insensitive) or 'none'}"
            + (
                f"; not fitted (no target depends on them): {', '.join(sorted(insensitive))}"
                if insensitive
                else ""
            )
            + f"\nto {len(self.targets)} target(s) ({what}): rms residual {rms:.2f} %, largest "
            f"{float(res.residuals['residual_pct'].abs().max()):.2f} %.\n"
            f"Regenerate: python -m evsim.calibrate {a['scenario']} {self.name} --write FILE\n"
            "Every value has its source beside it and again in [sources]."
        )
        values = {**a["overrides"], **res.values}
        return vehicle_toml(
            a["base_file"],
            values,
            name=self.spec["vehicle_name"] or f"{a['base_name']} (calibrated)",
            header=header,
            comments=comments,
            sources=sources,
            out_dir=out_dir,
        )

    def summary(self) -> dict[str, Any]:

        res = self.result
        s = res.summary()
        return jsonable(
            {
                "name": self.name,
                "kind": "calibration",
                "description": self.spec["description"],
                "runs": self.spec["runs"],
                **s,
                "findings": describe_identifiability(res.identifiability),
                "vehicle_file": f"studies/{self.name}_vehicle.toml",
                "files": [
                    f"studies/{self.name}_residuals.parquet",
                    f"studies/{self.name}_vehicle.toml",
                ],
            }
        )

    def write(self, stage: Any) -> None:
        _write_parquet(self.result.residuals, stage.path(f"studies/{self.name}_residuals.parquet"))
        p = stage.path(f"studies/{self.name}_vehicle.toml")
        p.write_text(self.vehicle_text(out_dir=None), encoding="utf-8")

    def print_summary(self) -> None:

        res = self.result
        ident = res.identifiability
        r = res.residuals
        print(
            f"\nstudy {self.name} (calibration): {len(self.free)} parameter(s) fitted to {len(self.targets)} target(s) "
            f"in {res.evaluations} evaluations ({self.seconds:.1f} s); {res.message}"
        )
        print(f"  {'parameter':<40}{'start':>12}{'fitted':>12}{'std err':>11}   bounds")
        for p in self.free:
            se = ident["standard_errors"].get(p.path)
            flag = "  (on a bound)" if p.path in ident["at_bounds"] else ""
            print(
                f"  {p.path:<40}{p.initial:>12.5g}{res.values[p.path]:>12.5g}{_fmt(se, '.3g'):>11}   [{p.low:g}, {p.high:g}]{flag}"
            )
        print(f"  {'target':<52}{'reference':>10}{'start':>10}{'fitted':>10}{'resid %':>9}")
        for row in r.iter_rows(named=True):
            print(
                f"  {row['target'][:51]:<52}{row['reference']:>10.2f}{row['initial']:>10.2f}{row['fitted']:>10.2f}{row['residual_pct']:>+9.2f}"
            )
        rr = r["residual_pct"].to_numpy()
        print(
            f"  rms residual {np.sqrt(np.mean(rr * rr)):.2f} %, largest {np.abs(rr).max():.2f} % (start: "
            f"{np.sqrt(np.mean(r['residual_initial_pct'].to_numpy() ** 2)):.2f} %)"
        )
        for line in describe_identifiability(ident):
            print(f"  {line}")
        print(f"  calibrated vehicle: studies/{self.name}_vehicle.toml")


class _Cases:
    """A calibration's cases by key: a base run, with the parameters a target sets (``nedc@road.slope_pct=2``)."""

    def __init__(self, sc: Scenario, sr: ScenarioResult) -> None:
        self.sc = sc
        self.sr = sr
        self.cases: dict[str, Case] = {}

    def key(self, rid: str, setv: dict[str, Any]) -> str:
        """The key of run ``rid`` with ``setv`` set, its case added on first use."""
        o = self.sr.outcome(rid)
        key = rid if not setv else f"{rid}@" + ",".join(f"{k}={_show(v)}" for k, v in setv.items())
        if key not in self.cases:
            trace, settings = _trace_settings(self.sc, o)
            self.cases[key] = Case(key, o.vehicle, trace, settings, fixed=dict(setv), label=key)
        return key


def _reference_targets(sr: ScenarioResult, runs: list[str], cases: _Cases) -> list[Target]:
    """Targets from the runs' own references: their ranges and consumption."""
    targets = []
    for rid in runs:
        o = sr.outcome(rid)
        ref = o.spec.reference or {}
        src = ref.get("source") or ""
        for lab, val in (ref.get("range_km") or {}).items():
            targets.append(
                Target(cases.key(rid, {}), "range_km", float(val), lab, label=rid, source=src)
            )
        if ref.get("energy_wh_per_km") is not None:
            targets.append(
                Target(
                    cases.key(rid, {}),
                    "energy_wh_per_km",
                    float(ref["energy_wh_per_km"]),
                    label=rid,
                    source=src,
                )
            )
    return targets


def _variation_targets(
    sc: Scenario, sr: ScenarioResult, runs: list[str], cases: _Cases
) -> list[Target]:
    """Targets from the scenario's variations with references: the 80 % range after the change.

    And the 80 % range before it, where the variation's ``from`` is not the
    run's own value (otherwise the range before is the base run's own).
    """
    targets = []
    for var in sc.variations:
        for rid in var["runs"]:
            if rid not in runs:
                continue
            after = (var["reference_after_km"] or {}).get(rid)
            if after is not None:
                key = cases.key(rid, {var["parameter"]: var["to"]})
                targets.append(
                    Target(key, "range_km", float(after), "80", label=key, source=var["source"])
                )
            before = (var["reference_before_km"] or {}).get(rid)
            if before is not None and var["from"] is not None:
                o = sr.outcome(rid)
                b0 = base_value(o, var["parameter"])
                if b0 is None or not math.isclose(
                    float(var["from"]), float(b0), rel_tol=1e-12, abs_tol=1e-12
                ):
                    key = cases.key(rid, {var["parameter"]: var["from"]})
                    targets.append(
                        Target(
                            key, "range_km", float(before), "80", label=key, source=var["source"]
                        )
                    )
    return targets


def _explicit_targets(specs: list[dict[str, Any]], cases: _Cases) -> list[Target]:
    """The study's own ``targets = [...]``: ranges and consumption of a run with parameters set."""
    targets = []
    for t in specs:
        key = cases.key(t["run"], dict(t["set"] or {}))
        for lab, val in (t["range_km"] or {}).items():
            targets.append(
                Target(
                    key,
                    "range_km",
                    float(val),
                    lab,
                    weight=t["weight"],
                    label=t["label"] or key,
                    source=t["source"],
                )
            )
        if t["energy_wh_per_km"] is not None:
            targets.append(
                Target(
                    key,
                    "energy_wh_per_km",
                    float(t["energy_wh_per_km"]),
                    weight=t["weight"],
                    label=t["label"] or key,
                    source=t["source"],
                )
            )
    return targets


def _targets_phrase(targets: list[Any]) -> str:
    """``20 values of Bhatt 2016 Tables II and III``-style summary of what was fitted to;
    a target without a source is the scenario's own ("the scenario's targets")."""
    srcs = sorted(
        {t.source.split(" (")[0] if t.source else "the scenario's targets" for t in targets}
    )
    return f"{len(targets)} values of " + "; ".join(srcs)


# --------------------------------------------------------------------------- entry point


def run_studies(
    sc: Scenario, sr: ScenarioResult, log: Callable[[str], None] | None = None
) -> list[Any]:
    """Run every study of a scenario (called by :func:`evsim.pipeline.run_scenario`)."""
    say = log or (lambda s: None)
    check_studies(
        list(sc.studies),
        [r.id for r in sc.runs],
        sc.file,
        {r.id: r.range_labels for r in sc.runs},
    )
    out: list[Any] = []
    for spec in sc.studies:
        t0 = time.perf_counter()
        st: SweepStudy | CalibrationStudy = (
            CalibrationStudy(spec) if spec["kind"] == "calibration" else SweepStudy(spec)
        )
        st.run(sc, sr, say)
        say(f"  study {spec['name']} ({spec['kind']}) in {time.perf_counter() - t0:.2f} s")
        out.append(st)
    return out
