"""The Rerun recording of a scenario: every signal and event of every run, and its layout.

One scenario is one recording (one ``.rrd``, one recording id). Every run,
variation runs included, is the subtree ``/runs/<run id>/`` of it, so that any
runs can share a plot (a viewer panel draws from one recording only). The
blueprint stored in the file gives every run its own tab and adds tabs that
compare runs: all runs, and Table III before/after. ``docs/recording.md``
gives the layout and the reasons for it.

Inside a run the entities mirror the components along the power path:
``driver`` (the input trace), ``vehicle`` (chassis motion), ``road_load``,
``shaft`` (wheel shaft and friction brakes), ``gearbox``, ``motor`` (with its
efficiency ``map``), ``battery``, ``auxiliary``, ``energy`` (cumulative, by
kind), ``solver`` (step times), ``state`` (the drive mode and the limit flags
as state lanes) and ``events`` (a text log). A component's
entity holds its flows as series, each named with its unit
(``/runs/nedc/motor``: ``motor speed [rpm]``, ``motor mech power [kW]``, ...);
its states are child entities, one per unit (``/runs/nedc/battery/soc``).
Values are in the report's display units (km/h, kW, kN, km, kWh, SOC in %:
:data:`DISPLAY`), the entity paths keep the columns' SI names; a ``_c`` column
is a temperature [°C] when its name says so (``battery_temperature_c``), else a
charge [C] (``charge_drawn_c``).
:func:`signal_layout` is the mapping, column by column. A run whose input is
a logged trip also gets the log's measured signals as logged (speed, battery
power, current, voltage, SOC, HVAC power: :func:`measured_traces`) under
``/runs/<run id>/measured/``, each drawn in the same plots as its simulated
counterpart (``simulated`` beside ``measured``).

Timelines: ``sim_time`` (a duration in integer nanoseconds, rounded from the
result's seconds, never float-truncated) and ``distance_mm`` (a sequence: the
achieved distance in integer millimetres, as Rerun timelines are integers).
Every row of a run's time series is one step, logged at the step's end time;
a step whose values repeat both neighbours' is left out of its entity
(:func:`kept_rows`: nothing drawn or read changes).
Flows (forces, powers, efficiency, ...) hold over their step and are drawn as
steps back to the step's start; states (speed, distance, SOC, cumulative
energies) are drawn linearly. State lanes change at the start of the step they
apply to.

Everything is sent with the columnar API (``send_columns``: one call per
entity and run, no per-step logging), and the file is finalised (``rerun rrd
verify`` passes). This module reads results only; it computes no physics.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from evsim import __version__
from evsim.output.alongside import EarlyJob, can_fork, early
from evsim.runs.cost import MAX_RUN_TABS
from evsim.sim.engine import MODE_NAMES

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from evsim.inputs.trips import MeasuredLog
    from evsim.model.components import Motor
    from evsim.runs.results import RunOutcome, ScenarioResult

#: The simulation-time timeline (duration, integer ns).
TIME_TIMELINE = "sim_time"
#: The distance timeline (sequence, integer mm of achieved distance).
DISTANCE_TIMELINE = "distance_mm"
#: Parent of all runs.
RUNS_ROOT = "runs"

NS_PER_S = 1_000_000_000
MM_PER_M = 1000

#: Unit suffix -> (unit shown in series names, entity name of several states in that unit).
UNITS: dict[str, tuple[str, str]] = {
    "_mps2": ("m/s²", "acceleration_mps2"),
    "_mps": ("m/s", "speed_mps"),
    "_rpm": ("rpm", "speed_rpm"),
    "_ohm": ("Ω", "resistance_ohm"),
    "_pct": ("%", "percent_pct"),
    "_m2": ("m²", "area_m2"),
    "_kg": ("kg", "mass_kg"),
    "_nm": ("N·m", "torque_nm"),
    "_s": ("s", "time_s"),
    "_m": ("m", "distance_m"),
    "_n": ("N", "force_n"),
    "_w": ("W", "power_w"),
    "_j": ("J", "energy_j"),
    "_v": ("V", "voltage_v"),
    "_a": ("A", "current_a"),
    "_c": ("C", "charge_c"),
    #: not a name's suffix: what :func:`_suffix_of` gives a temperature's ``_c``
    "_degc": ("°C", "temperature_c"),
}
_SUFFIXES = sorted((k for k in UNITS if k != "_degc"), key=len, reverse=True)
#: Words that make a ``_c`` column a temperature [°C] rather than a charge [C]
#: (``battery_temperature_c``, ``heating_threshold_c`` against ``charge_drawn_c``).
_TEMPERATURE_WORDS = ("temperature", "threshold")

#: Display units: the report's (km/h, kW, kN, km, kWh, SOC in %), not SI. Suffix ->
#: (unit, factor from the SI value). Values are sent multiplied by the factor; the
#: columns' names (and the entity paths made of them) keep their SI suffix.
DISPLAY: dict[str, tuple[str, float]] = {
    "_mps": ("km/h", 3.6),
    "_w": ("kW", 1e-3),
    "_n": ("kN", 1e-3),
    "_m": ("km", 1e-3),
    "_j": ("kWh", 1.0 / 3.6e6),
}
#: Dimensionless columns shown in per cent (the report's SOC axis).
DISPLAY_PERCENT = frozenset({"soc"})

#: Column -> component, where the name alone does not tell.
_COMPONENT_OF: dict[str, str] = {
    "time_s": "solver",
    "dt_s": "solver",
    "lap": "driver",
    "speed_target_mps": "driver",
    "distance_target_m": "driver",
    "speed_deficit_mps": "driver",
    "speed_mps": "vehicle",
    "speed_mean_mps": "vehicle",
    "acceleration_mps2": "vehicle",
    "distance_m": "vehicle",
    "mass_kg": "vehicle",
    "slope_pct": "road_load",
    "rolling_coefficient": "road_load",
    "force_shaft_n": "shaft",
    "brake_power_w": "shaft",
    "cell_power_w": "battery",
    "soc": "battery",
    "charge_drawn_c": "battery",
    "auxiliary_w": "auxiliary",
}
_PREFIXES = (
    ("energy_", "energy"),
    ("force_", "road_load"),
    ("shaft_", "shaft"),
    ("gearbox_", "gearbox"),
    ("motor_", "motor"),
    ("battery_", "battery"),
)
#: Components in display order: the power path from the road to the battery.
COMPONENTS = (
    "driver",
    "vehicle",
    "road_load",
    "shaft",
    "gearbox",
    "motor",
    "battery",
    "auxiliary",
    "energy",
    "solver",
    "other",
)
#: Columns that are states at the step end (linear inside the step), besides the
#: cumulative ``energy_*_j``; all other columns are flows of their step.
STATE_COLUMNS = frozenset(
    {
        "time_s",
        "speed_target_mps",
        "speed_mps",
        "speed_deficit_mps",
        "distance_m",
        "distance_target_m",
        "soc",
        "charge_drawn_c",
    }
)
#: Parent of the state lanes: the drive mode and the limit flags.
STATE_ENTITY = "state"
#: The drive mode's lane (the name sorts it first: the viewer orders lanes by name).
MODE_LANE = "state/drive_mode"

MODE_COLORS = {
    "standstill": 0xBDBDBDFF,
    "motoring": 0x43A047FF,
    "recuperation": 0x1E88E5FF,
    "braking": 0xFB8C00FF,
    "limited": 0xE53935FF,
}
FLAG_COLOR = 0xE53935FF
#: Tableau 10: the series of an entity and the runs of a comparison, in order.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
#: Fixed colours of the series of the paper's figures.
_COLORS: dict[str, tuple[int, int, int]] = {
    "speed_target_mps": (150, 150, 150),
    "speed_mps": (31, 119, 180),
    "force_shaft_n": (214, 39, 40),
    "shaft_power_w": (44, 160, 44),
    "motor_mech_power_w": (255, 127, 14),
    "motor_elec_power_w": (148, 103, 189),
    "battery_power_w": (214, 39, 40),
    "soc": (31, 119, 180),
}


# --------------------------------------------------------------------------- layout


def _suffix_of(column: str) -> str:
    """The unit key of a column: its suffix, except that a temperature's ``_c`` is ``_degc``."""
    suffix = next((s for s in _SUFFIXES if column.endswith(s)), "")
    if suffix == "_c" and any(w in column for w in _TEMPERATURE_WORDS):
        return "_degc"
    return suffix


