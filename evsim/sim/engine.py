"""The simulator: the only time loop in evsim.

Discretisation
--------------
The input is a speed trace sampled at times ``t_0 < t_1 < ...``, linear in
between (how drive cycles are defined). Each step ``k`` spans
``[t_{k-1}, t_k]`` with constant acceleration ``a = (v_k - v_{k-1})/dt``; its
forces and powers are evaluated at the mean speed ``(v_{k-1} + v_k)/2``, which
makes distance (``v_mean dt``) and kinetic energy (``m a v_mean dt =
m (v_k^2 - v_{k-1}^2)/2``) exact, and holds every power constant inside the
step. So the battery current is constant inside a step, charge is linear in
time, and a SOC threshold is located inside its step exactly.

Each row of a result's time series is one step: flows (forces, powers,
currents, efficiency) are the step's values, states (speed, distance, SOC,
cumulative energies) are at the step's end time ``time_s``.

Energy balance, per step and so for every run (``E = P dt``)::

    E_cell = E_aero + E_rolling + E_bearing + E_grade + E_kinetic
           + E_brake + E_gearbox + E_motor + E_battery + E_aux + E_unmet

(``E_unmet`` is demand the pack could not deliver past its power limit,
negative, and its pay-back by later recuperation, positive: energy the pack
never delivered is never recovered, see :func:`evsim.sim.kernel.kernel`; zero
unless a step meets the limit.) Tests hold it to 1e-9.

Structure
---------
The backward model of a step is :func:`evsim.sim.kernel.kernel`, composed of
the equations of :mod:`evsim.physics` and compiled; :func:`run_steps` runs it
on 1-D steps. :func:`simulate` walks the input block by block: it applies
scheduled events at their exact time or distance (splitting the step there),
evaluates each block with the kernel, fixes the steps a ``follow`` policy
cannot follow with a short sequential loop, and locates state events (SOC
thresholds, mode changes, envelope and limits, top speed) inside their steps.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from evsim.errors import InputError, no_kernel_cache_error
from evsim.model.components import Vehicle

Array = NDArray[np.float64]

MODE_NAMES = ("standstill", "motoring", "recuperation", "braking", "limited")
STANDSTILL, MOTORING, RECUPERATION, BRAKING, LIMITED = range(5)
#: Loss/energy kinds of the balance, in display order.
ENERGY_KINDS = (
    "aero",
    "rolling",
    "bearing",
    "grade",
    "kinetic",
    "brake",
    "gearbox",
    "motor",
    "battery",
    "aux",
    "unmet",
)

TraceMiss = Literal["ignore", "follow"]


# --------------------------------------------------------------------------- kernel


#: The scenario paths of :class:`StepParams`' per-step loads (they go to the kernel, not
#: into the vehicle): what events set, and what a study varies besides the vehicle.
LOAD_PATHS = ("road.slope_pct", "loads.payload_kg", "loads.auxiliary_w")


@dataclass(frozen=True)
class StepParams:
    """What may change during a run (by scheduled events)."""

    slope_pct: float = 0.0
    payload_kg: float = 0.0
    auxiliary_w: float = 0.0


_compiled: Any = None
_packed: weakref.WeakKeyDictionary[Vehicle, Any] = weakref.WeakKeyDictionary()


def run_steps(
    veh: Vehicle,
    v0: Array,
    v1: Array,
    dt: Array,
    slope_pct: Array | float,
    payload_kg: float,
    auxiliary_w: float,
    *,
    ext: Array | None = None,
    q0: float = 0.0,
    independent: bool = False,
    debt0: float = -1.0,
) -> tuple[dict[str, Array], Array, NDArray[np.bool_]]:
    """The backward model of 1-D steps ``v0 -> v1`` over ``dt`` for one vehicle.

    Runs the compiled kernel (:func:`evsim.sim.kernel.kernel`, one pass per
    step over the equations of :mod:`evsim.physics`). Returns the columns by
    name (SI, unit-suffixed; views of two blocks, also returned: the floats,
    step-major ``(n, N_FLOAT)``, whose columns are strided views, and the flag
    rows), with ``mode`` and the limit flags. ``ext`` holds per-step
    inputs (rows: extra auxiliary power [W], pack and ambient temperature [°C];
    :data:`evsim.sim.kernel.NO_EXT` or None for the vehicle's defaults); ``q0``
    is the charge drawn before the first step [C], which sets the SOC a
    state-dependent pack starts from; ``independent`` evaluates every step from
    ``q0`` (alternatives for one step rather than a sequence); ``debt0`` is the
    energy the pack could not deliver and recuperation has not yet paid back
    [J] (negative: none is kept; see :func:`evsim.sim.kernel.kernel`).
    """
    f, flags, mode = _kernel_blocks(
        veh, v0, v1, dt, slope_pct, payload_kg, auxiliary_w, ext, q0, independent, debt0
    )
    return _columns(f, flags, mode), f, flags


def _kernel_blocks(
    veh: Vehicle,
    v0: Array,
    v1: Array,
    dt: Array,
    slope_pct: Array | float,
    payload_kg: float,
    auxiliary_w: float,
    ext: Array | None,
    q0: float,
    independent: bool,
    debt0: float,
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int8]]:
    """:func:`run_steps`' kernel call: its blocks (floats, flag rows, mode), not yet named."""
    kern = _compiled or compiled_kernels()
    packed = _packed.get(veh)
    if packed is None:
        packed = _packed[veh] = kern.Packed(veh)
    if isinstance(slope_pct, np.ndarray) and slope_pct.ndim:
        slope = _plain(slope_pct)
    else:  # one slope for every step (np.full's array, filled without its overhead)
        slope = np.empty(v0.shape)
        slope.fill(float(slope_pct))
    return kern.run_kernel(  # type: ignore[no-any-return]
        packed,
        _plain(v0),
        _plain(v1),
        _plain(dt),
        slope,
        payload_kg,
        auxiliary_w,
        kern.NO_EXT if ext is None else ext,
        q0,
        independent,
        debt0,
    )


def _columns(f: Array, flags: NDArray[np.bool_], mode: NDArray[np.int8]) -> dict[str, Array]:
    """The kernel's columns by name: views of its blocks (FLOAT_COLUMNS: the columns of the
    step-major floats; ``mode``; FLAG_COLUMNS: the flag rows)."""
    return dict(zip(_column_names(), [*f.T, mode, *flags], strict=True))


@functools.cache
def _column_names() -> tuple[str, ...]:
    k = compiled_kernels()
    return (*k.FLOAT_COLUMNS, "mode", *k.FLAG_COLUMNS)


def compiled_kernels() -> Any:
    """:mod:`evsim.sim.kernel`, imported on first use: numba loads (or compiles) it then, not with evsim.

    numba caches the machine code next to the module or in its user cache;
    where neither is writable it cannot load it at all, which is reported as
    an output error naming the setting that fixes it.
    """
    global _compiled
    if _compiled is None:
        try:
            # lazy: numba loads (or compiles) the kernel on the first run, not on import evsim
            import evsim.sim.kernel
        except RuntimeError as e:
            if "cannot cache function" not in str(e):
                raise
            raise no_kernel_cache_error() from None
        _compiled = evsim.sim.kernel
    return _compiled


def _plain(x: Array) -> Array:
    """A writable, contiguous float64 1-D array (the one signature the compiled kernel is built for)."""
    flags = x.flags  # a new object at each access
    if x.dtype == _FLOAT64 and flags.c_contiguous and flags.writeable:
        return x
    return np.array(x, dtype=np.float64)


_FLOAT64 = np.dtype(np.float64)


def step_energies_j(k: dict[str, Array]) -> dict[str, Array]:
    """Per-step energy of each kind of the balance [J] (see module docstring)."""
    dt = k["dt_s"]
    v = k["speed_mean_mps"]
    return {
        "aero": k["force_aero_n"] * v * dt,
        "rolling": k["force_rolling_n"] * v * dt,
        "bearing": k["force_bearing_n"] * v * dt,
        "grade": k["force_grade_n"] * v * dt,
        "kinetic": k["force_inertia_n"] * v * dt,
        "brake": k["brake_power_w"] * dt,
        "gearbox": k["gearbox_loss_w"] * dt,
        "motor": k["motor_loss_w"] * dt,
        "battery": k["battery_loss_w"] * dt,
        "aux": k["auxiliary_w"] * dt,
        "unmet": -k["battery_unmet_w"] * dt,
    }


# --------------------------------------------------------------------------- run settings and results


@dataclass(frozen=True)
class ScheduledEvent:
    """Change parameters at a time [s], a distance [m] or the start of a lap (1-based)."""

    at: Literal["time", "distance", "lap"]
    value: float
    set: dict[str, float]
    label: str = ""


#: What a run refused for its laps (:attr:`RunSettings.max_walk_laps`) needs instead.
_FEWER_LAPS = (
    "a nearer stop (laps, time, distance or a higher SOC threshold) or a longer input "
    "(a lap of a few minutes, not seconds)"
)


@dataclass(frozen=True)
class RunSettings:
    trace_miss: TraceMiss = "ignore"
    params: StepParams = field(default_factory=StepParams)
    #: SOC thresholds, descending; the run stops at the lowest.
    soc_thresholds: tuple[float, ...] = (0.2, 0.0)
    max_distance_m: float = math.inf
    max_time_s: float = math.inf
    max_laps: float = math.inf
    repeat: bool = True
    events: tuple[ScheduledEvent, ...] = ()
    #: Speed band for "time out of tolerance" under ``follow`` [m/s] (2 km/h, as chassis-dyno test bands).
    tolerance_mps: float = 2.0 / 3.6
    keep_series: bool = True
    #: Give up after this many steps (guards against inputs that never reach a stop).
    max_steps: int = 50_000_000
    #: Give up once a kept series (``keep_series``) holds more steps than this: the share
    #: of the memory budget left for it (:func:`evsim.runs.cost.series_step_limits`). A
    #: run whose length the costing cannot know (scheduled events change its load) is
    #: stopped here instead of taking the machine's memory before ``max_walk_laps``.
    max_series_steps: float = math.inf
    #: Give up after walking this many laps: a lap costs some 0.5 ms of the walk's Python
    #: and 3-10 kB of events and series pieces whatever its length, so a 2-step lap
    #: repeated to an empty pack (181,000 laps: 85 s, 1.8 GB) is refused instead (a probe).
    max_walk_laps: int = 20_000
    #: Longest block of steps evaluated at once: bounds the kernel's working memory
    #: (about 40 arrays of this length) whatever the length of the input.
    block_steps: int = 65_536
    record_mode_events: bool = True


@dataclass(slots=True)
class Event:
    time_s: float
    distance_m: float
    soc: float
    kind: str
    level: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "distance_km": self.distance_m / 1000.0,
            "soc": self.soc,
            "kind": self.kind,
            "level": self.level,
            "message": self.message,
        }


