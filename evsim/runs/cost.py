"""What a scenario will cost, estimated before it runs, and refused when it is too much.

A scenario's work is its runs (each ``laps x steps per lap``), its Table III
variation runs and its studies (``variants per base run x base runs``); its
memory is what the results keep until the outputs are written. Both are
estimated from the loaded scenario and its inputs without running it
(:func:`check_costs`, called by :func:`evsim.runs.runner.preflight`, so
``evsim validate`` costs a scenario too), and a scenario over a limit is
refused at once with one line that names the key, the estimate and the limit:

* a run needing more than the engine's ``max_steps`` steps (the runaway guard
  of :class:`evsim.sim.engine.RunSettings`): its stop lies too far away;
* a run needing more than the engine's ``max_walk_laps`` laps: its lap is so
  short (seconds) that walking lap after lap to the stop takes minutes;
* a scenario needing more memory than the budget (:func:`memory_budget`);
* a study needing more than :data:`STUDY_MAX_STEPS` engine steps in all
  (:func:`check_study_work`: its variants times each base run's steps).

How a run is costed
-------------------
Steps per lap are the input's samples (less one). Laps: one for an input that
does not repeat; otherwise the first stop reached of ``laps``, ``time_s / lap
duration``, ``distance_km / lap distance`` and, for a SOC stop, ``(initial SOC
- lowest threshold) / SOC drawn by one lap``: that lap is evaluated once by the
engine (series not kept, memory bounded by its block) only when the other
stops do not already bound the run within the limits.

Memory, in bytes (sizes measured on evsim's own runs, rounded up):

* a recorded run keeps :data:`SERIES_BYTES_PER_STEP` per step (its ~70 series
  columns, about 490 bytes a step, and the frames and files the outputs make
  from it), and :data:`RRD_BYTES_PER_STEP` more when the Rerun recording is
  written (Rerun's columns, its encoder's buffers and the file, in memory);
* the recording's layout costs :data:`RRD_TAB_BYTES` a tab (one for each of the
  first :data:`MAX_RUN_TABS` runs and variation runs);
* every run, recorded or not, costs :data:`RUN_BYTES` (its result, events,
  tables, report rows and figures), :data:`RRD_RUN_BYTES` more with a Rerun
  recording (its motor map, lanes, events and properties), and
  :data:`LAP_BYTES` a lap (its mode events, and the pieces of a recorded
  series before they are joined);
* a study keeps :data:`STUDY_BYTES_PER_VARIANT` per variant (its row of
  parameters and summaries, in the batch's columns and the study's tables),
  plus the series of the variants it records.

The budget is ``EVSIM_MEMORY_BUDGET_GB`` if set, else the scenario's
``[simulation] memory_budget_gb``, else :data:`DEFAULT_BUDGET_FRACTION` of the
machine's physical memory.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from evsim.errors import InputError, ScenarioError
from evsim.inputs.cycles import Cycle
from evsim.inputs.scenario import RunSpec, Scenario
from evsim.inputs.study_spec import variant_count
from evsim.model.components import Vehicle
from evsim.sim.engine import RunSettings, Trace, simulate

if TYPE_CHECKING:
    from collections.abc import Callable

#: Share of the machine's physical memory a scenario may use by default.
DEFAULT_BUDGET_FRACTION = 0.5
#: The environment variable that sets the memory budget [GB] (wins over the scenario's key).
BUDGET_ENV = "EVSIM_MEMORY_BUDGET_GB"
#: The scenario key that sets it.
BUDGET_KEY = "[simulation] memory_budget_gb"
#: Bytes a recorded run keeps per step without a Rerun recording: a run of 600,000
#: steps was measured at 700 bytes a step with results.json only, 850 with the
#: Parquet series and the reports (peak of the process tree, less its start).
SERIES_BYTES_PER_STEP = 1024
#: Bytes a step adds when the Rerun recording is written: the same run, 1,820 more.
RRD_BYTES_PER_STEP = 2048
#: Bytes every run costs whatever its length (result, events, tables, its share of the
#: outputs): 300 one-lap ECE 15 runs were measured at 0.55 MB each without a recording
#: (less their series), and 10,000 runs of a 20 s cycle at 1.5 MB each.
RUN_BYTES = 1_500_000
#: Bytes a run adds when the Rerun recording is written (its own process): 1,000 runs of
#: 20 steps were measured at 2.1 MB each, the 300 runs at 2.4 MB each less their steps.
RRD_RUN_BYTES = 2_500_000
#: Runs given a tab of their own in the recording's layout (:mod:`evsim.output.recording`;
#: and variation runs, in its Table III tab): 48 keeps every tab of the bundled scenarios
#: (40 logged trips), and hundreds of tabs would read as nothing. The runs beyond are in
#: the compare and Table III plots and the recording's entity tree; a last tab names them.
MAX_RUN_TABS = 48
#: Bytes a run's tab adds to the recording's process: 150 one-lap runs were measured
#: at 4.7 MB a tab (the layout of its views, Rerun's blueprint store).
RRD_TAB_BYTES = 5_000_000
#: Bytes a walked lap keeps whatever its length: a 2-step lap repeated to an empty pack
#: was measured at 9.8 kB a lap recorded, 3.2 kB not (mode events, series pieces).
LAP_BYTES = 10_000
#: Bytes a study keeps per variant: 40,000 variants of a random study were measured at
#: about 5.7 kB each (batch columns, variant table, summaries); rounded up.
STUDY_BYTES_PER_VARIANT = 8192
#: Variants a sweep study adds per numeric parameter (elasticity pair, low and high) and once (base).
DERIVED_PER_PARAMETER, DERIVED_BASE = 4, 1

GB = 1e9
#: Engine steps a study may take in all (variants x steps of each base run): about 2 h of
#: one core at the batch's 1.5 M variant-steps a second. ``EVSIM_STUDY_MAX_STEPS`` sets it.
STUDY_MAX_STEPS = 1e10
#: How many batch steps one step of a 'follow' variant counts for: the engine walks such a
#: variant at some 0.17 M steps a second (it searches each step's reachable speed), a tenth
#: of the batch's rate (a probe's 1000-variant follow grid: 1.1e7 steps, 67 s).
FOLLOW_STEP_WEIGHT = 10.0
#: The environment variable that sets :data:`STUDY_MAX_STEPS`.
STUDY_STEPS_ENV = "EVSIM_STUDY_MAX_STEPS"


@dataclass(frozen=True)
class RunCost:
    """A run's estimated work and memory."""

    #: where the run is in its file (``runs[i] (id)``) and the key of its binding stop
    where: str
    stop_key: str
    steps_per_lap: int
    laps: float
    #: how the laps were found, e.g. "stop.time_s / 1180 s per lap"
    laps_from: str
    record: bool
    #: the binding stop's value, as the scenario gives it
    stop_value: object = None
    #: whether the scenario writes the Rerun recording (``rrd`` in its artefacts)
    rrd: bool = True

    @property
    def steps(self) -> float:
        return self.laps * self.steps_per_lap

    @property
    def bytes(self) -> float:
        series = self.steps * step_bytes(self.rrd) if self.record else 0.0
        return run_bytes(self.rrd) + self.laps * LAP_BYTES + series


