"""The orchestrator: a scenario in, a :class:`ScenarioResult` out.

It resolves vehicles and inputs, runs the engine for every run and variation,
the analytic check, performance and the paper's claims, and assembles the
``results.json`` document. Outputs (Rerun, Parquet, report) only read it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from evsim import __version__
from evsim.check import analytic_check, check_json
from evsim.components import Vehicle
from evsim.cycles import Cycle, constant_speed, resample, resolve_cycle
from evsim.engine import ENERGY_KINDS, RunResult, Trace, simulate
from evsim.errors import InputError, ScenarioError
from evsim.jsonutil import jsonable
from evsim.scenario import RunSpec, Scenario, with_parameter
from evsim.vehicle import load_vehicle


@dataclass
class RunOutcome:
    spec: RunSpec
    vehicle: Vehicle
    cycle: Cycle
    result: RunResult
    variant_of: str | None = None
    label: str = ""

    @property
    def id(self) -> str:
        return self.spec.id

    def summary(self) -> dict[str, Any]:
        r = self.result
        ref = self.spec.reference or {}
        ref_range = ref.get("range_km") or None
        rng = r.range_km
        dev = None
        if ref_range:
            dev = {k: (_pct(rng.get(k), v)) for k, v in ref_range.items()}
        km = r.distance_m / 1000.0
        return {
            "id": self.spec.id,
            "name": self.spec.name,
            "input": {
                "kind": self.spec.input.kind,
                "description": self.spec.input.describe(),
                "cycle": self.cycle.name,
                "source": self.cycle.source,
                "sha256": self.cycle.sha256,
                "lap_duration_s": self.cycle.duration_s,
                "lap_distance_km": self.cycle.distance_m / 1000.0,
                "max_speed_kmh": self.cycle.max_speed_mps * 3.6,
                "mean_speed_kmh": self.cycle.mean_speed_mps * 3.6,
            },
            "trace_miss_policy": self.spec.trace_miss,
            "range_km": rng,
            "reference_range_km": ref_range,
            "range_deviation_pct": dev,
            "reference_source": ref.get("source") or None,
            "reference_energy_wh_per_km": ref.get("energy_wh_per_km"),
            "energy_wh_per_km": r.energy_wh_per_km("terminal"),
            "energy_cell_wh_per_km": r.energy_wh_per_km("cell"),
            "distance_km": km,
            "duration_s": r.duration_s,
            "laps": r.laps,
            "steps": r.n_steps,
            "stop_reason": r.stop_reason,
            "final_soc": r.final_soc,
            "charge_drawn_c": r.charge_c,
            "energy_cell_wh": r.cell_energy_j / 3600.0,
            "energy_terminal_wh": r.terminal_energy_j / 3600.0,
            "traction_wh": r.traction_j / 3600.0,
            "recovered_wh": r.recovered_j / 3600.0,
            "energy_by_kind_wh": {k: r.totals_j[k] / 3600.0 for k in ENERGY_KINDS},
            "thresholds": [
                {
                    "soc": t.soc,
                    "label": t.label,
                    "time_s": t.time_s,
                    "distance_km": None if t.distance_m is None else t.distance_m / 1000.0,
                    "lap": t.lap,
                }
                for t in r.thresholds
            ],
            "slope_pct": self.spec.slope_pct,
            "payload_kg": self.spec.payload_kg,
            "overrides": self.spec.overrides,
            "trace": {
                "max_speed_deficit_kmh": r.trace["max_speed_deficit_mps"] * 3.6,
                "distance_deficit_km": r.trace["distance_deficit_m"] / 1000.0,
                "time_out_of_tolerance_s": r.trace["time_out_of_tolerance_s"],
                "max_target_speed_kmh": r.trace["max_target_speed_mps"] * 3.6,
                "top_speed_kmh": r.trace["top_speed_mps"] * 3.6,
                "reachable": r.trace["max_target_speed_mps"]
                <= r.trace["top_speed_mps"] * (1 + 1e-9),
            },
            "flags": r.flags,
            "note": self.spec.note,
            "events": [e.to_dict() for e in r.events],
        }


@dataclass
class ScenarioResult:
    scenario: Scenario
    vehicle: Vehicle
    check: list[dict[str, Any]] | None
    runs: list[RunOutcome]
    variation_runs: list[RunOutcome]
    variations: list[dict[str, Any]]
    performance: dict[str, Any] | None
    claims: list[dict[str, Any]] | None
    studies: list[Any] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    command: str = ""

    def outcome(self, run_id: str) -> RunOutcome:
        for o in self.runs:
            if o.id == run_id:
                return o
        raise KeyError(run_id)


def _pct(value: float | None, ref: float | None) -> float | None:
    if value is None or ref is None or ref == 0:
        return None
    return (value / ref - 1.0) * 100.0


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
    """The input of a run as a :class:`~evsim.cycles.Cycle` (resampled if asked)."""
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


def preflight(sc: Scenario) -> _VehicleCache:
    """Read every vehicle, map and input file the scenario names, before anything runs.

    Bad input then fails at once, with nothing printed or written.
    """
    cache = _VehicleCache(sc)
    cache.get({})
    for r in sc.runs:
        cache.get(r.overrides)
        make_input(sc, r)
    return cache


def run_one(
    sc: Scenario,
    spec: RunSpec,
    vehicles: _VehicleCache,
    progress: Callable[[float], None] | None = None,
) -> RunOutcome:
    veh = vehicles.get(spec.overrides)
    cyc = make_input(sc, spec)
    trace = Trace(cyc.time_s, cyc.speed_mps, cyc.grade_pct, cyc.name)
    aux = veh.auxiliary_w if spec.auxiliary_w is None else spec.auxiliary_w
    if spec.trace_miss == "follow" and spec.slope_pct > 0:
        from evsim.performance import max_gradeability_pct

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
        from evsim.errors import InputError

        if isinstance(e, InputError):
            raise type(e)(f"{_where(sc, spec)}: {e}") from None
        raise
    return RunOutcome(spec, veh, cyc, res)


def run_scenario(
    sc: Scenario, *, log: Callable[[str], None] | None = None, command: str = ""
) -> ScenarioResult:
    """Run everything a scenario asks for."""
    say = log or (lambda s: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    vehicles = preflight(sc)
    base = vehicles.get({})
    check = None
    if sc.analytic_check_kmh is not None:
        check = analytic_check(base, sc.analytic_check_kmh)
    timings["check"] = time.perf_counter() - t0
    runs: list[RunOutcome] = []
    for spec in sc.runs:
        t1 = time.perf_counter()
        out = run_one(sc, spec, vehicles)
        runs.append(out)
        dt = time.perf_counter() - t1
        timings[f"run:{spec.id}"] = dt
        rk = ", ".join(
            f"{k} %: {v:.2f} km" for k, v in out.result.range_km.items() if v is not None
        )
        say(
            f"  run {spec.id:<12} {out.result.distance_m / 1000:8.2f} km  {out.result.n_steps:7d} steps  {dt * 1000:7.1f} ms  {rk}"
        )
    t2 = time.perf_counter()
    variation_runs, variations = run_variations(sc, runs, vehicles)
    timings["variations"] = time.perf_counter() - t2
    if variations:
        say(f"  {len(variations)} variation rows in {timings['variations']:.2f} s")
    perf = None
    if sc.performance is not None:
        from evsim.performance import performance

        t3 = time.perf_counter()
        perf = performance(base, sc.performance["slopes_pct"], sc.performance["accel_to_kmh"])
        timings["performance"] = time.perf_counter() - t3
    sr = ScenarioResult(
        sc,
        base,
        check,
        runs,
        variation_runs,
        variations,
        perf,
        None,
        timings_s=timings,
        command=command,
    )
    if sc.claims:
        from evsim.claims import check_claims

        sr.claims = check_claims(sr)
    if sc.studies:
        from evsim.study import run_studies

        t4 = time.perf_counter()
        sr.studies = run_studies(sc, sr, log=say)
        timings["studies"] = time.perf_counter() - t4
    return sr


def run_variations(
    sc: Scenario, runs: list[RunOutcome], vehicles: _VehicleCache
) -> tuple[list[RunOutcome], list[dict[str, Any]]]:
    """The paper's Table III form: one parameter from -> to on the listed runs (range at 80 %)."""
    from evsim.scenario import all_parameter_paths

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
                    "change_pct": _pct(ra, rb),
                    "reference_before_km": refb,
                    "reference_after_km": refa,
                    "reference_change_pct": _pct(refa, refb),
                    "deviation_before_pct": _pct(rb, refb),
                    "deviation_after_pct": _pct(ra, refa),
                    "energy_before_wh_per_km": before.result.energy_wh_per_km(),
                    "energy_after_wh_per_km": after.result.energy_wh_per_km(),
                    "source": var["source"],
                }
            )
    return outs, rows