class EventLog:
    """A run's events as the engine finds them, built into :class:`Event` objects when read.

    Single events (thresholds, scheduled events, trace misses) are kept as
    objects; each block's mode changes and limit stretches as the arrays
    :func:`evsim.sim.kernel.segment_events` returns (a drive cycle has hundreds
    of mode changes; a day of driving, hundreds of thousands), so a run whose
    events nobody reads does not build them. :meth:`build` returns them in
    time order (ties in the order found).
    """

    __slots__ = ("_parts",)

    def __init__(self) -> None:
        self._parts: list[Event | tuple[Any, ...]] = []

    def append(self, e: Event) -> None:
        self._parts.append(e)

    def add_coded(
        self, values: Array, codes: NDArray[np.int64], ignored: str, v_top: float
    ) -> None:
        """What :func:`evsim.sim.kernel.segment_events` found in a block."""
        self._parts.append((values, codes, ignored, v_top))

    def build(self) -> list[Event]:
        out: list[Event] = []
        for part in self._parts:
            if isinstance(part, Event):
                out.append(part)
            else:
                out.extend(_decode(*part))
        out.sort(key=lambda e: e.time_s)
        return out


def _decode(values: Array, codes: NDArray[np.int64], ignored: str, v_top: float) -> list[Event]:
    """Events of evsim.sim.kernel.segment_events' codes, with their messages."""
    out = []
    for (t, d, soc, x, y, z), code in zip(values.tolist(), codes.tolist(), strict=True):
        if code == 0:
            out.append(Event(t, d, soc, "mode", "DEBUG", _TRANSITIONS[int(x)][int(y)]))
            continue
        n_limits = len(_LIMIT_FLAGS)
        name, level, text, back = _LIMIT_FLAGS[(code - 1) % n_limits]
        if code > n_limits:
            out.append(Event(t, d, soc, name + "_end", "INFO", back))
            continue
        if name == "over_speed":
            text += f" (target {x * 3.6:.1f} km/h, top speed {v_top * 3.6:.1f} km/h)"
        elif name == "over_torque":
            text += f" ({x:.1f} N m > {y:.1f} N m at {z:.0f} rpm)"
        # the policy's note belongs to the limits it prices anyway (torque, speed, the pack's
        # power), not to a step outside the map or a full pack, which no policy changes
        out.append(Event(t, d, soc, name, level, text + (ignored if name in _PRICED else "")))
    return out


#: The limits whose steps the 'ignore' trace-miss policy prices anyway (its events say so).
_PRICED = ("over_torque", "over_speed", "over_battery")


@dataclass
class Threshold:
    soc: float
    time_s: float | None = None
    distance_m: float | None = None
    lap: int | None = None

    @property
    def label(self) -> str:
        return threshold_label(self.soc)


def threshold_label(soc: float) -> str:
    """The paper's naming: SOC 0.2 -> "80" (80 % of the charge consumed)."""
    x = 100.0 * (1.0 - soc)
    return f"{x:.0f}" if abs(x - round(x)) < 1e-9 else f"{x:g}"


@dataclass
class RunResult:
    """What one run produced. ``series`` columns are unit-suffixed, one row per step."""

    vehicle: Vehicle
    settings: RunSettings
    series: dict[str, Array] | None
    totals_j: dict[str, float]
    cell_energy_j: float
    terminal_energy_j: float
    recovered_j: float
    traction_j: float
    distance_m: float
    duration_s: float
    charge_c: float
    final_soc: float
    thresholds: list[Threshold]
    event_log: EventLog = field(repr=False)
    laps: float
    n_steps: int
    stop_reason: str
    trace: dict[str, float]
    flags: dict[str, int]

    @functools.cached_property
    def events(self) -> list[Event]:
        """Every event of the run, in time order (built from the log on first use)."""
        return self.event_log.build()

    @property
    def range_km(self) -> dict[str, float | None]:
        return {
            t.label: (t.distance_m / 1000.0 if t.distance_m is not None else None)
            for t in self.thresholds
        }

    def energy_wh_per_km(self, at: Literal["terminal", "cell"] = "terminal") -> float:
        e = self.terminal_energy_j if at == "terminal" else self.cell_energy_j
        return e / 3600.0 / (self.distance_m / 1000.0) if self.distance_m > 0 else math.nan


# --------------------------------------------------------------------------- input blocks


@dataclass(frozen=True)
class Trace:
    """A speed input: sample times [s] and speeds [m/s]; optional per-sample grade [%].

    ``channels``, when given, holds per-sample inputs of shape ``(samples, 3)``:
    extra auxiliary power (measured HVAC) [W], pack temperature [°C] and ambient
    temperature [°C], each held over the interval that starts at its sample
    (as the grade).
    """

    time_s: Array
    speed_mps: Array
    grade_pct: Array | None = None
    name: str = ""
    channels: Array | None = None

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])


def _laps(
    trace: Trace, repeat: bool, dur: float | None = None
) -> Iterator[tuple[int, Array, Array, Array | None, Array]]:
    """Yield (lap index, times, speeds, grades, time steps) of consecutive laps (absolute times).

    ``dur`` is ``trace.duration_s`` when the caller has it. Float speeds are one writable
    contiguous array for every lap (a copy only where the trace's is read-only or strided),
    so the walk's slices go to the kernels as they are.
    """
    lap = 0
    if dur is None:
        dur = trace.duration_s
    speed = trace.speed_mps
    if speed.dtype == np.float64:
        speed = _plain(speed)
    inputs = _sample_inputs(trace)
    while True:
        t = trace.time_s - trace.time_s[0]
        # lap 0 adds 0.0: a no-op, unless the duration is not finite (0 * inf is NaN)
        if lap or not math.isfinite(dur):
            t = t + lap * dur
        dt = t[1:] - t[:-1]  # np.diff(t), and the first block's step durations
        # any dt <= 0 (two samples closer than the float spacing at this lap's times)? The
        # smallest step answers it, unless it is NaN (argmin's first NaN): then every step does
        shortest = dt[dt.argmin()] if dt.size else 1.0
        if not shortest > 0.0 and np.count_nonzero(same := dt <= 0.0):
            i = int(np.flatnonzero(same)[0])
            raise InputError(
                f"samples {trace.time_s[i + 1] - trace.time_s[i]:.3g} s apart (at t = "
                f"{trace.time_s[i]:g} s) fall on the same instant in lap {lap + 1}, where times "
                f"are resolved to {np.spacing(t[i]):.3g} s",
                key="input",
                value=trace.name,
                expected="samples at least a microsecond apart",
            )
        yield lap, t, speed, inputs, dt
        lap += 1
        if not repeat:
            return


def _sample_inputs(trace: Trace) -> Array | None:
    """The per-sample inputs the walk carries: the grade (1-D), or with channels an array
    ``(samples, 1 + 3)`` of grade (0 where none) and the channels (see :class:`Trace`)."""
    if trace.channels is None:
        return trace.grade_pct
    grade = np.zeros(trace.time_s.size) if trace.grade_pct is None else trace.grade_pct
    return np.column_stack([grade, trace.channels])


def _ext(grade: Array | None) -> Array | None:
    """The kernel's per-step inputs of a segment's samples (None: the vehicle's defaults)."""
    if grade is None or grade.ndim == 1:
        return None
    return np.ascontiguousarray(grade[:-1, 1:].T)