def unit_of(column: str) -> str | None:
    """The SI unit a column's suffix names; None for dimensionless and coded columns."""
    suffix = _suffix_of(column)
    return UNITS[suffix][0] if suffix else None


def display_unit(column: str) -> tuple[str | None, float]:
    """The unit a column is shown in and the factor from its SI value.

    Speed in km/h, power in kW, force in kN, distance in km, energy in kWh and
    SOC in %, as the report shows them; everything else in its SI unit (factor 1).
    """
    if column in DISPLAY_PERCENT:
        return "%", 100.0
    suffix = _suffix_of(column)
    if suffix in DISPLAY:
        return DISPLAY[suffix]
    return (UNITS[suffix][0] if suffix else None), 1.0


def display_values(column: str, values: Any) -> NDArray[np.float64]:
    """A column's values in its display unit (:func:`display_unit`), as float64."""
    v = np.asarray(values, dtype=np.float64)
    factor = display_unit(column)[1]
    return v if factor == 1.0 else v * factor


def series_label(column: str) -> str:
    """A series' name: the column's words and display unit, ``battery_power_w`` -> ``battery power [kW]``."""
    suffix = next((s for s in _SUFFIXES if column.endswith(s)), "")
    stem = column[: -len(suffix)] if suffix else column
    return f"{stem.replace('_', ' ')} [{display_unit(column)[0] or '-'}]"


def component_of(column: str) -> str:
    """The component (entity below the run) a result column belongs to."""
    if column in _COMPONENT_OF:
        return _COMPONENT_OF[column]
    for prefix, comp in _PREFIXES:
        if column.startswith(prefix):
            return comp
    return "other"


def is_state(column: str) -> bool:
    """States are values at the step end (speed, distance, SOC, cumulative energy)."""
    return column in STATE_COLUMNS or (column.startswith("energy_") and column.endswith("_j"))


@dataclass(frozen=True)
class Signal:
    """A scalar entity of a run: its series, one per result column."""

    #: Path below the run, e.g. ``motor`` or ``battery/soc``.
    entity: str
    columns: tuple[str, ...]
    #: States (drawn linearly) or flows (drawn as steps).
    state: bool


@dataclass(frozen=True)
class Lane:
    """A state lane of a run: the drive mode or a boolean flag."""

    entity: str
    column: str


@dataclass(frozen=True)
class Layout:
    """Where each column of a run's time series goes."""

    signals: tuple[Signal, ...]
    lanes: tuple[Lane, ...]

    def locate(self, column: str) -> tuple[Signal, int]:
        """The entity holding a scalar column and the column's series index in it."""
        for sig in self.signals:
            if column in sig.columns:
                return sig, sig.columns.index(column)
        raise KeyError(column)


def signal_layout(series: Mapping[str, NDArray[Any]]) -> Layout:
    """Map a run's columns to entities that mirror the components.

    A component's flows are the series of the component's entity
    (``motor``); its states are child entities, one per unit, named after the
    column when alone (``battery/soc``), after the unit when several
    (``energy/energy_j``). The drive mode and the boolean flags are state
    lanes: ``state/drive_mode``, ``state/over_torque``, ...
    """
    flows: dict[str, list[str]] = {}
    states: dict[tuple[str, str], list[str]] = {}
    lanes: list[Lane] = []
    for col, values in series.items():
        if col == "mode":
            lanes.insert(0, Lane(MODE_LANE, col))
        elif np.asarray(values).dtype == np.bool_:
            lanes.append(Lane(f"{STATE_ENTITY}/{col}", col))
        elif is_state(col):
            states.setdefault((component_of(col), _suffix_of(col)), []).append(col)
        else:
            flows.setdefault(component_of(col), []).append(col)
    signals = [Signal(comp, tuple(cols), False) for comp, cols in flows.items()]
    for (comp, suffix), cols in states.items():
        leaf = cols[0] if len(cols) == 1 else UNITS[suffix][1] if suffix else "values"
        signals.append(Signal(f"{comp}/{leaf}", tuple(cols), True))
    return Layout(tuple(signals), tuple(lanes))


def run_keys(outcomes: Sequence[RunOutcome]) -> list[str]:
    """One entity-path part per run: its id, made unique (a repeated id gets ``~2``, ``~3``)."""
    seen: dict[str, int] = {}
    keys = []
    for o in outcomes:
        n = seen.get(o.id, 0) + 1
        seen[o.id] = n
        keys.append(o.id if n == 1 else f"{o.id}~{n}")
    return keys


def run_path(key: str) -> str:
    """Entity path of a run (its key escaped as one part: variation ids hold ``@ = .``)."""
    import rerun as rr

    return f"/{RUNS_ROOT}/{rr.escape_entity_path_part(key)}"


def time_ns(time_s: NDArray[np.float64] | Sequence[float]) -> NDArray[np.int64]:
    """Seconds -> integer nanoseconds, rounded to the nearest (a cast would truncate)."""
    return np.rint(np.asarray(time_s, dtype=np.float64) * NS_PER_S).astype(np.int64)


def distance_mm(distance_m: NDArray[np.float64] | Sequence[float]) -> NDArray[np.int64]:
    """Metres -> integer millimetres, rounded to the nearest."""
    return np.rint(np.asarray(distance_m, dtype=np.float64) * MM_PER_M).astype(np.int64)


def event_text(kind: str, message: str, soc: float, distance_m: float | None = None) -> str:
    """The text of an event's log entry: what happened, the SOC and where (in km).

    The distance is in the text because the log's timeline column would show
    the ``distance_mm`` timeline's raw integer (``#8 017 784``).
    """
    where = "" if distance_m is None else f", at {distance_m / 1000.0:.3f} km"
    return f"{kind}: {message} (SOC {soc:.4f}{where})"


def lane_states(column: str, values: NDArray[Any]) -> tuple[NDArray[np.str_], list[str]]:
    """A lane's state in each step, and all states the lane can take."""
    if column == "mode":
        return np.asarray(MODE_NAMES)[np.asarray(values)], list(MODE_NAMES)
    return np.where(np.asarray(values, dtype=bool), "true", "false"), ["false", "true"]