def step_bytes(rrd: bool) -> float:
    """Bytes a recorded step keeps, with or without the Rerun recording."""
    return float(SERIES_BYTES_PER_STEP + (RRD_BYTES_PER_STEP if rrd else 0))


def run_bytes(rrd: bool) -> float:
    """Bytes a run keeps whatever its length, with or without the Rerun recording."""
    return float(RUN_BYTES + (RRD_RUN_BYTES if rrd else 0))


def writes_rrd(sc: Scenario) -> bool:
    """Whether ``sc`` writes the Rerun recording (its costliest output in memory)."""
    return "rrd" in sc.artefacts


def memory_budget(sc: Scenario) -> tuple[float, str]:
    """The memory budget [bytes] and where it comes from (for the refusal's message)."""
    env = os.environ.get(BUDGET_ENV, "").strip()
    if env:
        gb = _positive_env(
            BUDGET_ENV, env, "gigabytes", "e.g. 8 (or unset: half the machine's memory)"
        )
        return gb * GB, f"{BUDGET_ENV}={env}"
    gb_key = (sc.raw.get("simulation") or {}).get("memory_budget_gb")
    if gb_key is not None:
        return float(gb_key) * GB, f"{BUDGET_KEY} = {gb_key:g}"
    total = physical_memory_bytes()
    return DEFAULT_BUDGET_FRACTION * total, (
        f"{DEFAULT_BUDGET_FRACTION:.0%} of this machine's {total / GB:.1f} GB"
    )