def _ext_step(ext: Array | None, j: int) -> Array | None:
    """Step ``j``'s column of per-step inputs, as a one-step ``ext``."""
    if ext is None:
        return None
    return np.ascontiguousarray(ext[:, j : j + 1])


# --------------------------------------------------------------------------- simulate


class _Acc:
    """Accumulates the series of a run chunk by chunk.

    Small chunks (one per block or segment) are merged into large ones every
    ``merge_steps`` steps, and the large ones joined column by column at the
    end, each released once joined: the peak stays near one copy of the series
    (large arrays go back to the system when freed; many small chunks joined
    at the end would need two copies).
    """

    merge_steps = 1 << 18

    def __init__(self, keep: bool) -> None:
        self.keep = keep
        self.chunks: list[dict[str, Array]] = []
        self.merged: list[dict[str, Array]] = []
        self.pending = 0

    def add(self, cols: dict[str, Array]) -> None:
        if not self.keep:
            return
        self.chunks.append(cols)
        self.pending += len(cols["time_s"])
        if self.pending >= self.merge_steps:
            self.merged.append(_join(self.chunks))
            self.chunks, self.pending = [], 0

    def result(self) -> dict[str, Array] | None:
        if not self.keep:
            return None
        parts = [*self.merged, *self.chunks]
        self.merged, self.chunks = [], []
        if not parts:
            return {}
        return parts[0] if len(parts) == 1 else _join(parts)


def _join(parts: list[dict[str, Array]]) -> dict[str, Array]:
    """Concatenate chunks column by column, emptying them as it goes."""
    keys = list(parts[0].keys())
    return {k: np.concatenate([c.pop(k) for c in parts]) for k in keys}