# --------------------------------------------------------------------------- writing


def load_rerun() -> None:
    """Import rerun and its blueprint module (about 0.5 s), so that writing can be timed apart."""
    import rerun
    import rerun.blueprint  # noqa: F401


def write_recording(sr: ScenarioResult, path: Path | str) -> None:
    """Write the scenario's recording, with its blueprint, to ``path`` (a finalised ``.rrd``).

    Parameters
    ----------
    sr : the scenario's results. A run that kept no time series (``record =
        false``) still gets its events and properties.
    path : the ``.rrd`` file to write (replaced if it exists).
    """
    with open_recording(sr, path):
        pass


@contextlib.contextmanager
def open_recording(sr: ScenarioResult, path: Path | str) -> Iterator[None]:
    """Send the scenario's recording to ``path``; the file is finalised when the block ends.

    Rerun's encoder thread compresses what was sent in the background, into
    memory: other work done inside the block (the report) overlaps with it.
    Leaving the block flushes the encoder, ends the stream (its footer: the
    file verifies) and writes the bytes to ``path`` in this thread. Rerun's own
    file sink is not used: on a full disk it logs to stderr and its flush (and
    the interpreter's exit) waits forever; here a failed write raises its
    ``OSError`` (ENOSPC, EIO, ...) at once. The stream is read in one piece, as
    reading it in parts gives a file whose checksums fail.
    """
    import rerun as rr

    outcomes = [*sr.runs, *sr.variation_runs]
    keys = run_keys(outcomes)
    target = Path(path)
    _create(target)  # a file that cannot be created fails here, before any work
    # one application id per scenario: the viewer keeps a blueprint per application id
    rec = rr.RecordingStream(f"evsim_{sr.scenario.name}")
    rec.set_log_time_enabled(False)
    stream = rec.binary_stream()  # in memory: Rerun never touches the disk
    try:
        rec.send_recording_name(sr.scenario.title or sr.scenario.name)
        _send_properties(rec, sr, outcomes, keys)
        for o, key in zip(outcomes, keys, strict=True):
            _send_run(rec, o, key)
        if untabbed(sr):
            rec.log(
                UNTABBED_ENTITY,
                rr.TextDocument(_untabbed_text(sr), media_type=rr.MediaType.MARKDOWN),
                static=True,
            )
        # active as well as default: opening the file shows this layout, not a stale one
        rec.send_blueprint(blueprint(sr), make_active=True, make_default=True)
        yield
    except BaseException:
        rec.disconnect()
        stream.read(flush=True)  # unread bytes would make Rerun log a warning when dropped
        raise
    rec.flush()
    rec.disconnect()  # ends the stream in memory (the footer); cannot block on the disk
    _write_rrd(target, stream.read(flush=True) or b"")


@contextlib.contextmanager
def recording_alongside(sr: ScenarioResult, path: Path | str) -> Iterator[dict[str, float]]:
    """Write the recording in a forked child process while this one goes on (the report).

    The recording costs some 4 s of CPU for the paper scenario (sending 6 M
    values, Rerun's encoder, the file) and the report about as much, all of it
    in Python or under the GIL; on two cores they take half as long side by
    side. The child is :func:`recording_early`'s, handed ``sr`` at once: it
    imports rerun and writes the file exactly as :func:`write_recording` would.
    The file is created here first, so that an unwritable target fails at once.
    Leaving the block waits for the child; an exception it raised (an
    ``OSError`` of a full disk, ...) is raised here, so the caller's error
    handling sees what it would inline. If the block is left by an exception
    (Ctrl-C, a failed report), the child is killed and reaped: nothing writes to
    the output once the caller cleans up.

    Where ``os.fork`` is missing (Windows), ``EVSIM_RECORDING_INLINE=1``, or Rerun
    is already loaded in this process (:func:`_write_here`), the recording is
    written in this process as the block ends. The dict yielded receives
    ``"recording wait"``: the seconds spent waiting for the child.
    """
    timings: dict[str, float] = {}
    with recording_early(path) as job:
        job.give(sr)
        yield timings
        job.result()
        timings["recording wait"] = job.waited_s


@contextlib.contextmanager
def recording_early(path: Path | str) -> Iterator[EarlyJob[None]]:
    """The recording's child, forked now, before the results exist: it imports Rerun (about
    0.8 s) while this process runs the scenario, then writes ``path`` once given them
    (:meth:`evsim.output.alongside.EarlyJob.give`; ``evsim`` does this, and
    :func:`recording_alongside` for results already made).

    The file is created here first, so that an unwritable target fails at once. Where
    the recording is written in this process instead (:func:`_write_here`), it is
    written when the job's result is asked for.
    """
    target = Path(path)
    _create(target)  # a file that cannot be created fails here, before any work
    with early(
        load_rerun,
        lambda sr: write_recording(sr, target),
        "writing the recording",
        inline=_write_here(),
    ) as job:
        yield job


def _write_here() -> bool:
    """Whether the recording is written in this process rather than a forked child: no
    ``os.fork`` (Windows), ``EVSIM_RECORDING_INLINE=1``, or Rerun already loaded here (its
    threads do not survive a fork: a child would wait for them; rerun-io/rerun#6223)."""
    return (
        not can_fork()
        or os.environ.get("EVSIM_RECORDING_INLINE") == "1"
        or "rerun_bindings" in sys.modules
    )


def _create(path: Path) -> None:
    with path.open("wb"):
        pass


def _write_rrd(path: Path, data: bytes) -> None:
    """Write the recording's bytes and sync them; a full disk raises OSError here."""
    with path.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _send_properties(
    rec: rr.RecordingStream,
    sr: ScenarioResult,
    outcomes: Sequence[RunOutcome],
    keys: Sequence[str],
) -> None:
    """Recording properties: evsim, the scenario, the base vehicle's parameters, each run."""
    import rerun as rr

    sc, v = sr.scenario, sr.vehicle
    rec.send_property("evsim", rr.AnyValues(version=__version__, command=sr.command or ""))
    rec.send_property(
        "scenario",
        rr.AnyValues(
            **_any_values(
                {
                    "name": sc.name,
                    "title": sc.title,
                    "description": sc.description,
                    "reference": sc.reference,
                    "file": sc.file,
                    "sha256": sc.sha256,
                    "vehicle_preset": sc.vehicle_preset,
                    "tolerance_mps": sc.tolerance_mps,
                    "runs": len(sr.runs),
                    "variation_runs": len(sr.variation_runs),
                }
            )
        ),
    )
    rec.send_property(
        "vehicle",
        rr.AnyValues(
            **_any_values(
                {
                    "name": v.name,
                    "file": v.file,
                    "tyre_diameter_m": v.tyres.diameter_m,
                    **v.parameters,
                }
            )
        ),
    )
    for o, key in zip(outcomes, keys, strict=True):
        sp, r = o.spec, o.result
        info: dict[str, Any] = {
            "id": o.id,
            "entity_path": run_path(key),
            "name": sp.name,
            "input": sp.input.describe(),
            "cycle": o.cycle.name,
            "trace_miss_policy": sp.trace_miss,
            "slope_pct": sp.slope_pct,
            "payload_kg": sp.payload_kg,
            "variant_of": o.variant_of,
            "label": o.label or None,
            "steps": r.n_steps,
            "duration_s": r.duration_s,
            "distance_m": r.distance_m,
            "final_soc": r.final_soc,
            "stop_reason": r.stop_reason,
            "energy_terminal_j": r.terminal_energy_j,
            "energy_cell_j": r.cell_energy_j,
            **{
                f"range_{label}_m": None if km is None else km * 1000.0
                for label, km in r.range_km.items()
            },
            **sp.overrides,
        }
        rec.send_property(f"run {key}", rr.AnyValues(**_any_values(info)))


