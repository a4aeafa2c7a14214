"""Running a scenario's runs: vehicles and inputs resolved, the engine run, Table III rows.

:func:`preflight` reads every file a scenario names before anything runs;
:func:`run_one` simulates one run (a logged trip starts at its first SOC
sample unless the scenario sets the initial SOC); :func:`run_variations` the paper's
one-parameter-at-a-time rows. :func:`evsim.pipeline.run_scenario` puts them together
with the analyses, claims and studies.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from evsim.analysis.performance import max_gradeability_pct
from evsim.errors import CycleError, InputError, ScenarioError
from evsim.inputs.cycles import Cycle, constant_speed, resample, resolve_cycle
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.scenario import INITIAL_SOC, RunSpec, Scenario, with_parameter
from evsim.inputs.vehicle import load_vehicle
from evsim.model.components import Vehicle
from evsim.runs.results import RunOutcome, pct_change
from evsim.sim.engine import Trace, simulate


class _VehicleCache:
    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.cache: dict[tuple[tuple[str, Any], ...], Vehicle] = {}

    def get(self, overrides: dict[str, Any]) -> Vehicle:
        merged = {**self.sc.vehicle_overrides, **overrides}
        key = tuple(sorted(merged.items()))
        if key not in self.cache:
            self.cache[key] = load_vehicle(
                self.sc.vehicle_preset, merged, base_dir=self.sc.base_dir, file=self.sc.file
            )
        return self.cache[key]


def _where(sc: Scenario, spec: RunSpec) -> str:
    """``FILE: runs[i] (id)``, the place a run's error points at."""
    for i, r in enumerate(sc.runs):
        if r.id == spec.id:
            return f"{sc.file}: runs[{i}] ({spec.id})"
    return f"{sc.file}: run {spec.id!r}"


def make_input(sc: Scenario, spec: RunSpec) -> Cycle:
    """The input of a run as a :class:`~evsim.inputs.cycles.Cycle` (resampled if asked)."""
    inp = spec.input
    key = "cycle"
    try:
        if inp.kind == "cycle":
            assert inp.cycle is not None
            cyc = resolve_cycle(inp.cycle, base_dir=sc.base_dir)
        else:
            key = "constant"
            assert inp.speed_kmh is not None
            if inp.distance_km is not None:
                cyc = constant_speed(inp.speed_kmh, distance_km=inp.distance_km)
            else:
                cyc = constant_speed(inp.speed_kmh, duration_s=inp.duration_s or 3600.0)
        if spec.dt_s is not None:
            key = "dt_s"
            cyc = resample(cyc, spec.dt_s)
    except InputError as e:
        text = str(e)
        # the reader may already name the key ("cycle: unknown bundled cycle ..."): say it once
        text = text[len(key) + 2 :] if text.startswith(f"{key}: ") else text
        raise type(e)(f"{_where(sc, spec)}.{key}: {text}") from None
    return cyc


def initial_soc_overrides(
    sc: Scenario, spec: RunSpec, cyc: Cycle
) -> tuple[dict[str, Any], str | None]:
    """The run's vehicle overrides with a logged trip's initial SOC; and where the SOC comes from.

    A logged trip with a ``soc_pct`` column starts at its first valid sample,
    unless the scenario sets ``battery.initial_soc`` (a run's ``initial_soc``,
    or the parameter in the run's or the vehicle's overrides). Returns the
    overrides to build the vehicle with and ``"scenario"``, ``"log"`` or None
    (no logged SOC: the vehicle's own value, as for any cycle).
    """
    if INITIAL_SOC in spec.overrides or INITIAL_SOC in sc.vehicle_overrides:
        return spec.overrides, "scenario"
    first = cyc.measured.first_valid("soc_pct") if cyc.measured is not None else None
    if first is None:
        return spec.overrides, None
    t0, soc_pct = first
    if soc_pct <= 0.0:
        raise CycleError(
            f"the log's first SOC sample (t = {t0:g} s) is 0 %, which cannot start a run",
            file=cyc.source,
            key="column soc_pct",
            value=soc_pct,
            expected=f"a SOC > 0 %, or initial_soc set in {_where(sc, spec)}",
        )
    return {**spec.overrides, INITIAL_SOC: soc_pct / 100.0}, "log"


def preflight(sc: Scenario) -> _VehicleCache:
    """Read every vehicle, map and input file the scenario names, before anything runs.

    Bad input then fails at once, with nothing printed or written.
    """
    cache = _VehicleCache(sc)
    cache.get({})
    for r in sc.runs:
        cache.get(r.overrides)
        cyc = make_input(sc, r)
        cache.get(initial_soc_overrides(sc, r, cyc)[0])
    return cache