def simulate(
    veh: Vehicle,
    trace: Trace,
    settings: RunSettings,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run ``trace`` (repeated while ``settings.repeat``) until the stop condition.

    Stops at the first of: the lowest SOC threshold, ``max_distance_m``,
    ``max_time_s``, ``max_laps`` laps, or the end of the input when it does
    not repeat. Raises :class:`~evsim.errors.InputError` when a repeating input
    can never reach its stop (no net charge drawn per lap).
    """
    walk = _Walk.start(veh, trace, settings)
    stop_reason = "end of input"
    for lap, t_lap, v_lap, g_lap, dt_lap in _laps(trace, settings.repeat, walk.lap_duration):
        if lap >= settings.max_laps:
            stop_reason = f"{settings.max_laps:g} laps"
            break
        if lap >= settings.max_walk_laps:
            raise InputError(
                f"stopped after {settings.max_walk_laps} laps without reaching the stop "
                f"condition (a lap of {walk.lap_duration:g} s)",
                key="stop",
                expected=_FEWER_LAPS,
            )
        walk.lap = lap
        mark = walk.mark()
        reason = walk.walk_lap(t_lap, v_lap, g_lap, dt_lap)
        if progress is not None:
            progress(walk.st.t)
        if reason is not None:
            stop_reason = reason
            break
        ref = walk.reference_lap(mark)
        walk.check_reachable(lap, ref)
        walk.check_steps(lap, ref)
    return walk.result(stop_reason)


@dataclass(frozen=True)
class _LapMark:
    """The state a lap starts from, and whether the load can still change after it."""

    t: float
    d: float
    q: float
    steps: int
    #: no scheduled event is left to apply once the lap has begun
    settled: bool


@dataclass(frozen=True)
class _LapDelta:
    """What one lap added: time [s], distance [m], charge drawn [C] and steps."""

    t: float
    d: float
    q: float
    steps: int


#: A block of input samples: times [s], target speeds [m/s], grades [%] (or None).
_Block = tuple[Array, Array, Array | None]


@dataclass
class _Walk:
    """One run of :func:`simulate` in progress: its settings, state and what it has found so far."""

    veh: Vehicle
    settings: RunSettings
    st: _State
    thresholds: list[Threshold]
    #: the thresholds not yet crossed, descending (the last one is the stop)
    pending: list[Threshold]
    time_events: list[ScheduledEvent]
    #: distance events not yet applied, ascending
    dist_events: list[ScheduledEvent]
    has_events: bool
    lap_duration: float
    v_top: float
    events: EventLog = field(default_factory=EventLog)
    acc: _Acc = field(default_factory=lambda: _Acc(True))
    totals: dict[str, float] = field(default_factory=lambda: dict.fromkeys(ENERGY_KINDS, 0.0))
    flags: dict[str, int] = field(
        default_factory=lambda: {
            "limited_steps": 0,
            "over_torque_steps": 0,
            "over_speed_steps": 0,
            "over_battery_steps": 0,
            "outside_map_steps": 0,
            "full_pack_steps": 0,
            "charge_limited_steps": 0,
        }
    )
    #: each limit flag at the end of the last block (FLAG_COLUMNS[1:] order), carried over
    prev_flags: NDArray[np.bool_] = field(
        default_factory=lambda: np.zeros(len(_LIMIT_FLAGS), dtype=bool)
    )
    lap: int = 0
    #: whether the reference lap (:meth:`reference_lap`) has been taken
    referenced: bool = False

    @classmethod
    def start(cls, veh: Vehicle, trace: Trace, settings: RunSettings) -> _Walk:
        """Set up the state of a run: thresholds, scheduled events; reject a stop it cannot reach.

        Thresholds at or above the initial SOC are reached at the start.
        """
        ba = veh.battery
        thresholds = [Threshold(s) for s in sorted(settings.soc_thresholds, reverse=True)]
        pending = [t for t in thresholds if t.soc < ba.initial_soc]
        for t in thresholds:
            if t.soc >= ba.initial_soc:
                t.time_s, t.distance_m, t.lap = 0.0, 0.0, 0
        time_events: list[ScheduledEvent] = []
        dist_events: list[ScheduledEvent] = []
        if settings.events:
            sched = sorted(settings.events, key=lambda e: (e.at != "lap", e.value))
            time_events = [e for e in sched if e.at in ("time", "lap")]
            dist_events = sorted((e for e in sched if e.at == "distance"), key=lambda e: e.value)
        walk = cls(
            veh=veh,
            settings=settings,
            st=_State(
                params=settings.params,
                soc=ba.initial_soc,
                debt=0.0 if settings.trace_miss == "ignore" else -1.0,
            ),
            thresholds=thresholds,
            pending=pending,
            time_events=time_events,
            dist_events=dist_events,
            has_events=bool(settings.events),
            lap_duration=trace.duration_s,
            v_top=veh.top_speed_from_motor_mps,
            acc=_Acc(settings.keep_series),
        )
        if settings.trace_miss == "follow" and trace.speed_mps.size:
            v_first = float(trace.speed_mps[0])
            if v_first > walk.v_top:
                # an input that starts beyond the top speed (a constant 60 km/h for a car
                # of 50): the car starts at its top speed, not above it (from above, every
                # end speed of the first step is over the limit and the walk stopped the
                # car dead within a second)
                walk.st.v_actual = walk.v_top
        if walk.lap_duration <= 0:
            raise InputError(
                "input has no duration",
                key="input",
                value=trace.name,
                expected="at least two samples",
            )
        if (
            settings.repeat
            and not pending
            and math.isinf(settings.max_distance_m)
            and math.isinf(settings.max_time_s)
            and math.isinf(settings.max_laps)
        ):
            raise InputError(
                "a repeating input needs a stop it can reach",
                key="stop",
                value=list(settings.soc_thresholds),
                expected="a SOC threshold below the initial SOC, a distance, a time or a number of laps",
            )
        return walk

    def walk_lap(
        self, t_lap: Array, v_lap: Array, g_lap: Array | None, dt_lap: Array | None = None
    ) -> str | None:
        """Walk one lap block by block; the reason the run stops inside it, or None.

        Time-based and lap events that fall inside the lap split it at their
        instant; a block is at most ``block_steps`` steps and ends at the next
        such event. ``dt_lap`` is ``np.diff(t_lap)`` when the caller has it.
        """
        s, st = self.settings, self.st
        cuts = self._time_cuts(float(t_lap[0]), float(t_lap[-1])) if self.time_events else []
        if cuts:
            t_arr, v_arr, g_arr = _insert_samples(t_lap, v_lap, g_lap, [c[0] for c in cuts])
            if t_arr is not t_lap:
                dt_lap = None  # samples inserted: the steps are not the lap's
        else:
            t_arr, v_arr, g_arr = t_lap, v_lap, g_lap
        idx0 = 0
        cut_iter = iter(sorted(cuts, key=lambda c: c[0]) if cuts else ())
        next_cut = next(cut_iter, None)
        while idx0 < len(t_arr) - 1:
            # apply the time events that are due at this sample
            while next_cut is not None and next_cut[0] <= t_arr[idx0] + 1e-9:
                _apply(st, next_cut[1], self.events, self.veh)
                next_cut = next(cut_iter, None)
            # and the distance events already reached: at 0 km, or at the distance where
            # the one before them cut the lap (a segment only cuts for one beyond st.d)
            while self.dist_events and self.dist_events[0].value <= st.d:
                _apply(st, self.dist_events.pop(0), self.events, self.veh)
            idx1 = len(t_arr) - 1
            if next_cut is not None:
                idx1 = int(np.searchsorted(t_arr, next_cut[0] - 1e-9))
            idx1 = min(idx1, idx0 + s.block_steps)
            block = (
                t_arr[idx0 : idx1 + 1],
                v_arr[idx0 : idx1 + 1],
                None if g_arr is None else g_arr[idx0 : idx1 + 1],
            )
            seg = _run_segment(
                self.veh, s, st, *block, dt=None if dt_lap is None else dt_lap[idx0:idx1]
            )
            if self.dist_events and seg.n:
                e = self.dist_events[0]
                if e.value <= float(seg.distance[-1]) and e.value > st.d:
                    reason = self._split_at_distance_event(seg, block)
                    if reason is not None:
                        return reason
                    # resume from the cut: rebuild the remaining samples of this lap
                    t_arr, v_arr, g_arr = _remaining(t_arr, v_arr, g_arr, st.t)
                    dt_lap = None
                    idx0 = 0
                    continue
            # stop conditions inside the segment
            stop_thr, stop_now, reason = self._finish(seg, block)
            if stop_thr:
                return "lowest SOC threshold"
            if stop_now:
                return reason
            idx0 = idx1
            if st.steps > s.max_steps:
                raise InputError(
                    f"stopped after {s.max_steps} steps without reaching the stop condition",
                    key="stop",
                    expected="a stop the input can reach (a SOC threshold, distance, time or laps)",
                )
            if s.keep_series and st.steps > s.max_series_steps:
                raise InputError(
                    f"stopped after {st.steps} steps ({self.lap + 1} laps) without reaching "
                    f"the stop condition: its time series may keep {s.max_series_steps:.3g} "
                    "steps, what the memory budget leaves it",
                    key="stop",
                    expected="a nearer stop (laps, time, distance or a higher SOC threshold), "
                    "record = false, outputs.artefacts without rrd, or a larger budget "
                    "(EVSIM_MEMORY_BUDGET_GB or [simulation] memory_budget_gb)",
                )
        return None

    def mark(self) -> _LapMark:
        """The state at the start of a lap, for :meth:`reference_lap`."""
        st = self.st
        settled = not self.has_events or (
            all(
                (e.value if e.at == "time" else (e.value - 1) * self.lap_duration) <= st.t
                for e in self.time_events
            )
            and all(e.value <= st.d for e in self.dist_events)
        )
        return _LapMark(st.t, st.d, st.q, st.steps, settled)

    def reference_lap(self, mark: _LapMark) -> _LapDelta | None:
        """What the lap just walked added, if it is the run's reference lap; else None.

        The reference lap is the first whose load no scheduled event changes any
        more: the first lap of a run without events, else the first that starts
        after the last of them. Every later lap repeats it (the SOC dependence
        of a state-dependent pack aside), so the checks project the run from it.
        """
        if self.referenced or not mark.settled or not self.settings.repeat:
            return None
        self.referenced = True
        st = self.st
        return _LapDelta(st.t - mark.t, st.d - mark.d, st.q - mark.q, st.steps - mark.steps)

    def _projected_from(self, lap: int) -> str:
        return "the first" if lap == 0 else f"lap {lap + 1}, the first with no event still to come"

    def check_steps(self, lap: int, ref: _LapDelta | None) -> None:
        """After the reference lap, raise if the stop lies beyond ``max_steps``: the runaway guard.

        The steps still needed are projected from the reference lap
        (:meth:`reference_lap`: its steps, time, distance and SOC drawn) to the
        nearest stop; a run projected past ``max_steps``, or past
        ``max_walk_laps`` laps, is refused now, with the estimate, rather than
        after them (and the memory they take). A run whose scheduled events
        never settle keeps the guards inside :meth:`walk_lap` and :func:`simulate`.
        """
        s, st = self.settings, self.st
        if ref is None or ref.steps <= 0:
            return
        laps = [s.max_laps - (lap + 1.0)]
        if math.isfinite(s.max_time_s):
            laps.append((s.max_time_s - st.t) / max(ref.t, 1e-300))
        if math.isfinite(s.max_distance_m) and ref.d > 0.0:
            laps.append((s.max_distance_m - st.d) / ref.d)
        # Q / Q_N (eq. 14): soc0 - soc rounds to 0 on a pack so large that a lap moves its SOC
        # by less than an ulp, and the runaway would then step to max_steps unprojected
        drawn = ref.q / self.veh.battery.capacity_c
        if drawn > 0.0:
            # the lowest threshold, or an empty pack, which ends any run (a distance stop a lap
            # of 1e-320 m never reaches is still bounded by the charge it draws)
            lowest = self.pending[-1].soc if self.pending else 0.0
            laps.append((st.soc - lowest) / drawn)
        more = max(min(laps), 0.0)
        if math.isinf(more):  # no stop it makes progress to: check_reachable's verdict
            return
        projected = st.steps + ref.steps * more
        total = lap + 1.0 + more
        src = self._projected_from(lap)
        if projected > s.max_steps:
            raise InputError(
                f"this run would need about {projected:.3g} steps ({total:.3g} laps of "
                f"{ref.steps} steps, projected from {src}); the limit is {s.max_steps} steps",
                key="stop",
                expected="a nearer stop (laps, time, distance or a higher SOC threshold), "
                "a larger dt_s or a shorter input",
            )
        if total > s.max_walk_laps:
            raise InputError(
                f"this run would need about {total:.3g} laps of {self.lap_duration:g} s "
                f"({ref.steps} steps each, projected from {src}); the limit is "
                f"{s.max_walk_laps} laps",
                key="stop",
                expected=_FEWER_LAPS,
            )

    def _time_cuts(
        self, t_start_lap: float, t_end_lap: float
    ) -> list[tuple[float, ScheduledEvent]]:
        """The time-based and lap events due inside the lap ``[t_start_lap, t_end_lap)``, with their times [s]."""
        cuts: list[tuple[float, ScheduledEvent]] = []
        for e in self.time_events:
            te = e.value if e.at == "time" else (e.value - 1) * self.lap_duration
            if t_start_lap <= te < t_end_lap and te >= self.st.t - 1e-12:
                cuts.append((te, e))
        return cuts

    def _split_at_distance_event(self, seg: _Segment, block: _Block) -> str | None:
        """Cut the segment at the next distance event's exact instant, add it and apply the event.

        A stop before the event (SOC threshold, distance, time) ends the run
        there: its reason is returned (None when the run goes on).
        """
        st = self.st
        e = self.dist_events[0]
        tau_abs = _time_at_distance(seg, st.d, e.value)
        seg = _truncate_segment(self.veh, self.settings, st, seg, tau_abs, *block)
        stop_here, stop_now, reason = self._finish(seg, block)
        if stop_here or stop_now:
            return "lowest SOC threshold" if stop_here else reason
        self.dist_events.pop(0)
        _apply(st, e, self.events, self.veh)
        return None

    def _finish(self, seg: _Segment, block: _Block) -> tuple[bool, bool, str]:
        """Cut ``seg`` at the first stop inside it and add it to the run: (threshold, other stop, reason)."""
        st = self.st
        seg, stop_now, reason = _apply_limits(
            self.veh, self.settings, st, seg, self.pending, *block
        )
        crossed = _commit(
            self.veh,
            self.settings,
            st,
            seg,
            self.acc,
            self.totals,
            self.events,
            self.pending,
            self.flags,
            self.lap,
            self.prev_flags,
            self.v_top,
        )
        if reason == "lowest SOC threshold" and not crossed:
            if seg.n:  # pragma: no cover - guarded by the tolerance
                raise RuntimeError(
                    f"threshold cut at t = {st.t} s but SOC {st.soc!r} did not reach it"
                )
            # the cut left no step: the threshold lies within the engine's time resolution
            # (1e-9 s) of the segment's start (a SOC an ulp above it, a pack of 1e-15 Ah):
            # every pending threshold, the lowest last, is reached here
            _reached_here(self.veh, st, self.pending, self.events, self.lap)
            crossed = True
        return crossed, stop_now, reason

    def check_reachable(self, lap: int, ref: _LapDelta | None) -> None:
        """After a lap, raise if the remaining stop can never be reached.

        Each remaining stop is reachable only if the reference lap
        (:meth:`reference_lap`) makes progress towards it; time and lap stops
        always are. A run whose scheduled events never settle is judged on all
        it has done after 1000 laps.
        """
        s, st, pending = self.settings, self.st, self.pending
        if not s.repeat:
            return
        if ref is not None:
            q, d = ref.q, ref.d
        elif lap >= 1000:
            q, d = st.q, st.d
        else:
            return
        soc_ok = bool(pending) and q > 0.0
        dist_ok = math.isfinite(s.max_distance_m) and d > 0.0
        other_ok = math.isfinite(s.max_time_s) or math.isfinite(s.max_laps)
        if soc_ok or dist_ok or other_ok:
            return
        wanted = []
        full = self.flags["full_pack_steps"] > 0
        charges = q < 0.0 or full  # a full pack sends what it cannot take to the brakes
        if pending:
            why = (
                "the lap charges the pack: it recovers more than it draws"
                if q < 0.0
                else "the lap draws no net charge: the pack is full, and what it cannot take "
                "goes to the friction brakes"
                if full
                else "the lap draws no net charge"
            )
            wanted.append(f"SOC {pending[-1].soc:g} ({why})")
        if math.isfinite(s.max_distance_m):
            wanted.append(f"{s.max_distance_m / 1000:g} km (the lap covers no distance)")
        keys = (["stop.soc"] if pending else []) + (
            ["stop.distance_km"] if math.isfinite(s.max_distance_m) else []
        )
        raise InputError(
            "the stop can never be reached: " + " and ".join(wanted),
            key=keys[0] if len(keys) == 1 else "stop",
            value={
                "soc": [t.soc for t in self.thresholds],
                "distance_km": s.max_distance_m / 1000,
            }
            if math.isfinite(s.max_distance_m)
            else [t.soc for t in self.thresholds],
            expected="a distance, time or laps stop (the pack charges on this input: a downhill?)"
            if charges and pending
            else "an input that moves or consumes energy (an auxiliary load), or a time or "
            "laps stop",
        )

    def _no_steps(self) -> dict[str, Array]:
        """The series of a run that stopped before its first step: every column, no rows.

        (A stop at 1e-9 s, say.) The columns are those of any other run, with their
        types, from a segment of zero steps, so its table and Parquet file have
        the same schema as every other run's.
        """
        st = self.st
        seg = _run_segment(self.veh, self.settings, st, np.array([st.t]), np.zeros(1), None)
        return _series_columns(seg, self.lap, seg.v_target1 - seg.v1)

    def result(self, stop_reason: str) -> RunResult:
        """Assemble the run's result from its final state."""
        st = self.st
        series = self.acc.result()
        if series is not None and not series:
            series = self._no_steps()
        if series is not None and "soc" in series:
            series["soc"] = _no_round_off_below_empty(np.asarray(series["soc"]))
        return RunResult(
            vehicle=self.veh,
            settings=self.settings,
            series=series,
            totals_j=self.totals,
            cell_energy_j=st.e_cell,
            terminal_energy_j=st.e_terminal,
            recovered_j=st.e_recovered,
            traction_j=st.e_traction,
            distance_m=st.d,
            duration_s=st.t,
            charge_c=st.q,
            final_soc=float(_no_round_off_below_empty(np.array([st.soc]))[0]),
            thresholds=self.thresholds,
            event_log=self.events,
            laps=st.t / self.lap_duration,
            n_steps=st.steps,
            stop_reason=stop_reason,
            trace={
                "max_speed_deficit_mps": st.max_deficit,
                "distance_deficit_m": st.d_target - st.d,
                "time_out_of_tolerance_s": st.t_out_tol,
                "max_target_speed_mps": st.v_target_max,
                "top_speed_mps": self.v_top,
            },
            flags=self.flags,
        )


@dataclass
class _State:
    params: StepParams
    soc: float
    t: float = 0.0
    d: float = 0.0
    d_target: float = 0.0
    q: float = 0.0
    #: energy the pack could not deliver, not yet paid back by recuperation [J]; negative
    #: under ``follow``, which keeps none (see evsim.sim.kernel.kernel)
    debt: float = 0.0
    e_terminal: float = 0.0
    e_cell: float = 0.0
    e_recovered: float = 0.0
    e_traction: float = 0.0
    steps: int = 0
    v_actual: float | None = None
    max_deficit: float = 0.0
    t_out_tol: float = 0.0
    v_target_max: float = 0.0
    follow_deficit_open: bool = False
    last_mode: int | None = None
    cum: dict[str, float] = field(default_factory=lambda: dict.fromkeys(ENERGY_KINDS, 0.0))


@dataclass
class _Segment:
    t0: Array
    t1: Array
    v_target0: Array
    v_target1: Array
    v0: Array
    v1: Array
    grade: Array | None
    k: dict[str, Array]
    #: the blocks ``k``'s columns are views of: the step-major floats (their columns are
    #: evsim.sim.kernel.FLOAT_COLUMNS) and the FLAG_COLUMNS rows
    floats: Array
    flags: NDArray[np.bool_]
    #: evsim.sim.kernel.accumulate's rows, the run's states at each step's end (energies,
    #: distance, target distance, charge, SOC); ``sums`` the segment's own sum of each row.
    cum: Array
    sums: Array
    #: the number of steps
    n: int = field(init=False)
    #: rows of ``cum``: the run's distance [m], target distance [m], drawn charge [C] and
    #: SOC at each step's end
    distance: Array = field(init=False, repr=False)
    target_distance: Array = field(init=False, repr=False)
    charge: Array = field(init=False, repr=False)
    soc: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.n = int(self.t1.size)
        cum, k = self.cum, _compiled
        self.distance = cum[k.CUM_DISTANCE]
        self.target_distance = cum[k.CUM_TARGET_DISTANCE]
        self.charge = cum[k.CUM_CHARGE]
        self.soc = cum[k.CUM_SOC]


def _insert_samples(
    t: Array, v: Array, g: Array | None, at: list[float]
) -> tuple[Array, Array, Array | None]:
    """Insert samples at the given times (speed linear, grade held)."""
    new = [x for x in at if not np.any(np.isclose(t, x, rtol=0, atol=1e-9)) and t[0] < x < t[-1]]
    if not new:
        return t, v, g
    tn = np.sort(np.concatenate([t, np.array(new)]))
    vn = np.interp(tn, t, v)
    gn = None
    if g is not None:
        idx = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(g) - 1)
        gn = g[idx]
    return tn, vn, gn