def _any_values(d: Mapping[str, Any]) -> dict[str, Any]:
    """What AnyValues takes: None dropped, numbers and strings kept, anything else as text."""
    out: dict[str, Any] = {}
    for k, val in d.items():
        if isinstance(val, np.generic):
            val = val.item()
        if val is not None:
            out[k] = val if isinstance(val, bool | int | float | str) else str(val)
    return out


def _send_run(rec: rr.RecordingStream, o: RunOutcome, key: str) -> None:
    import rerun as rr

    base = run_path(key)
    s = o.result.series
    if s and len(s["time_s"]) > 0:
        t_end = time_ns(s["time_s"])
        d_end = distance_mm(s["distance_m"])
        # a step starts where the previous one ended; the first one dt before its end
        t_start = np.concatenate([time_ns([s["time_s"][0] - s["dt_s"][0]]), t_end[:-1]])
        d_start = np.concatenate([np.zeros(1, np.int64), d_end[:-1]])
        end = [
            rr.TimeColumn(TIME_TIMELINE, duration=t_end.view("timedelta64[ns]")),
            rr.TimeColumn(DISTANCE_TIMELINE, sequence=d_end),
        ]
        lay = signal_layout(s)
        for sig in lay.signals:
            path = f"{base}/{sig.entity}"
            rec.log(path, _series_style(sig), static=True)
            if len(sig.columns) == 1:
                values = display_values(sig.columns[0], s[sig.columns[0]])
            else:
                values = np.empty((len(t_end), len(sig.columns)), dtype=np.float64)
                for i, c in enumerate(sig.columns):
                    values[:, i] = display_values(c, s[c])
            keep = kept_rows(values)
            rows = end
            if keep is not None:
                values = values[keep]
                rows = [
                    rr.TimeColumn(TIME_TIMELINE, duration=t_end[keep].view("timedelta64[ns]")),
                    rr.TimeColumn(DISTANCE_TIMELINE, sequence=d_end[keep]),
                ]
            rec.send_columns(path, indexes=rows, columns=rr.Scalars.columns(scalars=values))
        for lane in lay.lanes:
            _send_lane(rec, f"{base}/{lane.entity}", lane.column, s[lane.column], t_start, d_start)
        if "motor_speed_rpm" in s and "motor_torque_nm" in s:
            _send_motor_map(rec, o, f"{base}/motor/map", s, end)
    _send_events(rec, o, base)
    _send_measured(rec, o, key)


def kept_rows(values: NDArray[np.float64]) -> NDArray[np.bool_] | None:
    """The steps an entity's series logs: all but those whose values repeat on both sides.

    A step whose values (every column of the entity, bit for bit) equal both
    the previous and the next step's lies on the line between them however it
    is drawn (linear, or as steps either way), and the viewer's latest-at
    value at its time is the previous step's, which is the same. Leaving it out
    loses nothing, and a run's constant signals (mass, slope, a constant
    pack temperature), standstills and cruises shrink to their ends: the
    paper's recording holds 44 % of the values it would otherwise. The first
    and last steps are always logged. Bits, not ``==``: -0.0 stays -0.0, a NaN
    repeats only as itself. None: every step is kept.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    n = len(v)
    if n < 3:
        return None
    bits = v.view(np.uint64).reshape(n, -1)
    same = np.all(bits[1:] == bits[:-1], axis=1)  # same[i]: step i + 1 repeats step i
    keep = np.ones(n, dtype=bool)
    keep[1:-1] = ~(same[:-1] & same[1:])
    return None if keep.all() else keep


def _color(column: str, i: int) -> tuple[int, int, int]:
    return _COLORS.get(column, PALETTE[i % len(PALETTE)])


@functools.lru_cache(maxsize=256)
def _series_style(sig: Signal) -> rr.SeriesLines:
    """Names (with units), colours and interpolation of an entity's series (the same in every run)."""
    import rerun as rr

    return rr.SeriesLines(
        names=[series_label(c) for c in sig.columns],
        colors=[_color(c, i) for i, c in enumerate(sig.columns)],
        widths=[1.5] * len(sig.columns),
        interpolation_mode="Linear" if sig.state else "StepBefore",
        # zoomed out, a pixel column shows the range of its steps: every peak stays
        # visible, and the steps kept_rows leaves out cannot shift it (an average would)
        aggregation_policy="MinMax",
    )


def _send_lane(
    rec: rr.RecordingStream,
    path: str,
    column: str,
    values: NDArray[Any],
    t_start: NDArray[np.int64],
    d_start: NDArray[np.int64],
) -> None:
    """A state lane: the state of each step, logged where it changes, at that step's start."""
    import rerun as rr

    raw = np.asarray(values)
    change = np.ones(len(raw), dtype=bool)
    change[1:] = raw[1:] != raw[:-1]
    states, possible = lane_states(column, raw[change])  # names for the changes only
    if column == "mode":
        config = rr.StateConfiguration(
            values=possible,
            colors=np.array([MODE_COLORS.get(m, 0x9E9E9EFF) for m in possible], dtype=np.uint32),
        )
    else:  # a flag: only its "true" stretches are drawn
        config = rr.StateConfiguration(
            values=possible,
            # both states named: an empty label is an empty legend entry
            labels=[f"no {column.replace('_', ' ')}", column.replace("_", " ")],
            colors=np.array([0x00000000, FLAG_COLOR], dtype=np.uint32),
            visible=[False, True],
        )
    rec.log(path, config, static=True)
    rec.send_columns(
        path,
        indexes=[
            rr.TimeColumn(TIME_TIMELINE, duration=t_start[change].view("timedelta64[ns]")),
            rr.TimeColumn(DISTANCE_TIMELINE, sequence=d_start[change]),
        ],
        columns=rr.StateChange.columns(state=states),
    )


def _send_events(rec: rr.RecordingStream, o: RunOutcome, base: str) -> None:
    """The run's events (SOC thresholds, limits, mode changes, scheduled events, trace miss)."""
    import rerun as rr

    ev = o.result.events
    if not ev:
        return
    rec.send_columns(
        f"{base}/events",
        indexes=[
            rr.TimeColumn(
                TIME_TIMELINE, duration=time_ns([e.time_s for e in ev]).view("timedelta64[ns]")
            ),
            rr.TimeColumn(DISTANCE_TIMELINE, sequence=distance_mm([e.distance_m for e in ev])),
        ],
        columns=rr.TextLog.columns(
            text=[event_text(e.kind, e.message, e.soc, e.distance_m) for e in ev],
            level=[e.level for e in ev],
        ),
    )


# --------------------------------------------------------------------------- motor map

#: Size of the map's plot area in view units (width, height).
_MAP_VIEW = (160.0, 100.0)


