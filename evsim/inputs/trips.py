"""Logged trips: measured columns, the grade from a GPS elevation, gaps, measured totals.

A logged trip is a drive-cycle CSV (:mod:`evsim.inputs.cycles` reads it) that
carries, besides ``time_s``, a speed and optionally ``elevation_m`` or
``grade_pct``, any of the measured columns of :data:`MEASURED_COLUMNS` (the
columns of ``cycles/measured/tum_i3/``, a BMW i3 logged from its CAN bus).
This module holds what is particular to such logs, as plain functions of
arrays, so that the reader can call them without an import cycle:

* :func:`grade_from_gps_elevation`: a road grade from a noisy, stepped GPS
  elevation (the filter and why it is built so are in its docstring);
* :func:`find_gaps`: stretches without samples longer than :data:`MAX_GAP_S`;
* :class:`MeasuredLog`: the measured columns over time, kept with the cycle
  for the physics that will consume them (battery and ambient temperature,
  heater and air-conditioning power, ...);
* :func:`measured_totals`: the trip's pack energy, charge, SOC and distance
  from the measurements, the references a simulated trip is compared with.

Everything is SI inside except the columns' own units (``_pct``, ``_c``,
``_kmh``), which the column names carry.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from evsim.errors import CycleError

__all__ = [
    "ELEVATION_AVERAGE_M",
    "ELEVATION_GRID_M",
    "ELEVATION_MAX_GRID_POINTS",
    "ELEVATION_MEDIAN_M",
    "ELEVATION_RANGE_M",
    "ELEVATION_STEP_GRADE",
    "ELEVATION_STEP_M",
    "MAX_GAP_S",
    "MAX_ROAD_GRADE_PCT",
    "MEASURED_COLUMNS",
    "Gap",
    "GpsGrade",
    "MeasuredLog",
    "elevation_summary",
    "find_gaps",
    "grade_from_gps_elevation",
    "measured_totals",
]

#: Longest spacing of two consecutive samples that counts as continuous logging [s].
#: The trips are logged at 1 Hz; a few lost samples (up to 4 in a row) are
#: ordinary CAN-logger behaviour and are bridged by the linear interpolation
#: every cycle gets, but a longer hole is reported: each spacing above this
#: limit becomes a ``data_gap`` event of the run (time, duration) in
#: ``results.json`` and a warning of the run (summarised when there are many, see
#: :func:`evsim.runs.results.gap_warnings`). The input is still linear across the
#: gap (the simulation and the measured integrals both bridge it), so the event
#: says where the comparison rests on a straight line rather than on data.
MAX_GAP_S = 5.0

#: The measured columns a logged trip may carry: name -> (unit, meaning,
#: lowest valid value, highest valid value). Empty cells are missing samples
#: (counted per column, see :attr:`MeasuredLog.missing`); ``nan`` written out
#: is an error, as in every evsim CSV. Current and power are positive when the
#: pack discharges. The ranges hold what a road vehicle's logger can measure,
#: wide of the TUM trips' extremes (323-395 V, -140 to 399 A, -51 to 131 kW,
#: -3.5 to 33 °C ambient, 4 to 28 °C pack, 0 to 40 kW heater, -170 to 2760 W
#: compressor): a value beyond them is an input error, not a number to price
#: (a current of 1e308 A overflowed the measured energy to inf; an ambient of
#: -250 °C tripled the simulated energy through the air density and the tyres'
#: temperature law). The temperatures are those a vehicle file accepts
#: (``environment.ambient_temperature_c``, ``battery.temperature_c``), the
#: powers those of its tables (``battery.charge_limit`` 1e7 W,
#: ``auxiliary.hvac_model`` 1e5 W). A negative heater or compressor power
#: (a sensor offset) is read as 0.
MEASURED_COLUMNS: Mapping[str, tuple[str, str, float, float]] = MappingProxyType(
    {
        "battery_voltage_v": ("V", "pack terminal voltage", 0.0, 2000.0),
        "battery_current_a": ("A", "pack current, positive = discharge", -1e4, 1e4),
        "battery_power_mean_w": (
            "W",
            "mean pack power U*I over [t, t + 1 s), positive = discharge",
            -1e7,
            1e7,
        ),
        "soc_pct": ("%", "the battery management system's state of charge", 0.0, 100.0),
        "displayed_soc_pct": ("%", "the SOC the driver sees", 0.0, 100.0),
        "battery_temperature_c": ("°C", "pack temperature", -60.0, 100.0),
        "ambient_temperature_c": ("°C", "outside air temperature", -60.0, 60.0),
        "heating_power_w": ("W", "cabin heater electric power", -1e5, 1e5),
        "aircon_power_w": ("W", "air-conditioning compressor electric power", -1e5, 1e5),
        "motor_torque_nm": ("N m", "motor torque", -math.inf, math.inf),
        "throttle_pct": ("%", "accelerator pedal", -math.inf, math.inf),
    }
)

#: Range of a logged trip's GPS ``elevation_m`` [m]: from below the lowest road
#: (the Dead Sea shore, -430 m) to above the highest point on Earth (8849 m).
#: Beyond it a sample is no elevation (1e300 m overflowed the step filter into
#: a NaN grade), and an input error names its row.
ELEVATION_RANGE_M = (-500.0, 9000.0)

# --------------------------------------------------------------------------- GPS elevation filter

#: Spacing of the distance grid the elevation is filtered on [m].
ELEVATION_GRID_M = 5.0
#: Most points of that grid: 10,000 km of driving (a long day's log is some 1,000 km), so
#: the filter's arrays stay within some 100 MB; a longer log is refused.
ELEVATION_MAX_GRID_POINTS = 2_000_000
#: Span of the running median over distance [m] (21 grid points).
ELEVATION_MEDIAN_M = 100.0
#: Span of the running mean over distance after the median [m] (41 grid points).
ELEVATION_AVERAGE_M = 200.0
#: An elevation change between two samples larger than ``ELEVATION_STEP_M +
#: ELEVATION_STEP_GRADE * ds`` is a GPS level step, not road [m].
ELEVATION_STEP_M = 2.0
#: Slope allowance of the step test (30 %: more than any road) [-].
ELEVATION_STEP_GRADE = 0.30
#: The filtered grade is clipped to +-this value [%].
MAX_ROAD_GRADE_PCT = 15.0


@dataclass(frozen=True)
class GpsGrade:
    """What :func:`grade_from_gps_elevation` gives.

    Attributes
    ----------
    grade_pct : numpy.ndarray
        Grade per sample [%], the grade of the interval that starts at the
        sample (the last sample copies the one before), as every cycle holds it.
    elevation_m : numpy.ndarray
        The filtered elevation at each sample [m] (steps removed, smoothed).
    steps : tuple of int
        0-based sample indices ``i`` whose increment ``h[i+1] - h[i]`` was
        taken as a GPS level step and removed.
    clipped : int
        Number of intervals whose filtered grade exceeded
        :data:`MAX_ROAD_GRADE_PCT` and was clipped.
    """

    grade_pct: np.ndarray
    elevation_m: np.ndarray
    steps: tuple[int, ...]
    clipped: int


def grade_from_gps_elevation(
    time_s: np.ndarray,
    speed_mps: np.ndarray,
    elevation_m: np.ndarray,
    *,
    file: str | Path | None = None,
) -> GpsGrade:
    """Road grade [%] from a logged GPS elevation: steps removed, smoothed over distance.

    A GPS elevation is noisy, jumps when the receiver changes its fix, and
    wanders while the car stands still; the logs in ``cycles/measured/`` are
    moreover interpolated linearly *in time* between sparse fixes, so the
    elevation keeps changing at standstill and crawling speeds. Differencing
    it sample by sample (``100 dh / ds``) gives grades of hundreds or
    thousands of per cent wherever ``ds`` is small (the raw TripA26 reaches
    7920 %). The road's elevation is a function of the distance driven, not
    of time, so the filter works on distance:

    1. Distance ``s_i`` [m], the trapezoidal integral of the speed.
    2. Steps: an increment ``|h_(i+1) - h_i| > 2 m + 0.30 ds_i`` (a rise
       steeper than 30 % plus 2 m of slack for noise, which no road has) that
       persists (the medians of the 5 samples on either side, the jump's own
       two left out, differ in its direction by that allowance and by half the
       jump, :func:`_persists`) is a GPS level step. It is removed: every later sample is shifted by it. (TripB02 has
       one: 27.6 m within 5 m of driving.)
    3. One elevation per distance: the samples logged while the car stands
       still share one ``s``; their median is the elevation there.
    4. Resampled linearly onto a uniform grid of :data:`ELEVATION_GRID_M` (5 m),
       of at most :data:`ELEVATION_MAX_GRID_POINTS` points (10,000 km): a
       longer log is refused (its grid would take gigabytes: a 101-row file of
       hour-long steps at 400 km/h took 1.6 GB).
    5. A running median over :data:`ELEVATION_MEDIAN_M` (100 m): removes
       spikes and short excursions (up to about 50 m long) without smearing
       them, which a mean would.
    6. A running mean over :data:`ELEVATION_AVERAGE_M` (200 m): smooths the
       remaining noise and the corners of the time-interpolated profile. Road
       grades change over hundreds of metres (vertical curves of main roads
       have lengths of that order), so 200 m keeps real climbs while a grade
       from the 0.1 m resolution of the log is no longer dominated by
       rounding. On the 20 development trips it keeps the total climb and
       descent within 0.5 m of the raw log's (the raw profile is already
       monotone between fixes; TripB02 apart, whose 27.6 m step goes) and
       brings the largest grade from up to 7920 % to at most 4.6 %. Both windows are mirrored at the ends (odd reflection), which
       keeps a linear trend exact there, so the trip's net elevation change
       is kept.
    7. The grade of each moving interval is ``100 (H(s_(i+1)) - H(s_i)) /
       ds_i`` of the filtered profile ``H``, so that the grade integrates back
       to ``H`` exactly (the potential energy the simulation sees is that of
       ``H``); at standstill (``ds_i = 0``) it is the profile's slope there.
       It is clipped to +-:data:`MAX_ROAD_GRADE_PCT` (15 %, steeper than all
       but short stretches of minor roads), a guard that does not act on the
       development trips.

    Parameters
    ----------
    time_s : numpy.ndarray
        Sample times [s], increasing.
    speed_mps : numpy.ndarray
        Speed at each sample [m/s], >= 0.
    elevation_m : numpy.ndarray
        GPS elevation at each sample [m]; NaN marks a missing sample (left out;
        the profile is interpolated over distance across it).
    file : str or Path, optional
        The log's file, named by the error a log too long to filter raises.

    Returns
    -------
    GpsGrade
        The grade per sample, the filtered elevation, the removed steps and
        the number of clipped intervals. A trip without two valid elevation
        samples, or that never moves, gets grade 0 everywhere.
    """
    t = np.asarray(time_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    h_all = np.asarray(elevation_m, dtype=np.float64)
    ds = 0.5 * (v[1:] + v[:-1]) * np.diff(t)
    s = np.concatenate(([0.0], np.cumsum(ds)))
    valid = np.isfinite(h_all)
    if valid.sum() < 2 or s[-1] <= 0.0:
        h0 = float(h_all[valid][0]) if valid.any() else math.nan
        return GpsGrade(np.zeros(t.size), np.full(t.size, h0), (), 0)
    idx = np.flatnonzero(valid)
    s_v, h_v = s[idx], h_all[idx]
    # 2. steps between consecutive valid samples
    dh = np.diff(h_v)
    ds_v = np.diff(s_v)
    is_step = np.abs(dh) > ELEVATION_STEP_M + ELEVATION_STEP_GRADE * ds_v
    is_step &= _persists(s_v, h_v, is_step)
    h_v = h_v - np.concatenate(([0.0], np.cumsum(np.where(is_step, dh, 0.0))))
    steps = tuple(int(idx[k]) for k in np.flatnonzero(is_step))
    # 3. one elevation per distance (s is non-decreasing: equal values are consecutive)
    s_u, first, count = np.unique(s_v, return_index=True, return_counts=True)
    h_u = h_v[first].copy()
    for j in np.flatnonzero(count > 1):
        h_u[j] = np.median(h_v[first[j] : first[j] + count[j]])
    # 4. uniform distance grid (from the first valid sample's distance to the last)
    n = max(2, math.ceil((s_u[-1] - s_u[0]) / ELEVATION_GRID_M) + 1)
    if n > ELEVATION_MAX_GRID_POINTS:
        raise CycleError(
            f"the GPS elevation spans {(s_u[-1] - s_u[0]) / 1000:,.0f} km of driving; it is "
            f"filtered on a {ELEVATION_GRID_M:g} m grid of at most "
            f"{ELEVATION_MAX_GRID_POINTS:,} points",
            file=file,
            key="column elevation_m",
            expected=f"a logged trip of at most "
            f"{ELEVATION_MAX_GRID_POINTS * ELEVATION_GRID_M / 1000:,.0f} km (split the log), "
            "or a file without its elevation_m column",
        )
    grid = np.linspace(s_u[0], s_u[-1], n)
    h_g = np.interp(grid, s_u, h_u) if s_u.size > 1 else np.full(n, h_u[0])
    # 5.-6. running median, then running mean, mirrored at the ends
    h_f = _running(h_g, _points(ELEVATION_MEDIAN_M), np.median)
    h_f = _running(h_f, _points(ELEVATION_AVERAGE_M), np.mean)
    # 7. grade of each interval from the filtered profile
    big_h = np.interp(s, grid, h_f)
    interval = np.zeros(ds.size)
    moving = ds > 0.0
    np.divide(100.0 * np.diff(big_h), ds, out=interval, where=moving)
    if not moving.all():
        slope = 100.0 * np.gradient(h_f, grid) if grid[-1] > grid[0] else np.zeros(n)
        interval[~moving] = np.interp(s[:-1][~moving], grid, slope)
    clipped = int(np.count_nonzero(np.abs(interval) > MAX_ROAD_GRADE_PCT))
    interval = np.clip(interval, -MAX_ROAD_GRADE_PCT, MAX_ROAD_GRADE_PCT)
    return GpsGrade(np.append(interval, interval[-1]), big_h, steps, clipped)


#: Samples on each side of a candidate step whose medians must differ by a step too.
ELEVATION_STEP_SAMPLES = 5


def _persists(s: np.ndarray, h: np.ndarray, candidate: np.ndarray) -> np.ndarray:
    """Which candidate steps ``h[i] -> h[i+1]`` persist: a level step, not noise.

    A receiver that changes its fix shifts every later sample: the median of the
    :data:`ELEVATION_STEP_SAMPLES` samples after the jump (from ``h[i+2]``)
    differs from that of the ones before it (up to ``h[i-1]``) in the jump's
    direction, by the step test's allowance and by half the jump at least. The
    jump's own two samples are left out of the medians, which noise would
    otherwise pull its way. Noise does not persist: a phone's 3 m of scatter at
    1 Hz passed the two-sample test on one interval in nine, and removing each
    such "step" shifted the rest of the trip by a random amount (a probe's 32 km
    log: 165 steps, its net rise of 320 m read as 264 m).
    """
    out = np.zeros(candidate.size, dtype=bool)
    n, k = h.size, ELEVATION_STEP_SAMPLES
    for i in np.flatnonzero(candidate):
        before = h[max(i - k, 0) : i] if i > 0 else h[:1]
        after = h[i + 2 : i + 2 + k] if i + 2 < n else h[n - 1 :]
        dh = float(h[i + 1] - h[i])
        jump = float(np.median(after) - np.median(before))
        allowance = ELEVATION_STEP_M + ELEVATION_STEP_GRADE * float(s[i + 1] - s[i])
        out[i] = jump * dh > 0.0 and abs(jump) > max(allowance, 0.5 * abs(dh)) + _NOISE_SIGMAS * (
            _scatter(before, after)
        )
    return out


#: A persisting jump must also exceed this many standard deviations of the difference of
#: two 5-sample medians of the local noise (4 sigma: about 1 in 30,000 by chance).
_NOISE_SIGMAS = 4.0


def _scatter(before: np.ndarray, after: np.ndarray) -> float:
    """Standard deviation of the difference of the two windows' medians from their noise [m].

    The noise of a sample is read off the differences of neighbours inside each window
    (robustly: 1.4826 times their median absolute deviation, over sqrt(2)); a median of m
    samples scatters by about 1.25 sigma / sqrt(m). 0 for a log without scatter (the
    development trips' profiles, interpolated between fixes at 0.1 m).
    """
    d = np.concatenate([np.diff(before), np.diff(after)])
    if d.size < 2:
        return 0.0
    sigma = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    m = max(min(before.size, after.size), 1)
    return math.sqrt(2.0) * 1.25 * sigma / math.sqrt(m)


def _points(span_m: float) -> int:
    """Odd number of grid points that spans ``span_m`` (21 for 100 m at 5 m)."""
    return 2 * round(span_m / ELEVATION_GRID_M / 2.0) + 1


#: Windows the running filters reduce at once: bounds their working copy (np.median
#: partitions a copy of the windows) to some 20 MB, whatever the log's length.
_RUNNING_CHUNK = 65_536


def _running(x: np.ndarray, k: int, reduce: object) -> np.ndarray:
    """Centred running ``reduce`` (np.median or np.mean) over ``k`` points, odd reflection at the ends."""
    if k <= 1 or x.size < 2:
        return x.copy()
    padded = np.pad(x, k // 2, mode="reflect", reflect_type="odd")
    windows = sliding_window_view(padded, k)
    out = np.empty(x.size)
    for a in range(0, x.size, _RUNNING_CHUNK):  # each window reduced alone: chunks change nothing
        out[a : a + _RUNNING_CHUNK] = reduce(windows[a : a + _RUNNING_CHUNK], axis=1)  # type: ignore[operator]
    return out


# --------------------------------------------------------------------------- gaps and the log


@dataclass(frozen=True)
class Gap:
    """A stretch without samples longer than a limit: from ``time_s`` for ``duration_s`` [s].

    ``row`` is the 1-based line of the file's sample that ends the gap, where the
    reader knows it (None for gaps found on bare arrays).
    """

    time_s: float
    duration_s: float
    row: int | None = None


def find_gaps(time_s: np.ndarray, limit_s: float = MAX_GAP_S) -> tuple[Gap, ...]:
    """Every spacing of consecutive samples longer than ``limit_s`` [s], in time order."""
    t = np.asarray(time_s, dtype=np.float64)
    dt = np.diff(t)
    return tuple(Gap(float(t[i]), float(dt[i])) for i in np.flatnonzero(dt > limit_s))


@dataclass(frozen=True, eq=False)
class MeasuredLog:
    """The measured signals of a logged trip, on the log's own time axis.

    Kept with the :class:`~evsim.inputs.cycles.Cycle` the trip is read into
    (``cycle.measured``), unchanged when the cycle is resampled, so that
    the references and the physics that use measured inputs (battery and
    ambient temperature, heater power, ...) read the samples as logged.

    Attributes
    ----------
    time_s : numpy.ndarray
        The log's sample times [s] (the cycle's as read).
    speed_mps : numpy.ndarray
        The logged speed [m/s].
    columns : Mapping[str, numpy.ndarray]
        Each measured column present (a :data:`MEASURED_COLUMNS` name, plus
        the raw ``elevation_m`` when the log has one), NaN where the cell was
        empty. Read-only arrays.
    missing : Mapping[str, int]
        Number of empty cells per column present (0 for a complete column).
    gaps : tuple of Gap
        Stretches without samples longer than :data:`MAX_GAP_S`.
    elevation : GpsGrade or None
        The filtered elevation and grade, when the log has an elevation.
    """

    time_s: np.ndarray
    speed_mps: np.ndarray
    columns: Mapping[str, np.ndarray]
    missing: Mapping[str, int]
    gaps: tuple[Gap, ...] = ()
    elevation: GpsGrade | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        cols = {}
        for name, values in self.columns.items():
            arr = np.array(values, dtype=np.float64, copy=True)
            arr.flags.writeable = False
            cols[name] = arr
        object.__setattr__(self, "columns", MappingProxyType(cols))
        object.__setattr__(self, "missing", MappingProxyType(dict(self.missing)))
        for name in ("time_s", "speed_mps"):
            arr = np.array(getattr(self, name), dtype=np.float64, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def duration_s(self) -> float:
        """Duration of the log [s]: its last sample time."""
        return float(self.time_s[-1])

    def first_valid(self, column: str) -> tuple[float, float] | None:
        """``(time_s, value)`` of the column's first non-empty sample, or None."""
        return self._valid(column, 0)

    def last_valid(self, column: str) -> tuple[float, float] | None:
        """``(time_s, value)`` of the column's last non-empty sample, or None."""
        return self._valid(column, -1)

    def _valid(self, column: str, which: int) -> tuple[float, float] | None:
        values = self.columns.get(column)
        if values is None:
            return None
        ok = np.flatnonzero(np.isfinite(values))
        if not ok.size:
            return None
        i = int(ok[which])
        return float(self.time_s[i]), float(values[i])

    def at(self, column: str, time_s: np.ndarray | float) -> np.ndarray:
        """The column at ``time_s`` [s]: linear between valid samples, held beyond the ends.

        Empty cells are bridged from their valid neighbours. Raises KeyError
        for a column the log does not have; all NaN when it has no valid sample.
        """
        values = self.columns[column]
        ok = np.isfinite(values)
        t = np.asarray(time_s, dtype=np.float64)
        if not ok.any():
            return np.full(t.shape, math.nan)
        return np.interp(t, self.time_s[ok], values[ok])