def physical_memory_bytes() -> float:
    """The machine's physical memory [bytes] (``os.sysconf``; 8 GB where it cannot say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 * GB


def run_cost(
    where: str,
    spec: RunSpec,
    cyc: Cycle,
    veh: Vehicle,
    trace: Trace,
    settings: RunSettings,
    budget_bytes: float,
    *,
    rrd: bool = True,
) -> RunCost:
    """Estimate one run's steps and memory (one lap evaluated only when needed).

    ``rrd``: whether the scenario writes the Rerun recording (:func:`writes_rrd`).
    """
    n = max(int(cyc.time_s.size) - 1, 1)

    values = {
        "stop.laps": spec.max_laps,
        "stop.time_s": spec.max_time_s,
        "stop.distance_km": spec.max_distance_km,
        "stop.soc": list(spec.soc_thresholds),
        "repeat": spec.repeat,
    }

    def cost(laps: float, key: str, src: str) -> RunCost:
        return RunCost(where, key, n, laps, src, spec.record, values.get(key), rrd)

    if not spec.repeat:
        return cost(1.0, "repeat", "one pass (repeat = false)")
    dur = float(cyc.duration_s)
    lap_m = float(cyc.distance_m)
    bounds: list[tuple[float, str, str]] = []
    if spec.max_laps:
        bounds.append((float(spec.max_laps), "stop.laps", f"stop.laps = {spec.max_laps}"))
    if spec.max_time_s and dur > 0:
        bounds.append(
            (
                _ceil(spec.max_time_s / dur),
                "stop.time_s",
                f"stop.time_s = {spec.max_time_s:g} s at {dur:g} s a lap",
            )
        )
    if spec.max_distance_km and lap_m > 0:
        bounds.append(
            (
                _ceil(spec.max_distance_km * 1000.0 / lap_m),
                "stop.distance_km",
                f"stop.distance_km = {spec.max_distance_km:g} at {lap_m / 1000:.3g} km a lap",
            )
        )
    best = min(bounds, default=(math.inf, "stop", ""))
    if _within(cost(*best), settings, budget_bytes):
        return cost(*best)
    soc = _soc_laps(veh, trace, settings)
    if soc is not None and soc[0] < best[0]:
        return cost(*soc)
    if math.isinf(best[0]):  # no stop it can reach: the engine says so after the first lap
        return cost(1.0, "stop", "the first lap")
    return cost(*best)


def _ceil(laps: float) -> float:
    """Whole laps; inf stays inf (a lap of 1e-320 m: math.ceil raises on it)."""
    return float(math.ceil(laps)) if math.isfinite(laps) else math.inf


def _within(c: RunCost, settings: RunSettings, budget_bytes: float) -> bool:
    return (
        c.steps <= settings.max_steps
        and c.laps <= settings.max_walk_laps
        and c.bytes <= budget_bytes
    )


def _soc_laps(veh: Vehicle, trace: Trace, settings: RunSettings) -> tuple[float, str, str] | None:
    """Laps to the lowest SOC threshold, from the SOC one lap draws (None: no SOC stop it reaches)."""
    if not settings.soc_thresholds:
        return None
    lowest = min(settings.soc_thresholds)
    soc0 = veh.battery.initial_soc
    if lowest >= soc0:
        return 1.0, "stop.soc", "the initial SOC is at the threshold"
    one = replace(
        settings,
        max_laps=1.0,
        max_time_s=math.inf,
        max_distance_m=math.inf,
        keep_series=False,
        record_mode_events=False,
        events=(),
    )
    res = simulate(veh, trace, one)
    # the SOC the lap draws, Q / Q_N (eq. 14), not soc0 - final_soc: on a pack large enough
    # that 0.9 - 3e-21 rounds to 0.9 the difference is 0, and the stop would pass as unreachable
    drawn = res.charge_c / veh.battery.capacity_c
    if res.stop_reason == "lowest SOC threshold":
        return 1.0, "stop.soc", "reached in the first lap"
    if not drawn > 0:
        return None
    laps = math.ceil((soc0 - lowest) / drawn)
    return (
        float(laps),
        "stop.soc",
        f"SOC {soc0:g} to {lowest:g} at {drawn:.3g} a lap (the first lap's draw)",
    )


def check_costs(
    sc: Scenario,
    costs: dict[str, RunCost] | None,
    settings_of: Callable[[str], RunSettings] | None = None,
) -> float:
    """Refuse a scenario over a limit (see the module docstring); its estimated bytes otherwise.

    ``costs`` maps run ids to their :class:`RunCost`. With None, only what is
    known before any input is read is costed (each run at :func:`run_bytes`,
    the studies' variants): a lower bound that refuses 10,000 runs or a
    billion variants before their files are read.
    """
    budget, budget_from = memory_budget(sc)
    for rid, c in (costs or {}).items():
        limit = settings_of(rid).max_steps if settings_of is not None else math.inf
        if c.steps > limit:
            raise ScenarioError(
                f"this run needs about {_num(c.steps)} steps ({_num(c.laps)} laps of "
                f"{c.steps_per_lap} steps; laps from {c.laps_from}); the engine's limit is "
                f"{_num(limit)} steps a run",
                file=sc.file,
                key=f"{c.where}.{c.stop_key}",
                value=c.stop_value,
                expected="a nearer stop (stop.laps, stop.time_s, stop.distance_km or a higher "
                "SOC threshold), a larger dt_s or a shorter input",
            )
        lap_limit = settings_of(rid).max_walk_laps if settings_of is not None else math.inf
        if c.laps > lap_limit:
            raise ScenarioError(
                f"this run needs about {_num(c.laps)} laps of {c.steps_per_lap} step(s) (laps "
                f"from {c.laps_from}); the engine walks at most {_num(lap_limit)} laps a run",
                file=sc.file,
                key=f"{c.where}.{c.stop_key}",
                value=c.stop_value,
                expected="a nearer stop (stop.laps, stop.time_s, stop.distance_km or a higher "
                "SOC threshold) or a longer input (a lap of a few minutes, not seconds)",
            )
    parts = _parts(sc, costs)
    total = sum(p[0] for p in parts)
    if total > budget:
        big = max(parts, key=lambda p: p[0])
        raise ScenarioError(
            f"this scenario needs about {_gb(total)} (the most, {_gb(big[0])}, for "
            f"{big[2]}; {len(sc.runs)} run(s)); the budget is {_gb(budget)} ({budget_from}; "
            f"set with {BUDGET_ENV} or {BUDGET_KEY})",
            file=sc.file,
            key=big[1],
            expected="fewer variants, runs or steps (a nearer stop, a larger dt_s, "
            "record = false), or a larger budget",
        )
    if costs is not None and settings_of is not None:
        check_study_work(sc, costs, settings_of)
    return total


def series_step_limits(
    sc: Scenario, costs: dict[str, RunCost], total_bytes: float
) -> dict[str, float]:
    """The steps each recorded run's series may keep: its estimate and what the budget
    leaves over the scenario's estimate (``total_bytes``, :func:`check_costs`).

    The estimate of a run with scheduled events is its first lap's repeated, but the
    events may change its load for good (a downhill from minute one); the engine stops
    such a run once its series outgrows this limit
    (:attr:`evsim.sim.engine.RunSettings.max_series_steps`), instead of walking on to
    its lap limit with gigabytes kept.
    """
    budget, _ = memory_budget(sc)
    spare = max(budget - total_bytes, 0.0) / step_bytes(writes_rrd(sc))
    return {rid: c.steps + spare for rid, c in costs.items()}


def check_study_work(
    sc: Scenario, costs: dict[str, RunCost], settings_of: Callable[[str], RunSettings]
) -> None:
    """Refuse a study whose variants x steps exceed :data:`STUDY_MAX_STEPS` (the per-study time cap).

    Each variant costs what its base run costs (:class:`RunCost`), except where
    the batch solves the run from one lap (``ignore``, no events, a SOC stop or
    none: :func:`evsim.sim.batch.needs_simulate`), where it costs one lap; a
    ``follow`` variant's steps count :data:`FOLLOW_STEP_WEIGHT` times. The
    base, elasticity and tornado variants of a sweep are counted as in
    :func:`_parts`.
    """
    if not sc.studies:  # nothing to cost, and no batch (nor polars, 0.3 s) to import
        return
    # lazy: the batch (and polars) only once a scenario with studies is costed
    from evsim.sim.batch import needs_simulate

    limit, limit_from = _study_limit()
    for i, st in enumerate(sc.studies):
        nv = variant_count(st)
        if st["kind"] != "calibration":
            nv += DERIVED_BASE + DERIVED_PER_PARAMETER * len(st["parameters"])
        work, parts = 0.0, []
        for rid in st["runs"]:
            c = costs[rid]
            one_lap = needs_simulate(settings_of(rid)) is None
            per = float(c.steps_per_lap) if one_lap else c.steps
            # a 'follow' variant's steps are the engine's searching ones, some 10x dearer
            weight = FOLLOW_STEP_WEIGHT if settings_of(rid).trace_miss != "ignore" else 1.0
            work += nv * per * weight
            parts.append(
                f"{rid}: {_num(per)} steps"
                + (" (one lap)" if one_lap else "")
                + (f" x {weight:g} (trace_miss = follow)" if weight != 1.0 else "")
            )
        if work > limit:
            raise ScenarioError(
                f"this study needs about {_num(work)} engine steps ({_num(nv)} variants x "
                f"{'; '.join(parts)}); the limit is {_num(limit)} steps a study ({limit_from})",
                file=sc.file,
                key=f"studies[{i}]",
                value=st.get("name"),
                expected="fewer variants or base runs, a nearer stop or a larger dt_s "
                f"(or a larger {STUDY_STEPS_ENV})",
            )


def _study_limit() -> tuple[float, str]:
    """:data:`STUDY_MAX_STEPS`, or ``EVSIM_STUDY_MAX_STEPS`` when set, and where it comes from."""
    env = os.environ.get(STUDY_STEPS_ENV, "").strip()
    if not env:
        return STUDY_MAX_STEPS, "the default"
    value = _positive_env(STUDY_STEPS_ENV, env, "steps", "e.g. 1e11 (or unset: 1e10)")
    return value, f"{STUDY_STEPS_ENV}={env}"


def _positive_env(name: str, text: str, unit: str, expected: str) -> float:
    """The environment variable ``name``'s value ``text`` as a finite number > 0, or an input error."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(
            f"not a positive number of {unit}", key=name, value=text, expected=expected
        )
    return value