def _map_table(
    motor: Motor,
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64] | None
]:
    """(speeds [rpm], torques [N m], motoring table, recuperation table) on uniform grids.

    A non-uniform map is sampled on a uniform grid with the map's own
    interpolation; a loss model is tabulated as the engine tabulates it; a
    constant efficiency has no image (the envelope and the point remain).
    """
    m = motor.efficiency_map
    if m is None and motor.loss_model is not None:
        m = motor.loss_model.to_map(motor.speed_max_rpm, motor.torque_max_nm)
    if m is None:
        return (
            np.array([0.0, motor.speed_max_rpm]),
            np.array([0.0, motor.torque_max_nm]),
            None,
            None,
        )
    n = np.asarray(m.speed_rpm, dtype=np.float64)
    t = np.asarray(m.torque_nm, dtype=np.float64)
    regen = None if m.regen_efficiency is None else np.asarray(m.regen_efficiency, np.float64)
    if _uniform(n) and _uniform(t):
        return n, t, np.asarray(m.efficiency, dtype=np.float64), regen
    nu = np.linspace(n[0], n[-1], max(len(n), 101))
    tu = np.linspace(t[0], t[-1], max(len(t), 81))
    gn, gt = np.meshgrid(nu, tu, indexing="ij")
    regen_u = m.lookup(gn, gt, regen=True)[0] if regen is not None else None
    return nu, tu, m.lookup(gn, gt)[0], regen_u


def _uniform(x: NDArray[np.float64]) -> bool:
    d = np.diff(x)
    return len(x) >= 2 and bool(np.all(d > 0)) and bool(np.allclose(d, d[0], rtol=1e-9, atol=0.0))


def _send_motor_map(
    rec: rr.RecordingStream,
    o: RunOutcome,
    path: str,
    s: Mapping[str, NDArray[Any]],
    end: list[rr.TimeColumn],
) -> None:
    """The efficiency map (motoring above zero torque, recuperation below), the torque
    envelope, a colour scale and the operating point of every step.

    The ``map`` entity scales (rpm, N m) to view units, torque upwards, so the
    envelope, the labels and the operating point are logged in the motor's own
    units: the point's position is the step's (``motor_speed_rpm``,
    ``motor_torque_nm``).
    """
    import rerun as rr

    motor = o.vehicle.motor
    n, t, motoring, regen = _map_table(motor)
    n_top = float(max(n[-1], motor.speed_max_rpm))
    t_top = float(max(t[-1], motor.torque_max_nm))
    rec.log(
        path,
        rr.Transform3D(scale=[_MAP_VIEW[0] / n_top, -_MAP_VIEW[1] / (2.0 * t_top), 1.0]),
        static=True,
    )
    labels: list[tuple[float, float, str]] = []
    if motoring is not None:
        # rows from +T_max down to -T_max: the map is read at |T| in recuperation
        lower = motoring if regen is None else regen
        img = np.concatenate([motoring.T[::-1], lower.T[1:] if t[0] == 0.0 else lower.T], axis=0)
        dn, dt = float(n[1] - n[0]), float(t[1] - t[0])
        valid = img[np.isfinite(img) & (img > 0)]
        lo, hi = (float(np.quantile(valid, 0.02)), float(valid.max())) if valid.size else (0.0, 1.0)
        rec.log(
            f"{path}/efficiency",
            rr.Transform3D(translation=[n[0] - dn / 2, t[-1] + dt / 2, 0.0], scale=[dn, -dt, 1.0]),
            _depth_image(img, lo, hi),
            static=True,
        )
        # colour scale: a strip right of the map, efficiency from hi (top) to lo (bottom)
        bar = np.linspace(hi, lo, 64, dtype=np.float32)[:, None]
        x0, width = 1.03 * n_top, 0.025 * n_top
        rec.log(
            f"{path}/efficiency_scale",
            rr.Transform3D(translation=[x0, t_top, 0.0], scale=[width, -2.0 * t_top / 64, 1.0]),
            _depth_image(bar, lo, hi),
            static=True,
        )
        labels += [
            (x0 + 1.4 * width, t_top * 0.97, f"η {hi:.2f}"),
            (x0 + 1.4 * width, -t_top * 0.97, f"η {lo:.2f}"),
        ]
    # the torque envelope: a property of the motor, evaluated (not simulated), both quadrants
    n_env = np.linspace(0.0, motor.speed_max_rpm, 241)
    t_env = np.asarray(motor.max_torque_nm(n_env), dtype=np.float64)
    upper = np.column_stack([np.append(n_env, motor.speed_max_rpm), np.append(t_env, 0.0)])
    rec.log(
        f"{path}/envelope",
        rr.LineStrips2D(
            [upper, upper * np.array([1.0, -1.0])],
            radii=-1.25,
            colors=[(255, 255, 255)],
            draw_order=5.0,
        ),
        static=True,
    )
    ticks = _nice_ticks(n_top)
    labels += [(x, -1.09 * t_top, f"{x:.0f}") for x in ticks]
    labels += [(0.5 * n_top, -1.25 * t_top, "motor speed [rpm]")]
    # (a label is drawn just below its point: lift the torque ticks to their grid line)
    labels += [
        (-0.05 * n_top, y + 0.05 * t_top, f"{y:+.0f}" if y else "0")
        for y in _nice_ticks(t_top, both=True)
    ]
    labels += [(0.0, 1.2 * t_top, "torque [N·m]")]
    n_mid = 0.55 * motor.speed_max_rpm
    labels += [
        (0.7 * n_top, 0.85 * t_top, "motoring"),
        (0.7 * n_top, -0.85 * t_top, "recuperation"),
        (n_mid, float(motor.max_torque_nm(n_mid)) + 0.06 * t_top, "torque envelope"),
    ]
    rec.log(
        f"{path}/labels",
        rr.Points2D(
            [(x, y) for x, y, _ in labels],
            radii=0.0,
            labels=[lab for *_, lab in labels],
            show_labels=True,
            colors=[(235, 235, 235)],
        ),
        static=True,
    )
    xy = np.column_stack([s["motor_speed_rpm"], s["motor_torque_nm"]]).astype(np.float32)
    rec.log(
        f"{path}/operating_point",
        rr.Points2D.from_fields(radii=-4.0, colors=[(255, 40, 40)], draw_order=10.0),
        static=True,
    )
    rec.send_columns(
        f"{path}/operating_point",
        indexes=end,
        columns=rr.Points2D.columns(positions=xy).partition(np.ones(len(xy), dtype=np.int32)),
    )


def _depth_image(values: NDArray[Any], lo: float, hi: float) -> rr.DepthImage:
    """Efficiency as a colour image (viridis from ``lo`` to ``hi``; hovering shows the value)."""
    import rerun as rr

    return rr.DepthImage(
        np.asarray(values, dtype=np.float32),
        meter=1.0,
        colormap="viridis",
        depth_range=(lo, hi),
        magnification_filter="Linear",
        draw_order=-10.0,
    )


def _nice_ticks(top: float, *, both: bool = False) -> list[float]:
    """Round tick values from 0 to ``top`` (and down to ``-top`` with ``both``)."""
    step = 10 ** math.floor(math.log10(top / 2)) if top > 0 else 1.0
    for m in (1, 2, 2.5, 5, 10):
        if top / (m * step) <= 5:
            step *= m
            break
    up = [k * step for k in range(int(top / step + 1e-9) + 1)]
    return sorted({*up, *(-x for x in up)}, reverse=True) if both else up


