"""A whole scenario: its runs, Table III rows, analyses, the paper's claims and studies.

The top of evsim's computation: everything below it (physics, model, engines,
inputs, analyses, runs, studies) is called from here, and only the outputs and
the command line sit above it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from evsim.analysis.check import analytic_check, check_warnings
from evsim.analysis.performance import performance
from evsim.inputs.scenario import Scenario
from evsim.runs.claims import check_claims
from evsim.runs.results import RunOutcome, ScenarioResult
from evsim.runs.runner import preflight, run_one, run_variations, vehicle_warnings


def run_scenario(
    sc: Scenario, *, log: Callable[[str], None] | None = None, command: str = ""
) -> ScenarioResult:
    """Run everything a scenario asks for."""
    say = log or (lambda s: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    vehicles = preflight(sc)
    base = vehicles.get({})
    warnings = vehicle_warnings(sc, vehicles)
    check = None
    if sc.analytic_check_kmh is not None:
        check = analytic_check(base, sc.analytic_check_kmh)
        warnings += [
            f"analytic_check.speed_kmh: {w}" for w in check_warnings(base, sc.analytic_check_kmh)
        ]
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
        warnings=warnings,
    )
    if sc.claims:
        sr.claims = check_claims(sr)
    if sc.studies:
        # lazy: the studies bring polars (0.3 s of import); a scenario without one does not wait for it
        from evsim.studies.study import run_studies

        t4 = time.perf_counter()
        sr.studies = run_studies(sc, sr, log=say)
        timings["studies"] = time.perf_counter() - t4
    return sr