def run_one(
    sc: Scenario,
    spec: RunSpec,
    vehicles: _VehicleCache,
    progress: Callable[[float], None] | None = None,
) -> RunOutcome:
    cyc = make_input(sc, spec)
    overrides, soc_from = initial_soc_overrides(sc, spec, cyc)
    veh = vehicles.get(overrides)
    trace = Trace(cyc.time_s, cyc.speed_mps, cyc.grade_pct, cyc.name)
    aux = veh.auxiliary_w if spec.auxiliary_w is None else spec.auxiliary_w
    if spec.trace_miss == "follow" and spec.slope_pct > 0:
        grade_max = max_gradeability_pct(veh)
        if spec.slope_pct > grade_max:
            raise ScenarioError(
                "under trace_miss = 'follow' the vehicle cannot move on this slope",
                file=sc.file,
                key=f"{_where(sc, spec).split(': ', 1)[1]}.road.slope_pct",
                value=spec.slope_pct,
                expected=f"a slope up to the vehicle's gradeability, {grade_max:.2f} % "
                "(or trace_miss = 'ignore' to price the demand anyway)",
            )
    try:
        res = simulate(veh, trace, spec.settings(aux, sc.tolerance_mps), progress=progress)
    except Exception as e:  # add the run id to input errors
        if isinstance(e, InputError):
            raise type(e)(f"{_where(sc, spec)}: {e}") from None
        raise
    return RunOutcome(spec, veh, cyc, res, initial_soc_from=soc_from)


def run_variations(
    sc: Scenario, runs: list[RunOutcome], vehicles: _VehicleCache
) -> tuple[list[RunOutcome], list[dict[str, Any]]]:
    """The paper's Table III form: one parameter from -> to on the listed runs (range at 80 %)."""
    by_id = {o.id: o for o in runs}
    outs: list[RunOutcome] = []
    rows: list[dict[str, Any]] = []
    for i, var in enumerate(sc.variations):
        path = var["parameter"]
        node = all_parameter_paths()[path]
        for rid in var["runs"]:
            base = by_id[rid]
            key = f"variations[{i}]"
            before_val = _current_value(base, path)
            before = base
            if var["from"] is not None and not math.isclose(
                var["from"], before_val, rel_tol=1e-12, abs_tol=1e-12
            ):
                frm = node.check(var["from"], f"{key}.from", sc.file)
                spec_b = _renamed(with_parameter(base.spec, path, frm), f"{rid}@{path}={frm:g}")
                before = run_one(sc, spec_b, vehicles)
                before.variant_of, before.label = rid, f"{path} = {var['from']:g}"
                outs.append(before)
            to = node.check(var["to"], f"{key}.to", sc.file)
            spec_a = with_parameter(base.spec, path, to)
            spec_a = _renamed(spec_a, f"{rid}@{path}={to:g}")
            after = run_one(sc, spec_a, vehicles)
            after.variant_of, after.label = rid, f"{path} = {to:g}"
            outs.append(after)
            rb = before.result.range_km.get("80")
            ra = after.result.range_km.get("80")
            refb = (var["reference_before_km"] or {}).get(rid)
            refa = (var["reference_after_km"] or {}).get(rid)
            rows.append(
                {
                    "parameter": path,
                    "label": var["label"] or path,
                    "from": var["from"] if var["from"] is not None else before_val,
                    "to": to,
                    "run": rid,
                    "variant_run": spec_a.id,
                    "range_before_km": rb,
                    "range_after_km": ra,
                    "change_pct": pct_change(ra, rb),
                    "reference_before_km": refb,
                    "reference_after_km": refa,
                    "reference_change_pct": pct_change(refa, refb),
                    "deviation_before_pct": pct_change(rb, refb),
                    "deviation_after_pct": pct_change(ra, refa),
                    "energy_before_wh_per_km": before.result.energy_wh_per_km(),
                    "energy_after_wh_per_km": after.result.energy_wh_per_km(),
                    "source": var["source"],
                }
            )
    return outs, rows


def _renamed(spec: RunSpec, new_id: str) -> RunSpec:
    return replace(spec, id=new_id, name=new_id, reference=None)


def _current_value(o: RunOutcome, path: str) -> float:
    if path == "road.slope_pct":
        return o.spec.slope_pct
    if path == "loads.payload_kg":
        return o.spec.payload_kg
    if path == "loads.auxiliary_w":
        return o.spec.auxiliary_w if o.spec.auxiliary_w is not None else o.vehicle.auxiliary_w
    val = o.vehicle.parameters.get(path)
    if val is None:
        return math.nan
    return float(val)