def _remaining(
    t: Array, v: Array, g: Array | None, t_now: float
) -> tuple[Array, Array, Array | None]:
    t2, v2, g2 = _insert_samples(t, v, g, [t_now])
    i = int(np.searchsorted(t2, t_now - 1e-9))
    return t2[i:], v2[i:], None if g2 is None else g2[i:]


def _segment_slope(st: _State, grade: Array | None) -> Array | float:
    if grade is None:
        return st.params.slope_pct
    if grade.ndim == 2:  # grade and channels (_sample_inputs)
        return grade[:-1, 0] + st.params.slope_pct
    return grade[:-1] + st.params.slope_pct


def _run_segment(
    veh: Vehicle,
    s: RunSettings,
    st: _State,
    t: Array,
    v_target: Array,
    grade: Array | None,
    dt: Array | None = None,
) -> _Segment:
    """Evaluate the steps between the samples ``t`` from the run's state ``st`` (not advanced).

    ``dt`` is ``np.diff(t)`` when the caller has it.
    """
    t0, t1 = t[:-1], t[1:]
    if dt is None:
        dt = t1 - t0
    vt0, vt1 = v_target[:-1], v_target[1:]
    slope = _segment_slope(st, grade)
    p = st.params
    if s.trace_miss == "follow" or vt0.dtype != np.float64:
        v0 = vt0.copy()
        if s.trace_miss == "follow" and st.v_actual is not None and v0.size:
            v0[0] = st.v_actual
        v1 = vt1.copy()
        a0, a1 = _plain(vt0), _plain(vt1)
    else:
        # only follow writes the actual speeds: under ignore they are the targets themselves
        vt0, vt1 = _plain(vt0), _plain(vt1)
        v0, v1, a0, a1 = vt0, vt1, vt0, vt1
    ext = _ext(grade)
    k, floats, flags = run_steps(
        veh, v0, v1, dt, slope, p.payload_kg, p.auxiliary_w, ext=ext, q0=st.q, debt0=st.debt
    )
    if s.trace_miss == "follow":
        k, v0, v1 = _follow(veh, st, dt, vt0, vt1, v0, v1, slope, k, ext)  # fixes floats in place
    offsets = np.array(
        [
            *st.cum.values(),
            st.e_terminal,
            st.e_cell,
            st.e_recovered,
            st.e_traction,
            st.d,
            st.d_target,
            st.q,
        ]
    )
    ba = veh.battery
    cum, sums = _compiled.accumulate_unchecked(
        floats, a0, a1, offsets, ba.initial_soc, ba.capacity_c
    )
    return _Segment(t0, t1, vt0, vt1, v0, v1, grade, k, floats, flags, cum, sums)


def _feasible(k: dict[str, Array]) -> NDArray[np.bool_]:
    return ~(k["over_torque"] | k["over_speed"] | k["over_battery"])