# --------------------------------------------------------------------------- blueprint

#: The paper's figures (Bhatt 2016): a title and its panels, each a title and its columns.
PAPER_FIGURES: tuple[tuple[str, tuple[tuple[str, tuple[str, ...]], ...]], ...] = (
    (
        "Speed & shaft force",
        (
            ("Speed [km/h]", ("speed_target_mps", "speed_mps")),
            ("Shaft force [kN]", ("force_shaft_n",)),
        ),
    ),
    (
        "Shaft & motor power",
        (
            (
                "Shaft & motor power [kW]",
                ("shaft_power_w", "motor_mech_power_w", "motor_elec_power_w"),
            ),
        ),
    ),
    (
        "Battery power & SOC",
        (("Battery power [kW]", ("battery_power_w",)), ("SOC [%]", ("soc",))),
    ),
)


@dataclass(frozen=True)
class _Pick:
    """One series in a view: a run's column, optionally renamed and recoloured."""

    key: str
    column: str
    name: str | None = None
    color: tuple[int, int, int] | None = None


def _whole() -> rrb.TimeAxis:
    """The x range of every timeline's whole extent (infinite bounds resolve per timeline)."""
    import rerun as rr
    import rerun.blueprint as rrb

    inf = rrb.TimeRangeBoundary.infinite()
    return rrb.TimeAxis(view_range=rr.TimeRange(start=inf, end=inf))


def _until(seconds: float) -> rrb.TimeAxis:
    """The x range from the start to ``seconds`` of simulation time."""
    import rerun as rr
    import rerun.blueprint as rrb

    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.absolute(seconds=seconds),
        )
    )


def _series_view(
    title: str,
    picks: Sequence[_Pick],
    layouts: Mapping[str, Layout],
    axis: rrb.TimeAxis | None = None,
    *,
    extra: Sequence[str] = (),
) -> rrb.TimeSeriesView:
    """A plot of some series of some runs; the other series of their entities are hidden
    (and unnamed, so that the legend lists only what is drawn). ``extra``: whole entities
    drawn as well (a logged trip's measured signals)."""
    import rerun as rr
    import rerun.blueprint as rrb

    by_entity: dict[str, tuple[Signal, dict[str, _Pick]]] = {}
    for p in picks:
        lay = layouts.get(p.key)
        if lay is None or not any(p.column in sg.columns for sg in lay.signals):
            continue
        sig, _ = lay.locate(p.column)
        by_entity.setdefault(f"{run_path(p.key)}/{sig.entity}", (sig, {}))[1][p.column] = p
    overrides: dict[Any, Any] = {}
    for path, (sig, chosen) in by_entity.items():
        fields: dict[str, Any] = {}
        if len(chosen) < len(sig.columns) or any(p.name for p in chosen.values()):
            fields["visible_series"] = [c in chosen for c in sig.columns]
            # a hidden series keeps its name: an empty name is an empty legend entry
            fields["names"] = [
                (chosen[c].name or series_label(c)) if c in chosen else series_label(c)
                for c in sig.columns
            ]
        if any(p.color for p in chosen.values()):
            fields["colors"] = [
                (chosen[c].color if c in chosen and chosen[c].color else _color(c, i))
                for i, c in enumerate(sig.columns)
            ]
        if fields:
            overrides[path] = rr.SeriesLines.from_fields(**fields)
    drawn = sum(len(chosen) for _, chosen in by_entity.values()) + len(extra)
    return rrb.TimeSeriesView(
        name=title,
        origin="/",
        contents=[*by_entity, *extra],
        overrides=overrides or None,
        axis_x=axis,
        # one series: the title names it, and a legend would list the entity's hidden
        # series over the data (the viewer lists every series of an entity)
        plot_legend=rrb.PlotLegend(visible=False) if drawn == 1 else None,
    )


def blueprint(sr: ScenarioResult) -> rrb.Blueprint:
    """The layout stored in the recording.

    A tab per run (the paper's figures, the motor map, the mode lane and the
    events; for the scenario's own runs also every signal), a tab comparing the
    runs, and a tab for Table III (SOC before and after each change; then each
    variation run). Only the first :data:`~evsim.runs.cost.MAX_RUN_TABS` runs and
    variation runs get a tab of their own; a last tab names the others (their
    entities are all in the recording, and the compare and Table III plots show
    them all).
    """
    import rerun.blueprint as rrb

    outcomes = [*sr.runs, *sr.variation_runs]
    keys = run_keys(outcomes)
    layouts = {
        k: signal_layout(o.result.series)
        for o, k in zip(outcomes, keys, strict=True)
        if o.result.series and len(o.result.series.get("time_s", ())) > 0
    }
    n = len(sr.runs)
    shown = min(n, MAX_RUN_TABS)
    tabs: list[rrb.Container | rrb.View] = [
        _run_tab(o, k, layouts) for o, k in zip(sr.runs[:shown], keys[:shown], strict=True)
    ]
    if n > 1:
        tabs.append(_compare_tab(sr.runs, keys[:n], layouts))
    if sr.variation_runs:
        tabs.append(_variations_tab(sr, keys, layouts))
    if hidden := untabbed(sr):
        tabs.append(
            rrb.TextDocumentView(name=f"{len(hidden)} runs without a tab", origin=UNTABBED_ENTITY)
        )
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.TimePanel(timeline=TIME_TIMELINE, play_state="paused", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_layout=False,
        auto_views=False,
    )


#: Entity of the text naming the runs that have no tab of their own.
UNTABBED_ENTITY = "/runs_without_a_tab"


def untabbed(sr: ScenarioResult) -> list[tuple[str, str]]:
    """(key, name) of the runs and variation runs beyond :data:`MAX_RUN_TABS` of each."""
    keys = run_keys([*sr.runs, *sr.variation_runs])
    n = len(sr.runs)
    pairs = [
        *zip(sr.runs[MAX_RUN_TABS:], keys[MAX_RUN_TABS:n], strict=True),
        *zip(sr.variation_runs[MAX_RUN_TABS:], keys[n + MAX_RUN_TABS :], strict=True),
    ]
    return [
        (k, o.spec.name or o.id if o.variant_of is None else f"{o.variant_of}: {o.label or k}")
        for o, k in pairs
    ]


def _untabbed_text(sr: ScenarioResult) -> str:
    """Markdown: why these runs have no tab, where their signals are, and the list."""
    rows = untabbed(sr)
    lines = [
        f"# {len(rows)} runs without a tab of their own",
        "",
        f"The layout gives the first {MAX_RUN_TABS} runs and the first {MAX_RUN_TABS} "
        "variation runs a tab each: hundreds of tabs make the file large and slow to open "
        "and read as nothing. Every run below is in the recording all the same: 'compare "
        "runs' and 'Table III' plot it beside the others, and its signals are under its "
        f"entity `/{RUNS_ROOT}/<run>` in the streams panel (drag one into a view).",
        "",
        "| run | entity |",
        "|---|---|",
    ]
    lines += [f"| {name} | `{run_path(k)}` |" for k, name in rows]
    return "\n".join(lines)


