"""Running a scenario's runs: vehicles and inputs resolved, the engine run, Table III rows.

:func:`preflight` reads every file a scenario names before anything runs;
:func:`vehicle_warnings` names the vehicle values no road vehicle has;
:func:`first_laps` runs each run's first laps, as ``evsim validate`` does;
:func:`run_one` simulates one run (a logged trip starts at its first SOC
sample unless the scenario sets the initial SOC); :func:`run_variations` the paper's
one-parameter-at-a-time rows. :func:`evsim.pipeline.run_scenario` puts them together
with the analyses, claims and studies.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from evsim.analysis.performance import max_gradeability_pct
from evsim.analysis.plausibility import implausible_values
from evsim.errors import CycleError, InputError, ScenarioError
from evsim.inputs.cycles import Cycle, constant_speed, resample, resolve_cycle
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.scenario import INITIAL_SOC, RunSpec, Scenario, with_parameter
from evsim.inputs.trip_notes import trip_notes
from evsim.inputs.vehicle import load_vehicle
from evsim.model.components import Vehicle
from evsim.physics.equation import elementwise
from evsim.physics.hvac import hvac_power_w
from evsim.runs.cost import (
    RunCost,
    check_costs,
    memory_budget,
    run_cost,
    series_step_limits,
    writes_rrd,
)
from evsim.runs.results import (
    RunOutcome,
    gap_warnings,
    grade_warnings,
    pct_change,
    speed_warning,
)
from evsim.sim.engine import RunSettings, Trace, simulate


class _VehicleCache:
    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.cache: dict[tuple[tuple[str, Any], ...], Vehicle] = {}
        #: each run's :func:`prepare_run` as :func:`preflight` made it, when asked to keep
        #: them (``evsim validate`` reuses them; a run does not hold its inputs twice)
        self.prepared: dict[str, PreparedRun] = {}
        #: the steps each run's kept series may reach within the memory budget
        #: (:func:`evsim.runs.cost.series_step_limits`; set by :func:`preflight`)
        self.series_steps: dict[str, float] = {}

    def get(self, overrides: dict[str, Any]) -> Vehicle:
        merged = {**self.sc.vehicle_overrides, **overrides}
        # a table's axis is a list: a tuple in the key
        key = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in merged.items()))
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


#: The log's HVAC columns: heater and air-conditioning compressor electric power [W].
HVAC_COLUMNS = ("heating_power_w", "aircon_power_w")


def hvac_mode(sc: Scenario, spec: RunSpec, cyc: Cycle, veh: Vehicle) -> str:
    """The run's HVAC load: ``measured``, ``model`` or ``none`` (``auto`` resolved; see LOADS_SPEC).

    Asking for what the input or vehicle cannot give is an input error naming the run.
    """
    log = cyc.measured
    has_log = log is not None and any(c in log.columns for c in HVAC_COLUMNS)
    mode = spec.hvac
    if mode == "auto":
        return "measured" if has_log else ("model" if veh.hvac_model is not None else "none")
    if mode == "measured" and not has_log:
        raise ScenarioError(
            "hvac = 'measured' needs a logged trip with heating_power_w or aircon_power_w",
            file=sc.file,
            key=f"{_where(sc, spec).split(': ', 1)[1]}.loads.hvac",
            value=mode,
            expected="a trip CSV with those columns, or hvac = 'model' / 'none'",
        )
    if mode == "model" and veh.hvac_model is None:
        raise ScenarioError(
            "hvac = 'model' needs a vehicle with [auxiliary.hvac_model]",
            file=sc.file,
            key=f"{_where(sc, spec).split(': ', 1)[1]}.loads.hvac",
            value=mode,
            expected="a vehicle file with auxiliary.hvac_model, or hvac = 'measured' / 'none'",
        )
    return mode


def trip_channels(cyc: Cycle, hvac: str, veh: Vehicle) -> np.ndarray | None:
    """Per-sample inputs of a logged trip for the engine (see evsim.sim.engine.Trace.channels).

    The measured HVAC power (heater plus compressor) when ``hvac`` is
    ``measured``, else 0; the pack and the ambient temperature where the log
    has them, else the vehicle's ``battery.temperature_c`` and
    ``environment.ambient_temperature_c``.
    Empty cells are bridged linearly from their neighbours; None for a plain cycle.
    """
    log = cyc.measured
    if log is None:
        return None
    t = cyc.time_s
    n = t.size
    hvac_w = np.zeros(n)
    if hvac == "measured":
        implausible = heater_implausible(log)
        for c in HVAC_COLUMNS:
            if c in log.columns:
                if c == "heating_power_w" and implausible is not None:
                    hvac_w += _modelled_heating(log, t, veh)
                    continue
                col = log.at(c, t)
                hvac_w += np.where(np.isfinite(col), np.maximum(col, 0.0), 0.0)
    temps = []
    defaults = (veh.battery.temperature_c, veh.environment.ambient_temperature_c)
    for c, default in zip(
        ("battery_temperature_c", "ambient_temperature_c"), defaults, strict=True
    ):
        col = log.at(c, t) if c in log.columns else np.full(n, np.nan)
        temps.append(np.where(np.isfinite(col), col, default))
    return np.column_stack([hvac_w, *temps])


#: The heater plausibility check: at standstill the logged heater and compressor power may
#: exceed the pack's whole draw by this much [W] (sensor noise) on at most this share of samples.
HEATER_SLACK_W, HEATER_IMPLAUSIBLE_SHARE = 200.0, 0.1


def heater_implausible(log: Any) -> str | None:
    """Why a log's heater signal cannot be the heater's power (None: it can).

    At standstill the pack supplies only the auxiliaries, so the logged heater
    plus compressor power cannot exceed the pack's power (``battery_power_mean_w``,
    else U I) by more than :data:`HEATER_SLACK_W` on more than
    :data:`HEATER_IMPLAUSIBLE_SHARE` of the standstill samples. The TUM dataset's
    summer trips fail it (its description says their heater measurement is
    incomplete): such a heater signal is replaced by the vehicle's HVAC model.
    """
    cols = log.columns
    if "heating_power_w" not in cols:
        return None
    if "battery_power_mean_w" in cols:
        pack = np.asarray(cols["battery_power_mean_w"], dtype=float)
    elif "battery_voltage_v" in cols and "battery_current_a" in cols:
        pack = np.asarray(cols["battery_voltage_v"]) * np.asarray(cols["battery_current_a"])
    else:
        return None
    hv = np.nan_to_num(np.asarray(cols["heating_power_w"], dtype=float))
    if "aircon_power_w" in cols:
        hv = hv + np.nan_to_num(np.asarray(cols["aircon_power_w"], dtype=float))
    still = (np.asarray(log.speed_mps) <= 0.0) & np.isfinite(pack)
    if still.sum() < 10:
        return None
    share = float(np.mean(hv[still] > pack[still] + HEATER_SLACK_W))
    if share <= HEATER_IMPLAUSIBLE_SHARE:
        return None
    return (
        f"heating_power_w exceeds the pack's whole draw at standstill on {share:.0%} of the "
        f"standstill samples (limit {HEATER_IMPLAUSIBLE_SHARE:.0%})"
    )


def _modelled_heating(log: Any, t: np.ndarray, veh: Vehicle) -> np.ndarray:
    """The heating half of the vehicle's HVAC model at the log's ambient temperature [W] (0 without one)."""
    hv = veh.hvac_model
    if hv is None or "ambient_temperature_c" not in log.columns:
        return np.zeros(t.size)
    amb = log.at("ambient_temperature_c", t)
    amb = np.where(np.isfinite(amb), amb, veh.environment.ambient_temperature_c)
    return elementwise(
        lambda a: hvac_power_w(
            a, hv.heating_threshold_c, hv.heating_w_per_k, hv.heating_max_w, 0.0, 0.0, 0.0
        ),
        amb,
    )


def preflight(sc: Scenario, *, keep_prepared: bool = False) -> _VehicleCache:
    """Read every vehicle, map and input file the scenario names, and cost it, before anything runs.

    Bad input then fails at once, with nothing printed or written; so does a
    scenario whose work or memory is over a limit (:mod:`evsim.runs.cost`:
    each run's steps, and the memory of its runs, variations and studies).
    With ``keep_prepared`` each run's :class:`PreparedRun` is kept in the
    returned cache (``.prepared``), for a caller that runs them next.
    """
    check_costs(sc, None)  # what is known before any input is read
    cache = _VehicleCache(sc)
    cache.get({})
    budget, _ = memory_budget(sc)
    costs: dict[str, RunCost] = {}
    settings: dict[str, RunSettings] = {}
    for r in sc.runs:
        cache.get(r.overrides)
        p = prepare_run(sc, r, cache)
        if keep_prepared:
            cache.prepared[r.id] = p
        where = _where(sc, r).split(": ", 1)[1]
        settings[r.id] = p.settings
        try:  # the costing may evaluate one lap: its input errors name the run, as run_one's
            costs[r.id] = run_cost(
                where, r, p.cyc, p.veh, p.trace, p.settings, budget, rrd=writes_rrd(sc)
            )
        except InputError as e:
            raise type(e)(f"{_where(sc, r)}: {e}") from None
    total = check_costs(sc, costs, settings.__getitem__)
    cache.series_steps = series_step_limits(sc, costs, total)
    return cache


#: The vehicle parameter a wet road sets (a run's overrides, or a logged trip's notes).
ROAD_WET = "environment.road_wet"


def apply_trip_notes(
    sc: Scenario, spec: RunSpec, cyc: Cycle
) -> tuple[RunSpec, dict[str, Any] | None]:
    """The run as a logged trip's notes make it; and what was read and applied (None: no notes).

    A logged trip listed in its dataset's ``trips.csv``
    (:func:`evsim.inputs.trip_notes.trip_notes`) gets the wet road its weather
    says (``environment.road_wet = true``) unless the scenario sets
    ``environment.road_wet`` (the run's or the vehicle's overrides), and the
    extra load its note gives (``payload_kg``) unless the scenario sets the
    payload (the run's or the scenario's ``[loads]``). ``loads.trip_notes =
    'ignore'`` reads nothing. A dry weather sets nothing: the road is dry by
    default, and a scenario's wet road stands.
    """
    if cyc.measured is None or spec.trip_notes == "ignore":
        return spec, None
    notes = trip_notes(cyc.source)
    if notes is None:
        return spec, None
    applied: dict[str, Any] = {}
    kept: dict[str, str] = {}
    if notes.road_wet:
        if ROAD_WET in spec.overrides or ROAD_WET in sc.vehicle_overrides:
            kept[ROAD_WET] = "set by the run"
        else:
            applied[ROAD_WET] = True
            spec = replace(spec, overrides={**spec.overrides, ROAD_WET: True})
    if notes.payload_kg is not None:
        if spec.payload_set:
            kept["loads.payload_kg"] = "set by the run"
        else:
            applied["loads.payload_kg"] = notes.payload_kg
            spec = replace(spec, payload_kg=notes.payload_kg, payload_set=True)
    return spec, {**notes.to_dict(), "applied": applied, "not_applied": kept}


@dataclass(frozen=True)
class PreparedRun:
    """A run ready for the engine: its input, vehicle, trace and settings (:func:`prepare_run`).

    ``spec`` is the run as it runs: the scenario's, with a logged trip's notes
    applied (:func:`apply_trip_notes`; ``notes`` says what they were).
    """

    cyc: Cycle
    veh: Vehicle
    trace: Trace
    settings: RunSettings
    soc_from: str | None
    hvac: str
    hvac_note: str | None
    spec: RunSpec
    notes: dict[str, Any] | None = None


def prepare_run(sc: Scenario, spec: RunSpec, vehicles: _VehicleCache) -> PreparedRun:
    """What :func:`run_one` hands the engine: the input with its per-sample channels, the
    vehicle (initial SOC from a log, HVAC model only where the run asks), the settings.

    Tools that run a scenario's runs themselves (fitting, benchmarks) build them here, so
    they run exactly what ``evsim`` runs.
    """
    cyc = make_input(sc, spec)
    try:
        spec, notes = apply_trip_notes(sc, spec, cyc)
    except InputError as e:
        raise type(e)(f"{_where(sc, spec)}: {e}") from None
    overrides, soc_from = initial_soc_overrides(sc, spec, cyc)
    veh = vehicles.get(overrides)
    hvac = hvac_mode(sc, spec, cyc, veh)
    channels = trip_channels(cyc, hvac, veh)
    hvac_note = heater_implausible(cyc.measured) if hvac == "measured" else None
    if hvac_note is not None:
        hvac_note += (
            ": the heater's power is the vehicle's HVAC model (heating half) instead"
            if veh.hvac_model is not None
            else ": it is left out (the vehicle has no HVAC model to replace it)"
        )
    if hvac != "model" and veh.hvac_model is not None:
        veh = veh.with_(hvac_model=None)  # the kernel models HVAC only where the run asks
    trace = Trace(cyc.time_s, cyc.speed_mps, cyc.grade_pct, cyc.name, channels)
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
    settings = spec.settings(aux, sc.tolerance_mps)
    if vehicles.series_steps:  # costed: a variation run has its base run's id, or the most
        limits = vehicles.series_steps
        limit = limits.get(spec.id, max(limits.values()))
        settings = replace(settings, max_series_steps=limit)
    return PreparedRun(cyc, veh, trace, settings, soc_from, hvac, hvac_note, spec, notes)


def vehicle_warnings(sc: Scenario, vehicles: _VehicleCache) -> list[str]:
    """The scenario's vehicle values outside what road vehicles have, each line once.

    The scenario's vehicle (file and ``vehicle.overrides``) is named by its name;
    a value that only a run's overrides give is prefixed with the ids of the runs
    that give it (:func:`evsim.analysis.plausibility.implausible_values`).
    """
    base = vehicles.get({})
    base_lines = implausible_values(base)
    out = [f"vehicle '{base.name}': {w}" for w in base_lines]
    by_line: dict[str, list[str]] = {}
    for r in sc.runs:
        if not r.overrides:
            continue
        for w in implausible_values(vehicles.get(r.overrides)):
            if w not in base_lines:
                by_line.setdefault(w, []).append(r.id)
    for w, ids in by_line.items():
        out.append(f"run{'s' if len(ids) > 1 else ''} {', '.join(ids)} (overrides): {w}")
    return out


#: Most steps :func:`first_laps` runs for one run (two laps of it): above, the run is
#: left to ``evsim run`` (about a second of the engine; a lap this long is a day's log).
VALIDATE_MAX_STEPS = 2_000_000


class _LapsDone(Exception):
    """Raised by :func:`first_laps`' progress hook: the laps it wanted are walked."""


@dataclass(frozen=True)
class FirstLaps:
    """What running a run's first laps gives (:func:`first_laps`).

    ``outcome`` is the whole run when it ended within them (an input that does
    not repeat is one lap), else None; ``laps_run`` the laps walked (0: not run,
    ``skipped`` says why). ``warnings`` are the run's warnings: the whole run's
    (:meth:`RunOutcome.warnings`) when it ended, else those its input and vehicle
    give without running (a speed beyond the top speed, the input's gaps).
    """

    spec: RunSpec
    outcome: RunOutcome | None
    laps_run: int
    skipped: str = ""
    warnings: tuple[str, ...] = ()


def first_laps(sc: Scenario, spec: RunSpec, vehicles: _VehicleCache) -> FirstLaps:
    """Run ``spec`` as :func:`run_one` does until the engine's first-lap checks are made.

    The engine decides after the first lap whether a repeating run's stop can
    ever be reached and whether it lies beyond ``max_steps`` (the runaway
    guard), and inside a lap whether a ``follow`` run can move at all; this runs
    the run with its own settings (series and mode events off) and stops it at
    the end of its second lap, the first moment after those checks that the
    engine reports back (its progress hook). Everything the run would reject
    there raises here, as :func:`run_one` raises it. A run of more than
    :data:`VALIDATE_MAX_STEPS` steps in those laps is not run (``skipped``).
    """
    p = vehicles.prepared.get(spec.id) or prepare_run(sc, spec, vehicles)
    static = tuple(_input_warnings(p))
    per_lap = max(int(p.cyc.time_s.size) - 1, 1)
    laps = 2 if spec.repeat else 1
    if per_lap * laps > VALIDATE_MAX_STEPS:
        return FirstLaps(
            spec,
            None,
            0,
            f"not run: {laps} lap(s) of {per_lap} steps are over validate's "
            f"{VALIDATE_MAX_STEPS:,} steps",
            static,
        )
    settings = replace(p.settings, keep_series=False, record_mode_events=False)
    walked = 0

    def stop_after_two(t_s: float) -> None:
        nonlocal walked
        walked += 1
        if walked >= 2:
            raise _LapsDone

    try:
        res = simulate(p.veh, p.trace, settings, progress=stop_after_two)
    except _LapsDone:
        return FirstLaps(spec, None, walked, "", static)
    except InputError as e:
        raise type(e)(f"{_where(sc, spec)}: {e}") from None
    outcome = _outcome(p, res)
    return FirstLaps(spec, outcome, walked, "", tuple(outcome.warnings()))


def _input_warnings(p: PreparedRun) -> list[str]:
    """A run's warnings known before it runs: its input's top speed, its gaps, a logged
    trip's clipped grade."""
    return (
        speed_warning(p.cyc.max_speed_mps, p.veh, p.settings.trace_miss)
        + gap_warnings(p.cyc)
        + grade_warnings(p.cyc)
    )


def run_one(
    sc: Scenario,
    spec: RunSpec,
    vehicles: _VehicleCache,
    progress: Callable[[float], None] | None = None,
) -> RunOutcome:
    p = prepare_run(sc, spec, vehicles)
    try:
        res = simulate(p.veh, p.trace, p.settings, progress=progress)
    except Exception as e:  # add the run id to input errors
        if isinstance(e, InputError):
            raise type(e)(f"{_where(sc, spec)}: {e}") from None
        raise
    return _outcome(p, res)


def _outcome(p: PreparedRun, res: Any) -> RunOutcome:
    """The outcome of a prepared run: its spec (as it ran), inputs and the engine's result."""
    return RunOutcome(
        p.spec,
        p.veh,
        p.cyc,
        res,
        initial_soc_from=p.soc_from,
        hvac=p.hvac,
        hvac_note=p.hvac_note,
        trip_notes=p.notes,
        channels=p.trace.channels,
    )


@dataclass(frozen=True)
class _VariantPair:
    """One Table III row's runs: the base run, the 'before' spec (None: the base run) and 'after'."""

    index: int
    var: dict[str, Any]
    base_id: str
    before_value: float
    before: RunSpec | None
    after: RunSpec
    to: float


def _variant_pairs(
    sc: Scenario, base_specs: dict[str, tuple[RunSpec, Vehicle]]
) -> Iterator[_VariantPair]:
    """Every variation's specs, each id checked unique (a lost Parquet file otherwise).

    ``base_specs`` maps a run id to its spec and the vehicle its run uses (the
    value a variation starts from is read there).
    """
    ids: dict[str, str] = {rid: f"runs ({rid})" for rid in base_specs}  # id -> where it was made

    def unique(run_id: str, where: str) -> str:
        """A variant's id, refused if another run has it (its Parquet file would be lost)."""
        if run_id in ids:
            raise ScenarioError(
                f"makes run {run_id!r}, the same run as {ids[run_id]}",
                file=sc.file,
                key=where,
                expected="each variation's value once per parameter and run",
            )
        ids[run_id] = where
        return run_id

    for i, var in enumerate(sc.variations):
        path = var["parameter"]
        node = all_parameter_paths()[path]
        for rid in var["runs"]:
            spec, veh = base_specs[rid]
            key = f"variations[{i}]"
            before_val = _current_value(spec, veh, path)
            spec_b = None
            if var["from"] is not None and not math.isclose(
                var["from"], before_val, rel_tol=1e-12, abs_tol=1e-12
            ):
                frm = node.check(var["from"], f"{key}.from", sc.file)
                run_b = unique(f"{rid}@{path}={_id_number(frm)}", f"{key}.from")
                spec_b = _renamed(with_parameter(spec, path, frm), run_b)
            to = node.check(var["to"], f"{key}.to", sc.file)
            spec_a = with_parameter(spec, path, to)
            spec_a = _renamed(spec_a, unique(f"{rid}@{path}={_id_number(to)}", f"{key}.to"))
            yield _VariantPair(i, var, rid, before_val, spec_b, spec_a, to)


def check_variations(sc: Scenario, vehicles: _VehicleCache) -> int:
    """What :func:`run_variations` refuses before it runs a variant, without running any.

    Each variant's id is checked unique and its run prepared (:func:`prepare_run`:
    its vehicle built with the varied value, its input read, a ``follow`` run's
    slope held to the gradeability), as ``evsim validate`` needs. Returns the
    number of variant runs.
    """
    bases = {}
    for r in sc.runs:
        p = vehicles.prepared.get(r.id) or prepare_run(sc, r, vehicles)
        bases[r.id] = (p.spec, p.veh)
    n = 0
    for pair in _variant_pairs(sc, bases):
        for spec in (pair.before, pair.after):
            if spec is not None:
                prepare_run(sc, spec, vehicles)
                n += 1
    return n


def run_variations(
    sc: Scenario, runs: list[RunOutcome], vehicles: _VehicleCache
) -> tuple[list[RunOutcome], list[dict[str, Any]]]:
    """The paper's Table III form: one parameter from -> to on the listed runs (range at 80 %)."""
    by_id = {o.id: o for o in runs}
    outs: list[RunOutcome] = []
    rows: list[dict[str, Any]] = []
    for pair in _variant_pairs(sc, {o.id: (o.spec, o.vehicle) for o in runs}):
        var, rid, path, to = pair.var, pair.base_id, pair.var["parameter"], pair.to
        before = by_id[rid]
        if pair.before is not None:
            before = run_one(sc, pair.before, vehicles)
            before.variant_of, before.label = rid, f"{path} = {_id_number(var['from'])}"
            outs.append(before)
        spec_a = pair.after
        after = run_one(sc, spec_a, vehicles)
        after.variant_of, after.label = rid, f"{path} = {_id_number(to)}"
        outs.append(after)
        rb = before.result.range_km.get("80")
        ra = after.result.range_km.get("80")
        refb = (var["reference_before_km"] or {}).get(rid)
        refa = (var["reference_after_km"] or {}).get(rid)
        rows.append(
            {
                "parameter": path,
                "label": var["label"] or path,
                "from": var["from"] if var["from"] is not None else pair.before_value,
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


def _id_number(x: float) -> str:
    """A parameter value in a run id: ``%g`` where that is exact, else ``repr`` (all digits).

    ``%g`` keeps 6 digits, so 10.5 and 10.5000001 would both be ``10.5``: one run
    id for two runs, and one Parquet file silently lost. ``repr`` round-trips.
    """
    short = f"{x:g}"
    return short if float(short) == x else repr(float(x))


def _renamed(spec: RunSpec, new_id: str) -> RunSpec:
    return replace(spec, id=new_id, name=new_id, reference=None)


def _current_value(spec: RunSpec, veh: Vehicle, path: str) -> float:
    if path == "road.slope_pct":
        return spec.slope_pct
    if path == "loads.payload_kg":
        return spec.payload_kg
    if path == "loads.auxiliary_w":
        return spec.auxiliary_w if spec.auxiliary_w is not None else veh.auxiliary_w
    val = veh.parameters.get(path)
    if val is None:
        return math.nan
    return float(val)