def _parts(sc: Scenario, costs: dict[str, RunCost] | None) -> list[tuple[float, str, str]]:
    """The scenario's memory, part by part: (bytes, key, what)."""

    rrd = writes_rrd(sc)

    def bytes_of(rid: str) -> float:
        return costs[rid].bytes if costs is not None else run_bytes(rrd)

    def run_steps(rid: str) -> float:
        return costs[rid].steps if costs is not None else 0.0

    parts: list[tuple[float, str, str]] = []
    if rrd:
        tabs = min(len(sc.runs), MAX_RUN_TABS) + min(
            sum(2 * len(v["runs"]) for v in sc.variations), MAX_RUN_TABS
        )
        parts.append((tabs * RRD_TAB_BYTES, "outputs.artefacts", f"{tabs} tabs of the recording"))
    if costs is None:
        parts.append((len(sc.runs) * run_bytes(rrd), "runs", f"{len(sc.runs)} runs"))
    else:
        for c in costs.values():
            parts.append((c.bytes, c.where, f"{_num(c.steps)} steps"))
    for i, var in enumerate(sc.variations):
        for rid in var["runs"]:
            parts.append((2 * bytes_of(rid), f"variations[{i}]", f"2 runs of {rid}"))
    for i, st in enumerate(sc.studies):
        nv = variant_count(st)
        if st["kind"] != "calibration":
            nv += DERIVED_BASE + DERIVED_PER_PARAMETER * len(st["parameters"])
        # the base is recorded for the figures; studies are not in the Rerun recording
        rec = len(st["record"]) + 1
        for rid in st["runs"]:
            b = nv * STUDY_BYTES_PER_VARIANT + rec * run_steps(rid) * step_bytes(False)
            parts.append((b, f"studies[{i}]", f"{_num(nv)} variants of {rid}"))
    return parts


def _gb(b: float) -> str:
    return f"{b / GB:.3g} GB"


def _num(x: float) -> str:
    return f"{x:.3g}" if x >= 1e6 else f"{x:g}"