def _follow(
    veh: Vehicle,
    st: _State,
    dt: Array,
    vt0: Array,
    vt1: Array,
    v0: Array,
    v1: Array,
    slope: Array | float,
    k: dict[str, Array],
    ext: Array | None,
) -> tuple[dict[str, Array], Array, Array]:
    """Fix the steps the vehicle cannot follow: it does what its envelope allows and catches up when it can.

    The vectorised pass over the target is valid wherever the vehicle is on
    the trace at a step's start; only from an infeasible step until it is back
    on the trace is a sequential loop needed.
    """
    p = st.params
    ok = _feasible(k)
    if v0.size and v0[0] != vt0[0]:
        ok = ok.copy()
        ok[0] = False  # started behind: walk from here
    n = v0.size
    i = 0
    slope_arr = np.broadcast_to(np.asarray(slope, dtype=float), (n,))
    while True:
        bad = np.flatnonzero(~ok[i:])
        if bad.size == 0:
            break
        i += int(bad[0])
        v_start = v0[i]
        while i < n:
            target = vt1[i]
            ext_i = _ext_step(ext, i)
            q_i = st.q + float(np.dot(k["battery_current_a"][:i], dt[:i]))
            cand = _best_reachable(veh, v_start, target, dt[i], slope_arr[i], p, ext_i, q_i)
            if v_start <= 0.0 < target and cand <= 0.0 and slope_arr[i] <= 0.0:
                # not even on the flat or downhill: the vehicle, not the road, is at fault
                raise InputError(
                    "under trace_miss = 'follow' the vehicle cannot move from rest even on a "
                    f"slope of {float(slope_arr[i]):g} %: its drive (torque or battery power) is "
                    "below the road load",
                    key="vehicle",
                    value=veh.name,
                    expected="a vehicle whose motor and pack can move it (check mass_kg, "
                    "frontal_area_m2, torque_max_nm, power_max_w and the battery), or "
                    "trace_miss = 'ignore' to price the demand anyway",
                )
            if v_start <= 0.0 < target and cand <= 0.0:
                # the runner rejects a constant slope beyond the gradeability up front; this
                # catches the rest (a cycle's grade column, a slope set by an event)
                raise InputError(
                    "under trace_miss = 'follow' the vehicle cannot move on this slope: from "
                    "rest its drive (torque or battery power) is below the road load",
                    key="road.slope_pct",
                    value=float(slope_arr[i]),
                    expected="a slope up to the vehicle's gradeability (or trace_miss = 'ignore' "
                    "to price the demand anyway)",
                )
            row, *_ = run_steps(
                veh,
                np.array([v_start]),
                np.array([cand]),
                np.array([dt[i]]),
                slope_arr[i],
                p.payload_kg,
                p.auxiliary_w,
                ext=ext_i,
                q0=q_i,
            )
            for key in k:
                k[key][i] = row[key][0]
            v0[i], v1[i] = v_start, cand
            if cand >= target - 1e-9 and cand == target:
                i += 1
                if i < n and v0[i] == vt0[i]:
                    # back on the trace: the vectorised values from here on hold
                    if not ok[i]:
                        v_start = vt0[i]
                        continue
                    break
                break
            v_start = cand
            i += 1
            if i < n:
                v0[i] = v_start
        if i >= n:
            break
    return k, v0, v1


def _best_reachable(
    veh: Vehicle,
    v_start: float,
    target: float,
    dt: float,
    slope: float,
    p: StepParams,
    ext: Array | None = None,
    q0: float = 0.0,
) -> float:
    """Largest end speed <= target that the envelope, speed limit and battery allow (bisection).

    ``ext`` and ``q0`` are the step's per-step inputs and the charge drawn before it.
    """

    def feasible(x: Array) -> NDArray[np.bool_]:
        e = None if ext is None else np.repeat(ext, x.size, axis=1)
        starts, steps = np.empty(x.shape), np.empty(x.shape)
        starts.fill(v_start)
        steps.fill(dt)
        _f, flags, _mode = _kernel_blocks(
            veh, starts, x, steps, slope, p.payload_kg, p.auxiliary_w, e, q0, True, -1.0
        )
        # FLAG_COLUMNS[0], "limited": over the torque envelope, the speed limit or the pack's
        # power (_feasible's three flags), read without naming every column of the kernel
        return ~flags[0]  # type: ignore[no-any-return]

    if feasible(np.array([target]))[0]:
        return float(target)
    lo = 0.0
    hi = float(target)
    v_top = veh.top_speed_from_motor_mps
    if target > v_top:
        # every end speed beyond the motor's speed limit is infeasible: the top speed is the
        # answer where it is feasible (exact, and one evaluation rather than the bisection's)
        if feasible(np.array([v_top]))[0]:
            return v_top
        hi = v_top
    # braking harder is always possible (friction brakes), so the floor is a full stop
    for _ in range(3):
        xs = _GRID_33 * ((hi - lo) / 32) + lo  # np.linspace(lo, hi, 33), bit for bit
        xs[-1] = hi
        f = feasible(xs)
        good = np.flatnonzero(f)
        if good.size == 0:
            return lo
        j = int(good[-1])
        lo = float(xs[j])
        if j == xs.size - 1:
            return hi
        hi = float(xs[j + 1])
    return lo


#: np.linspace's steps of 33 points, its first factor (np.arange(33.0))
_GRID_33 = np.arange(33, dtype=np.float64)


def _time_at_distance(seg: _Segment, d0: float, d_target: float) -> float:
    """Absolute time at which the run's distance reaches ``d_target`` inside ``seg``."""
    cum = seg.distance
    j = int(np.searchsorted(cum, d_target - 1e-12))
    start = d0 if j == 0 else cum[j - 1]
    need = d_target - start
    v0, v1 = seg.v0[j], seg.v1[j]
    dt = seg.t1[j] - seg.t0[j]
    a = (v1 - v0) / dt
    if abs(a) < 1e-12:
        tau = need / v0 if v0 > 0 else dt
    else:
        disc = max(v0 * v0 + 2 * a * need, 0.0)
        tau = (-v0 + math.sqrt(disc)) / a
    return float(seg.t0[j] + min(max(tau, 0.0), dt))


def _truncate_segment(
    veh: Vehicle,
    s: RunSettings,
    st: _State,
    seg: _Segment,
    t_cut: float,
    t: Array,
    v_target: Array,
    grade: Array | None,
) -> _Segment:
    """Re-run the segment up to ``t_cut`` (splitting the step there; ``follow`` re-runs its logic)."""
    t2, v2, g2 = _insert_samples(t, v_target, grade, [t_cut])
    i = int(np.searchsorted(t2, t_cut - 1e-9))
    return _run_segment(veh, s, st, t2[: i + 1], v2[: i + 1], None if g2 is None else g2[: i + 1])


def _apply_limits(
    veh: Vehicle,
    s: RunSettings,
    st: _State,
    seg: _Segment,
    pending: list[Threshold],
    t: Array,
    v_target: Array,
    grade: Array | None,
) -> tuple[_Segment, bool, str]:
    """Cut the segment at the lowest SOC threshold, the distance or the time limit, whichever comes first."""
    if not seg.n:
        return seg, False, ""
    cap = veh.battery.capacity_c
    candidates: list[tuple[float, str]] = []
    charge = seg.charge
    q_max = charge[charge.argmax()]  # charge.max(), without the reduction's overhead
    if pending:
        q_stop = (veh.battery.initial_soc - pending[-1].soc) * cap
        if q_max >= q_stop - 1e-9 * cap:
            candidates.append(
                (
                    _time_at_charge(veh, s, st, seg, q_stop, t, v_target, grade),
                    "lowest SOC threshold",
                )
            )
    soc0 = veh.battery.initial_soc
    if not pending or pending[-1].soc > 0.0:
        # an empty pack ends any run, whatever else its stop asks for (SOC never goes below 0)
        q_empty = soc0 * cap
        if q_max >= q_empty - 1e-9 * cap:
            candidates.append(
                (
                    _time_at_charge(veh, s, st, seg, q_empty, t, v_target, grade),
                    "battery empty (SOC 0)",
                )
            )
    if seg.distance[-1] >= s.max_distance_m:
        candidates.append(
            (
                _time_at_distance(seg, st.d, s.max_distance_m),
                f"distance {s.max_distance_m / 1000:g} km",
            )
        )
    if seg.t1[-1] >= s.max_time_s:
        candidates.append((s.max_time_s, f"time {s.max_time_s:g} s"))
    if not candidates:
        return seg, False, ""
    t_cut, reason = min(candidates)
    if t_cut >= seg.t1[-1] - 1e-12 and reason != "lowest SOC threshold":
        return seg, True, reason
    cut = _truncate_segment(veh, s, st, seg, t_cut, t, v_target, grade)
    return cut, reason != "lowest SOC threshold", reason


def _time_at_charge(
    veh: Vehicle,
    s: RunSettings,
    st: _State,
    seg: _Segment,
    q_target: float,
    t: Array,
    v_target: Array,
    grade: Array | None,
) -> float:
    """Absolute time at which the drawn charge first reaches ``q_target`` inside ``seg``.

    Current is constant inside a step, so charge is linear there; a split step
    has its own (slightly different) current, so the cut is solved for:
    :func:`_follow_cut_time` under ``follow``, :func:`_split_cut_time` otherwise.
    """
    cum = seg.charge
    j = int(np.flatnonzero(cum >= q_target - 1e-12)[0])
    q_before = st.q if j == 0 else float(cum[j - 1])
    if s.trace_miss == "follow":
        return _follow_cut_time(veh, st, seg, j, q_before, q_target, t, v_target)
    return _split_cut_time(veh, st, seg, j, q_target - q_before)


def _step_slope(st: _State, seg: _Segment, j: int) -> float:
    """The slope of step ``j`` of ``seg`` [%] (the grade column's plus the set slope)."""
    sl = _segment_slope(st, seg.grade)
    return float(sl) if np.ndim(sl) == 0 else float(np.asarray(sl)[j])