def _first_lap_s(o: RunOutcome) -> float:
    """Simulation time the run's figures open on: one lap of a cycle, or the whole run."""
    lap = o.cycle.duration_s if o.spec.input.kind == "cycle" else math.inf
    return float(min(lap, o.result.duration_s)) or 1.0


def _run_tab(
    o: RunOutcome, key: str, layouts: Mapping[str, Layout], *, all_signals: bool = True
) -> rrb.Container | rrb.View:
    """A run by itself: the paper's figures (first lap), the SOC (whole run), the motor map,
    the mode lane and the events.

    With ``all_signals`` a second tab plots every signal, one plot per
    component and unit. Variation runs go without it: each differs from its
    base run in one parameter and is there to be compared (the Table III
    tab); its signals stay a click away in the streams panel, and a smaller
    blueprint keeps the file fast to write.
    """
    import rerun.blueprint as rrb

    base = run_path(key)
    lay = layouts.get(key)
    if lay is None:  # no time series kept: the events only
        return rrb.TextLogView(name=key, origin=f"{base}/events")
    lap, whole = _until(_first_lap_s(o)), _until(max(o.result.duration_s, 1.0))
    s = o.result.series or {}
    active_lanes = {
        lane.entity
        for lane in lay.lanes
        if lane.column == "mode" or bool(np.any(s.get(lane.column, False)))
    }
    figures: list[rrb.Container | rrb.View] = []
    for fig_title, panels in PAPER_FIGURES:
        views = [
            _series_view(
                title,
                _picks_beside_measured(o, key, cols),
                layouts,
                whole if cols == ("soc",) else lap,
                extra=_measured_paths(o, key, cols),
            )
            for title, cols in panels
        ]
        figures.append(views[0] if len(views) == 1 else rrb.Vertical(*views, name=fig_title))
    side = rrb.Vertical(
        rrb.Spatial2DView(
            name="Motor map: efficiency, torque envelope, operating point (last 20 s)",
            origin=f"{base}/motor",
            contents=[f"{base}/motor/map/**"],
            time_ranges=[
                rrb.VisibleTimeRange(
                    TIME_TIMELINE,
                    start=rrb.TimeRangeBoundary.cursor_relative(seconds=-20.0),
                    end=rrb.TimeRangeBoundary.cursor_relative(),
                )
            ],
        ),
        rrb.StateTimelineView(
            name="Drive mode & limits reached",
            origin="/",
            contents=[f"{base}/{lane.entity}" for lane in lay.lanes if lane.entity in active_lanes],
            time_view=lap,
        ),
        _events_view("Events (INFO and above)", f"{base}/events"),
        row_shares=[5, 3, 3],
    )
    overview = rrb.Horizontal(
        rrb.Vertical(*figures, row_shares=[2, 1, 2]),
        side,
        column_shares=[3, 2],
        # a tab of its own (named by the run), or the first of the run's two tabs
        name=(o.spec.name or key) if all_signals else key,
    )
    if not all_signals:
        return overview
    signals = rrb.Grid(*_signal_views(key, lay, layouts), name="all signals")
    return rrb.Tabs(overview, *_measured_tab(o, key, layouts), signals, name=key, active_tab=0)


def _events_view(name: str, origin: str) -> rrb.TextLogView:
    import rerun.blueprint as rrb
    import rerun.blueprint.encodings as rrbe

    return rrb.TextLogView(
        name=name,
        origin=origin,
        columns=rrb.TextLogColumns(
            # the distance is in each entry's text, in km (the timeline is integer mm)
            timeline_columns=[
                rrbe.TimelineColumn(TIME_TIMELINE),
                rrbe.TimelineColumn(DISTANCE_TIMELINE, visible=False),
            ],
            text_log_columns=[
                rrbe.TextLogColumn("LogLevel"),
                rrbe.TextLogColumn("Body"),
                rrbe.TextLogColumn("EntityPath", visible=False),
            ],
        ),
        # mode changes (DEBUG) are the mode lane already
        rows=rrb.TextLogRows(filter_by_log_level=["INFO", "WARN", "ERROR", "CRITICAL"]),
    )


def _signal_views(key: str, lay: Layout, layouts: Mapping[str, Layout]) -> list[rrb.View]:
    """Every signal of a run: one plot per component and unit, then all state lanes."""
    import rerun.blueprint as rrb

    panels: dict[tuple[int, str], list[_Pick]] = {}
    for sig in lay.signals:
        comp = sig.entity.split("/")[0]
        for c in sig.columns:
            title = f"{comp} [{display_unit(c)[0] or '-'}]"
            order = COMPONENTS.index(comp) if comp in COMPONENTS else len(COMPONENTS)
            panels.setdefault((order, title), []).append(_Pick(key, c))
    views: list[rrb.View] = [
        _series_view(title, picks, layouts, _whole())
        for (_, title), picks in sorted(panels.items())
    ]
    views.append(
        rrb.StateTimelineView(
            name="drive mode & limit flags",
            origin=f"{run_path(key)}/{STATE_ENTITY}",
            time_view=_whole(),
        )
    )
    return views


def _compare_tab(
    runs: Sequence[RunOutcome], keys: Sequence[str], layouts: Mapping[str, Layout]
) -> rrb.Container:
    """Every run in one plot per quantity, over the whole extent of either timeline
    (on ``distance_mm`` the SOC plot reads as the range)."""
    import rerun.blueprint as rrb

    def picks(column: str) -> list[_Pick]:
        return [
            _Pick(k, column, o.spec.name or k, PALETTE[i % len(PALETTE)])
            for i, (o, k) in enumerate(zip(runs, keys, strict=True))
        ]

    return rrb.Grid(
        _series_view("SOC [%]", picks("soc"), layouts, _whole()),
        _series_view("Distance [km]", picks("distance_m"), layouts, _whole()),
        _series_view("Cell energy drawn [kWh]", picks("energy_cell_j"), layouts, _whole()),
        _series_view("Energy recovered [kWh]", picks("energy_recovered_j"), layouts, _whole()),
        name="compare runs",
    )


def _variations_tab(
    sr: ScenarioResult, keys: Sequence[str], layouts: Mapping[str, Layout]
) -> rrb.Container:
    """Table III: the SOC before and after each change in one plot; then each variation run."""
    import rerun.blueprint as rrb

    key_of = {id(o): k for o, k in zip([*sr.runs, *sr.variation_runs], keys, strict=True)}
    panels: list[rrb.View] = []
    for row in sr.variations:
        after = next((o for o in sr.variation_runs if o.id == row["variant_run"]), None)
        before_label = f"{row['parameter']} = {row['from']:g}"
        before = next(
            (
                o
                for o in sr.variation_runs
                if o.variant_of == row["run"] and o.label == before_label and o is not after
            ),
            None,
        ) or next((o for o in sr.runs if o.id == row["run"]), None)
        if after is None or before is None:
            continue
        what = row.get("label") or row["parameter"]
        panels.append(
            _series_view(
                f"SOC [%], {row['run']}: {what} {row['from']:g} → {row['to']:g}",
                [
                    _Pick(key_of[id(before)], "soc", f"{what} = {row['from']:g}", PALETTE[0]),
                    _Pick(key_of[id(after)], "soc", f"{what} = {row['to']:g}", PALETTE[1]),
                ],
                layouts,
                _whole(),
            )
        )
    contents: list[rrb.Container | rrb.View] = []
    if panels:
        contents.append(rrb.Grid(*panels, name="SOC before/after"))
    shown = min(len(sr.variation_runs), MAX_RUN_TABS)
    contents.extend(
        _run_tab(o, k, layouts, all_signals=False)
        for o, k in zip(
            sr.variation_runs[:shown],
            keys[len(sr.runs) : len(sr.runs) + shown],
            strict=True,
        )
    )
    return rrb.Tabs(*contents, name="Table III", active_tab=0)