def _renamed(spec: RunSpec, new_id: str) -> RunSpec:
    from dataclasses import replace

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


def results_document(sr: ScenarioResult) -> dict[str, Any]:
    """The ``results.json`` content: deterministic (no wall-clock times or temp paths)."""
    sc = sr.scenario
    v = sr.vehicle
    doc: dict[str, Any] = {
        "evsim_version": __version__,
        "scenario": {
            "name": sc.name,
            "title": sc.title,
            "file": sc.file,
            "sha256": sc.sha256,
            "reference": sc.reference,
        },
        "vehicle": {
            "name": v.name,
            "file": v.file,
            "parameters": jsonable(v.parameters),
            "sources": v.sources,
            "tyre_diameter_m": v.tyres.diameter_m,
            "motor_map": v.motor.map_file and v.motor.efficiency_map.source
            if v.motor.efficiency_map
            else None,
            "top_speed_from_motor_kmh": v.top_speed_from_motor_mps * 3.6,
        },
    }
    if sr.check is not None:
        doc["analytic_check"] = check_json(sr.check)
        doc["analytic_check_detail"] = sr.check
    doc["runs"] = [o.summary() for o in sr.runs]
    doc["variations"] = sr.variations
    if sr.performance is not None:
        doc["performance"] = sr.performance
    if sr.claims is not None:
        doc["claims"] = sr.claims
    if sr.studies:
        doc["studies"] = [s.summary() for s in sr.studies]
    return jsonable(doc)