def _step_current_a(
    veh: Vehicle,
    v0: float,
    v1: float,
    dt: float,
    slope: float,
    p: StepParams,
    ext: Array | None = None,
    q0: float = 0.0,
    debt0: float = -1.0,
) -> float:
    """The battery current of one step ``v0 -> v1`` over ``dt`` [A] (``q0`` drawn before it, ``debt0`` unpaid)."""
    kk, *_ = run_steps(
        veh,
        np.array([v0]),
        np.array([v1]),
        np.array([dt]),
        slope,
        p.payload_kg,
        p.auxiliary_w,
        ext=ext,
        q0=q0,
        debt0=debt0,
    )
    return float(kk["battery_current_a"][0])


def _follow_cut_time(
    veh: Vehicle,
    st: _State,
    seg: _Segment,
    j: int,
    q_before: float,
    q_target: float,
    t: Array,
    v_target: Array,
) -> float:
    """The cut time inside step ``j`` under ``follow`` [s]: where the split step's charge reaches ``q_target``.

    The split step's end speed comes from the follow logic, and the charge at
    the cut is not linear in the cut time: find the root of the very cut
    :func:`_apply_limits` commits (Illinois false position, bracketed by the
    step's start and end, starting from the linear estimate).
    """
    cum = seg.charge
    t0 = float(seg.t0[j])
    dt = float(seg.t1[j] - seg.t0[j])
    current = float(seg.k["battery_current_a"][j])
    tau = min(max((q_target - q_before) / current, 0.0), dt) if current > 0 else dt
    v_start = float(seg.v0[j])
    slope_j = _step_slope(st, seg, j)
    ext_j = _ext_step(_ext(seg.grade), j)
    p = st.params

    def excess(x: float) -> float:
        # the last step of _truncate_segment(t0 + x): what _follow does for one step
        target = float(np.interp(t0 + x, t, v_target))
        v_end = _best_reachable(veh, v_start, target, max(x, 1e-12), slope_j, p, ext_j, q_before)
        current_x = _step_current_a(veh, v_start, v_end, max(x, 1e-12), slope_j, p, ext_j, q_before)
        return q_before + current_x * x - q_target

    lo, hi = 0.0, dt
    g_lo, g_hi = q_before - q_target, float(cum[j]) - q_target
    tol = 1e-11 * veh.battery.capacity_c
    side = 0
    x = tau
    for _ in range(100):
        g = excess(x)
        if abs(g) <= tol or hi - lo <= 1e-15 * max(1.0, dt):
            break
        if g < 0:
            lo, g_lo = x, g
            if side < 0:
                g_hi *= 0.5
            side = -1
        else:
            hi, g_hi = x, g
            if side > 0:
                g_lo *= 0.5
            side = 1
        x = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
    return t0 + x


def _split_cut_time(veh: Vehicle, st: _State, seg: _Segment, j: int, need: float) -> float:
    """The cut time inside step ``j`` under ``ignore`` [s]: where the sub-step has drawn ``need`` [C].

    The sub-step ``[t0, t0 + tau]`` has its own current (its own mean speed):
    solve ``q(tau) = I(tau) tau = need`` by bisection. A fixed-point iteration
    ``tau = need / I(tau)`` does not converge where ``I`` grows with ``tau``
    (from standstill ``I`` is proportional to ``tau`` and the iteration swaps
    between two values); the bracket's upper end is returned, so the cut step
    always reaches the threshold.
    """
    t0 = float(seg.t0[j])
    if need <= 0.0:
        return t0
    dt = float(seg.t1[j] - seg.t0[j])
    v0 = float(seg.v0[j])
    v1 = float(seg.v1[j])
    slope = _step_slope(st, seg, j)
    ext_j = _ext_step(_ext(seg.grade), j)
    q_before = st.q if j == 0 else float(seg.charge[j - 1])
    debt = _debt_before(st, seg, j)
    p = st.params

    def charge(x: float) -> float:  # charge drawn over the sub-step [t0, t0 + x] [C]
        v_x = v0 + (v1 - v0) * x / dt
        h = max(x, 1e-12)
        return _step_current_a(veh, v0, v_x, h, slope, p, ext_j, q_before, debt) * x

    lo, hi = 0.0, dt  # charge(lo) = 0 < need <= charge(hi): the whole step reaches it
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:  # the bracket is one float wide
            break
        if charge(mid) >= need:
            hi = mid
        else:
            lo = mid
    return t0 + hi


def _apply(st: _State, e: ScheduledEvent, events: EventLog, veh: Vehicle) -> None:
    """Apply a scheduled event's loads from now on, and log it.

    A payload that changes while the car moves enters (or leaves) at its speed:
    its kinetic energy, ``lambda dm v^2 / 2`` [J] (eq. 5's inertia factor), is
    not drawn from the pack, and later braking can recuperate it. The event is
    then logged as a warning with that energy, which the run's warnings repeat.
    """
    old = st.params
    st.params = StepParams(**{**old.__dict__, **e.set})
    what = ", ".join(f"{k} = {v:g}" for k, v in e.set.items())
    level, note = "INFO", ""
    dm = st.params.payload_kg - old.payload_kg
    v = st.v_actual or 0.0
    if dm != 0.0 and v > 0.0:
        ch = veh.chassis
        lam = ch.rotating_mass_factor if ch.rotating_mass_in_inertia else 1.0
        level = "WARN"
        note = (
            f" while moving at {v * 3.6:.1f} km/h: the payload's kinetic energy "
            f"({0.5 * lam * dm * v * v / 1000.0:+.1f} kJ, lambda dm v^2 / 2) is not drawn from "
            "the pack; schedule a payload change where the car stands"
        )
    events.append(
        Event(
            st.t, st.d, st.soc, "scheduled", level, f"{e.label or 'scheduled event'}: {what}{note}"
        )
    )


def _commit(
    veh: Vehicle,
    s: RunSettings,
    st: _State,
    seg: _Segment,
    acc: _Acc,
    totals: dict[str, float],
    events: EventLog,
    pending: list[Threshold],
    flags: dict[str, int],
    lap: int,
    prev: NDArray[np.bool_],
    v_top: float,
) -> bool:
    """Add a computed segment to the run: states, series, events. True when the last threshold was crossed.

    Cumulative energies come from :func:`evsim.sim.kernel.accumulate` (the
    segment's ``cum`` and ``sums``); the cell's from ``U_B0 * I``,
    independently of the loss kinds (the balance test compares the two).
    State events are located inside their steps, from the run's state at the
    segment's start, before it is advanced.
    """
    if seg.n == 0:
        return False
    had_pending = bool(pending)
    for kind, x in zip(ENERGY_KINDS, seg.sums.tolist(), strict=False):  # its first N_KINDS rows
        totals[kind] += x
    vt1 = seg.v_target1
    deficit = vt1 - seg.v1
    if pending:
        _cross_thresholds(veh, st, seg, pending, events, lap)
    _mode_and_limit_events(s, st, seg, events, flags, prev, v_top)
    if s.trace_miss == "follow":
        _track_trace_miss(s, st, seg, events, deficit)
    # vt1.max(), without the reduction's overhead
    st.v_target_max = max(st.v_target_max, float(vt1[vt1.argmax()]))
    if acc.keep:
        acc.add(_series_columns(seg, lap, deficit))
    _advance(st, seg)
    return had_pending and not pending


#: A SOC below 0 by at most this much is the round-off of locating SOC 0 (eq. 14's
#: soc0 - Q / Q_N at the cut), not charge the pack gave: it is reported as 0.
SOC_ROUND_OFF = 1e-9


def _no_round_off_below_empty(soc: Array) -> Array:
    """``soc`` with values in ``[-SOC_ROUND_OFF, 0)`` set to 0 (an empty pack never holds less)."""
    low = (soc < 0.0) & (soc >= -SOC_ROUND_OFF)
    if not low.any():
        return soc
    out = np.array(soc, dtype=np.float64, copy=True)
    out[low] = 0.0
    return out


def _reached_here(
    veh: Vehicle, st: _State, pending: list[Threshold], events: EventLog, lap: int
) -> None:
    """Record every pending threshold as reached at the run's present state and clear them.

    The state takes the lowest one's SOC and the charge to it (eq. 14), which the
    present state is within the engine's time resolution of.
    """
    if not pending:
        return
    ba = veh.battery
    st.q = max(st.q, (ba.initial_soc - pending[-1].soc) * ba.capacity_c)
    st.soc = pending[-1].soc
    for thr in pending:
        thr.time_s, thr.distance_m, thr.lap = st.t, st.d, lap + 1
        events.append(
            Event(
                st.t,
                st.d,
                thr.soc,
                "soc_threshold",
                "WARN",
                f"SOC reached {thr.soc:g} (range {thr.label} %) after {st.d / 1000:.3f} km",
            )
        )
    pending.clear()