# --------------------------------------------------------------------------- measured (logged trips)

#: Parent entity (below the run) of a logged trip's measured signals.
MEASURED_ENTITY = "measured"
#: The colours of the two sides wherever a plot shows simulated beside measured.
SIMULATED_COLOR = (31, 119, 180)
MEASURED_COLOR = (255, 127, 14)


@dataclass(frozen=True)
class MeasuredTrace:
    """A measured signal of a logged trip as the recording sends it.

    Attributes
    ----------
    column : the simulated column it is drawn beside (``battery_power_w``).
    time_s : the log's sample times where the signal has a value [s].
    values : the logged values there, in the simulated column's unit.
    distance_m : the log's distance at those times [m] (trapezoid of its speed).
    interpolation : how the viewer joins the samples (``Linear``, or
        ``StepAfter`` for a mean held over the second after its sample).
    """

    column: str
    time_s: NDArray[np.float64]
    values: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    interpolation: str


#: Measured entity (below ``measured/``) -> the simulated column it stands beside.
MEASURED_COUNTERPART: dict[str, str] = {
    "vehicle/speed_mps": "speed_mps",
    "battery/power_w": "battery_power_w",
    "battery/current_a": "battery_current_a",
    "battery/voltage_v": "battery_voltage_v",
    "battery/soc": "soc",
    "hvac/power_w": "hvac_w",
}


def measured_traces(log: MeasuredLog) -> dict[str, MeasuredTrace]:
    """The measured signals of a log, by entity below ``measured/``, as logged (no physics).

    * ``vehicle/speed_mps``: the logged speed [m/s];
    * ``battery/power_w``: ``battery_power_mean_w`` (the mean of U I over the
      second after each sample, drawn held over it), else U I of each sample [W];
    * ``battery/current_a``, ``battery/voltage_v``: as logged [A], [V];
    * ``battery/soc``: ``soc_pct / 100`` [-];
    * ``hvac/power_w``: ``heating_power_w + aircon_power_w`` (the columns the
      log has) [W].

    Empty cells are left out (never bridged), so every value sent is a
    logged sample. A signal the log lacks, or whose cells are all empty, is
    absent.
    """
    t = log.time_s
    v = log.speed_mps
    dist = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    cols = log.columns
    nan = np.full(t.shape, math.nan)
    out: dict[str, MeasuredTrace] = {}

    def put(entity: str, values: NDArray[np.float64], interpolation: str = "Linear") -> None:
        ok = np.isfinite(values)
        if ok.any():
            col = MEASURED_COUNTERPART[entity]
            out[entity] = MeasuredTrace(col, t[ok], values[ok], dist[ok], interpolation)

    put("vehicle/speed_mps", v)
    mean_p = cols.get("battery_power_mean_w")
    if mean_p is not None and np.isfinite(mean_p).any():
        put("battery/power_w", mean_p, "StepAfter")
    elif "battery_voltage_v" in cols and "battery_current_a" in cols:
        put("battery/power_w", cols["battery_voltage_v"] * cols["battery_current_a"])
    put("battery/current_a", cols.get("battery_current_a", nan))
    put("battery/voltage_v", cols.get("battery_voltage_v", nan))
    put("battery/soc", cols.get("soc_pct", nan) / 100.0)
    hvac = [cols[c] for c in ("heating_power_w", "aircon_power_w") if c in cols]
    if hvac:
        put("hvac/power_w", np.sum(hvac, axis=0))
    return out


def _send_measured(rec: rr.RecordingStream, o: RunOutcome, key: str) -> None:
    """A logged trip's measured signals: ``/runs/<key>/measured/...``, one series each,
    on both timelines (the log's times; its own distance), named ``measured``."""
    import rerun as rr

    if o.cycle.measured is None:
        return
    base = f"{run_path(key)}/{MEASURED_ENTITY}"
    for entity, tr in measured_traces(o.cycle.measured).items():
        path = f"{base}/{entity}"
        rec.log(
            path,
            rr.SeriesLines(
                names="measured",
                colors=[MEASURED_COLOR],
                widths=1.5,
                interpolation_mode=tr.interpolation,
            ),
            static=True,
        )
        rec.send_columns(
            path,
            indexes=[
                rr.TimeColumn(TIME_TIMELINE, duration=time_ns(tr.time_s).view("timedelta64[ns]")),
                rr.TimeColumn(DISTANCE_TIMELINE, sequence=distance_mm(tr.distance_m)),
            ],
            # in the display unit of its simulated counterpart, so both share a plot
            columns=rr.Scalars.columns(scalars=display_values(tr.column, tr.values)),
        )


def _measured_paths(o: RunOutcome, key: str, columns: Sequence[str]) -> list[str]:
    """Entity paths of the measured counterparts of ``columns`` that the run's log has."""
    if o.cycle.measured is None:
        return []
    have = measured_traces(o.cycle.measured)
    base = f"{run_path(key)}/{MEASURED_ENTITY}"
    return [f"{base}/{e}" for e, c in MEASURED_COUNTERPART.items() if c in columns and e in have]


def _picks_beside_measured(o: RunOutcome, key: str, columns: Sequence[str]) -> list[_Pick]:
    """A view's simulated series; those with a measured counterpart named ``simulated``
    and coloured apart from it (a run without a log keeps its own names and colours)."""
    if o.cycle.measured is None:
        return [_Pick(key, c) for c in columns]
    paired = set(MEASURED_COUNTERPART.values())
    return [
        _Pick(key, c, "simulated", SIMULATED_COLOR) if c in paired else _Pick(key, c)
        for c in columns
    ]


#: The panels of a logged trip's "measured vs simulated" tab: title and simulated columns.
MEASURED_PANELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Speed [km/h]", ("speed_mps",)),
    ("Battery power [kW]", ("battery_power_w",)),
    ("Battery current [A]", ("battery_current_a",)),
    ("Battery voltage [V]", ("battery_voltage_v",)),
    ("SOC [%]", ("soc",)),
    ("HVAC power [kW]", ("hvac_w",)),
)


def _measured_tab(o: RunOutcome, key: str, layouts: Mapping[str, Layout]) -> list[rrb.Container]:
    """A logged trip's tab ``measured vs simulated``: each measured signal in one plot
    with its simulated counterpart, over the whole trip (none for other runs)."""
    import rerun.blueprint as rrb

    if o.cycle.measured is None:
        return []
    whole = _until(max(o.result.duration_s, o.cycle.measured.duration_s, 1.0))
    views = [
        _series_view(
            title,
            _picks_beside_measured(o, key, cols),
            layouts,
            whole,
            extra=_measured_paths(o, key, cols),
        )
        for title, cols in MEASURED_PANELS
        if _measured_paths(o, key, cols)
    ]
    return [rrb.Grid(*views, name="measured vs simulated")] if views else []