def measured_totals(log: MeasuredLog, end_s: float | None = None) -> dict[str, float | None]:
    """The trip's totals from its measurements over ``[0, end_s]`` (default the whole log).

    * ``energy_wh``: pack energy at the terminals [Wh], positive = discharged,
      ``int U I dt`` by the trapezoid rule over the logged samples;
    * ``energy_mean_power_wh``: the same from ``battery_power_mean_w``, the
      mean of ``U I`` over each second of the 10 Hz original, held from each
      sample to the next (exact for 1 s spacing);
    * ``charge_ah``: ``int I dt`` [Ah], trapezoid;
    * ``soc_start``, ``soc_end``: the first valid ``soc_pct`` sample and the
      value at ``end_s`` (the last valid one for the whole log), as fractions;
      where the column's valid samples end before ``end_s``, at its last one,
      whose time is ``soc_end_time_s`` (TripB34's SOC ends at 293 s of 733 s:
      a comparison at 733 s set a SOC of 293 s against one of 733 s);
    * ``distance_km``: ``int v dt`` of the logged speed [km], trapezoid.

    Empty cells are bridged linearly from their valid neighbours (their count
    is in :attr:`MeasuredLog.missing`). A total whose columns are absent or
    wholly empty is None.
    """
    t = log.time_s
    end = log.duration_s if end_s is None else min(float(end_s), log.duration_s)

    def series(name: str) -> np.ndarray | None:
        if name not in log.columns or not np.isfinite(log.columns[name]).any():
            return None
        return log.at(name, t)

    def integral(y: np.ndarray | None) -> float | None:
        if y is None:
            return None
        inside = t < end
        tt = np.append(t[inside], end)
        yy = np.append(y[inside], np.interp(end, t, y))
        return float(np.trapezoid(yy, tt))

    u, i = series("battery_voltage_v"), series("battery_current_a")
    p_mean = series("battery_power_mean_w")
    energy = integral(u * i) if u is not None and i is not None else None
    charge = integral(i)
    mean_power_j = None
    if p_mean is not None:
        held = np.clip(np.diff(np.minimum(t, end)), 0.0, None)
        mean_power_j = float(np.sum(p_mean[:-1] * held))
    soc_start = soc_end = soc_end_t = None
    first, last = log.first_valid("soc_pct"), log.last_valid("soc_pct")
    if first is not None and last is not None:
        soc_start = first[1] / 100.0
        soc_end_t = min(end, last[0])
        soc_end = float(log.at("soc_pct", soc_end_t)) / 100.0
    distance = integral(log.speed_mps)
    return {
        "energy_wh": None if energy is None else energy / 3600.0,
        "energy_mean_power_wh": None if mean_power_j is None else mean_power_j / 3600.0,
        "charge_ah": None if charge is None else charge / 3600.0,
        "soc_start": soc_start,
        "soc_end": soc_end,
        "soc_end_time_s": soc_end_t,
        "distance_km": None if distance is None else distance / 1000.0,
        "duration_s": end,
    }


def elevation_summary(log: MeasuredLog) -> dict[str, float | int] | None:
    """Climb and descent of the raw and the filtered elevation [m], steps removed, clipped intervals.

    The climb is the sum of the rises between consecutive (valid) samples,
    the descent the sum of the falls. None for a log without elevation.
    """
    if log.elevation is None or "elevation_m" not in log.columns:
        return None
    raw = log.columns["elevation_m"]
    raw = raw[np.isfinite(raw)]
    filtered = log.elevation.elevation_m
    d_raw, d_f = np.diff(raw), np.diff(filtered[np.isfinite(filtered)])
    return {
        "climb_raw_m": float(d_raw[d_raw > 0].sum()),
        "descent_raw_m": float(-d_raw[d_raw < 0].sum()) + 0.0,
        "climb_filtered_m": float(d_f[d_f > 0].sum()),
        "descent_filtered_m": float(-d_f[d_f < 0].sum()) + 0.0,
        "steps_removed": len(log.elevation.steps),
        "clipped_intervals": log.elevation.clipped,
    }