def _cross_thresholds(
    veh: Vehicle,
    st: _State,
    seg: _Segment,
    pending: list[Threshold],
    events: EventLog,
    lap: int,
) -> None:
    """Record the SOC thresholds ``seg`` crosses (time, distance, lap) and remove them from ``pending``.

    Current is constant inside a step, so the crossing time is linear in the
    charge; the distance follows from the step's constant acceleration.
    """
    k, q, d = seg.k, seg.charge, seg.distance
    dt = k["dt_s"]
    cap = veh.battery.capacity_c
    soc0 = veh.battery.initial_soc
    for thr in pending[:]:
        q_thr = (soc0 - thr.soc) * cap
        hit = np.flatnonzero(q >= q_thr - 1e-9 * cap)
        if hit.size:
            j = int(hit[0])
            qb = st.q if j == 0 else float(q[j - 1])
            cur = float(k["battery_current_a"][j])
            tau = (q_thr - qb) / cur if cur > 0 else float(dt[j])
            tau = min(max(tau, 0.0), float(dt[j]))
            tt = float(seg.t0[j]) + tau
            v0, v1 = float(seg.v0[j]), float(seg.v1[j])
            a = (v1 - v0) / float(dt[j])
            dd = (st.d if j == 0 else float(d[j - 1])) + v0 * tau + 0.5 * a * tau * tau
            thr.time_s, thr.distance_m, thr.lap = tt, dd, lap + 1
            events.append(
                Event(
                    tt,
                    dd,
                    thr.soc,
                    "soc_threshold",
                    "WARN",
                    f"SOC reached {thr.soc:g} (range {thr.label} %) after {dd / 1000:.3f} km",
                )
            )
            pending.remove(thr)


def _mode_and_limit_events(
    s: RunSettings,
    st: _State,
    seg: _Segment,
    events: EventLog,
    flags: dict[str, int],
    prev: NDArray[np.bool_],
    v_top: float,
) -> None:
    """Mode changes and limit stretches of ``seg`` (:func:`evsim.sim.kernel.segment_events`), and the flag counts.

    ``prev`` holds each limit flag at the end of the last segment and is
    carried over; so is the last mode (in ``st``).
    """
    k = seg.k
    values, codes, counts = _compiled.segment_events_unchecked(
        seg.floats,
        seg.flags,
        k["mode"],
        _plain(seg.t0),
        _plain(seg.t1),
        seg.v0,
        seg.v1,
        _plain(seg.v_target1),
        float(seg.t0[0]),
        st.d,
        st.soc,
        seg.distance,
        seg.soc,
        -1 if st.last_mode is None else st.last_mode,
        prev,
        v_top,
        s.record_mode_events,
    )
    st.last_mode = int(k["mode"][-1])
    for key, c in zip(_FLAG_COUNTS, counts.tolist(), strict=False):
        flags[key] += c
    if codes.size:
        ignored = " [trace miss: ignored]" if s.trace_miss == "ignore" else ""
        events.add_coded(values, codes, ignored, v_top)


def _state_at(st: _State, seg: _Segment, tt: float) -> tuple[float, float]:
    """The run's distance [m] and SOC at time ``tt`` inside ``seg`` (linear between step ends)."""
    t_all = np.concatenate([[float(seg.t0[0])], seg.t1])
    d_all = np.concatenate([[st.d], seg.distance])
    soc_all = np.concatenate([[st.soc], seg.soc])
    return float(np.interp(tt, t_all, d_all)), float(np.interp(tt, t_all, soc_all))


def _track_trace_miss(
    s: RunSettings, st: _State, seg: _Segment, events: EventLog, deficit: Array
) -> None:
    """The ``follow`` policy's trace-miss stretches: their events, the largest deficit, time out of tolerance."""
    dt = seg.k["dt_s"]
    miss = deficit > 1e-9
    was = st.follow_deficit_open
    m_all = np.concatenate([[was], miss])
    for j in np.flatnonzero(~m_all[:-1] & m_all[1:]):
        tt = float(seg.t0[j])
        dd, ss = _state_at(st, seg, tt)
        events.append(
            Event(
                tt,
                dd,
                ss,
                "trace_miss",
                "WARN",
                f"falls behind the trace at {seg.v_target0[j] * 3.6:.1f} km/h",
            )
        )
    for j in np.flatnonzero(m_all[:-1] & ~m_all[1:]):
        tt = float(seg.t1[j])
        dd, ss = _state_at(st, seg, tt)
        events.append(Event(tt, dd, ss, "trace_miss_end", "INFO", "back on the trace"))
    st.follow_deficit_open = bool(miss[-1])
    st.max_deficit = max(st.max_deficit, float(deficit.max()))
    st.t_out_tol += float(dt[deficit > s.tolerance_mps].sum())


def _series_columns(seg: _Segment, lap: int, deficit: Array) -> dict[str, Array]:
    """The rows ``seg`` adds to the run's series: targets, states at each step's end, the kernel's columns."""
    cum = seg.cum
    laps = np.empty(seg.n, dtype=np.int32)  # np.full's array, without its overhead
    laps.fill(lap + 1)
    cols: dict[str, Array] = {
        "time_s": seg.t1.copy(),
        "lap": laps,
        "speed_target_mps": seg.v_target1.copy(),
        "speed_mps": seg.v1.copy(),
        "speed_deficit_mps": deficit,
        "distance_m": seg.distance,
        "distance_target_m": seg.target_distance,
    }
    cols.update(seg.k)  # the kernel's arrays are fresh: no copies needed
    cols["charge_drawn_c"] = seg.charge
    cols["soc"] = seg.soc
    names, rows = _cum_columns()
    cols.update(zip(names, map(cum.__getitem__, rows), strict=True))
    return cols


@functools.cache
def _cum_columns() -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The series' energy columns and their rows of evsim.sim.kernel.accumulate's ``cum``."""
    k = compiled_kernels()
    names = ("energy_terminal_j", "energy_cell_j", "energy_recovered_j", "energy_traction_j")
    rows = (k.CUM_TERMINAL, k.CUM_CELL, k.CUM_RECOVERED, k.CUM_TRACTION)
    return (
        (*names, *(f"energy_{kind}_j" for kind in ENERGY_KINDS)),
        (*rows, *range(len(ENERGY_KINDS))),
    )


def _debt_before(st: _State, seg: _Segment, j: int) -> float:
    """The unpaid energy [J] before step ``j`` of ``seg`` (after it for ``j = seg.n``), as the kernel keeps it.

    It starts from the segment's (``st.debt``), grows by the unmet energy of
    each step (negative where recuperation pays it back) and is written off at
    each step that ends at standstill; negative (none kept) stays so.
    """
    if st.debt < 0.0 or j <= 0:
        return st.debt
    unmet = seg.k["battery_unmet_w"][:j]
    if st.debt == 0.0 and not np.count_nonzero(unmet):  # not unmet.any(), without its overhead
        return 0.0
    still = np.flatnonzero(seg.v1[:j] <= 0.0)
    start = int(still[-1]) + 1 if still.size else 0
    base = 0.0 if still.size else st.debt
    dt = (seg.t1 - seg.t0)[start:j]
    return max(base + float(np.sum(unmet[start:] * dt)), 0.0)


def _advance(st: _State, seg: _Segment) -> None:
    """Move the run's state to the end of ``seg``."""
    k = _compiled
    last = seg.cum[:, -1].tolist()
    st.t = float(seg.t1[-1])
    st.d = last[k.CUM_DISTANCE]
    st.d_target = last[k.CUM_TARGET_DISTANCE]
    st.q = last[k.CUM_CHARGE]
    st.soc = last[k.CUM_SOC]
    st.debt = _debt_before(st, seg, seg.n)
    cum = st.cum
    for kind, x in zip(ENERGY_KINDS, last, strict=False):  # its first N_KINDS rows
        cum[kind] = x
    st.e_terminal = last[k.CUM_TERMINAL]
    st.e_cell = last[k.CUM_CELL]
    st.e_recovered = last[k.CUM_RECOVERED]
    st.e_traction = last[k.CUM_TRACTION]
    st.steps += seg.n
    st.v_actual = float(seg.v1[-1])


_TRANSITIONS = [[f"{a} -> {b}" for b in MODE_NAMES] for a in MODE_NAMES]

_LIMIT_FLAGS = (
    ("over_torque", "WARN", "torque envelope exceeded", "torque back within the envelope"),
    (
        "over_speed",
        "WARN",
        "motor speed limit (top speed) exceeded",
        "speed back within the motor's limit",
    ),
    (
        "over_battery",
        "ERROR",
        "battery power limit U_B0^2/(4 R) reached",
        "battery power back within its limit",
    ),
    (
        "outside_map",
        "WARN",
        "operating point outside the motor map (edge value used)",
        "operating point back inside the map",
    ),
    (
        "full_pack",
        "WARN",
        "pack full (SOC at its upper limit): recuperation curtailed, the friction brakes take it",
        "pack below its upper SOC limit again",
    ),
    (
        "charge_limited",
        "WARN",
        "battery charge limit reached: recuperation curtailed, the friction brakes take it",
        "charging back within the battery's limit",
    ),
)
#: the run's step counts of each flag, in the order of segment_events' counts
_FLAG_COUNTS = ("limited_steps", *(f"{name}_steps" for name, *_ in _LIMIT_FLAGS))
