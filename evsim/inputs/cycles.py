"""Drive cycles: the bundled library, a strict CSV reader and simple generators.

A drive cycle is a speed trace ``speed_mps(time_s)``, read as piecewise linear
between samples, with an optional road grade per sample. Everything inside is
SI (s, m, m/s); km/h appears only in file columns, names and tables.

User CSV format (see ``cycles/README.md``)::

    # optional comment lines (the first one becomes the description)
    time_s,speed_kmh            <- or speed_mps; optional grade_pct or elevation_m
    0,0
    1,3.5
    ...

A file that also has measured columns (``battery_voltage_v``, ``soc_pct``, ...;
see :data:`evsim.inputs.trips.MEASURED_COLUMNS`) is a *logged trip*: its
measured columns may have empty cells (missing samples), its ``elevation_m`` is
a GPS elevation that is filtered into a grade
(:func:`evsim.inputs.trips.grade_from_gps_elevation`), and the cycle keeps the
measurements as ``Cycle.measured`` (:class:`evsim.inputs.trips.MeasuredLog`).
The bundled logged trips are named ``<set>/<trip>``, e.g. ``tum_i3/TripA03``
(``cycles/measured/<set>/trips/<trip>.csv``).

Every problem raises :class:`evsim.errors.CycleError` with a one-line message
that names the file, the row (the 1-based line number in the file) or column,
the value found and what is valid.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import numbers
import os
import re
import stat
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from itertools import repeat
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from evsim.errors import CycleError, did_you_mean
from evsim.inputs.motor_maps import HEADER as MAP_HEADER
from evsim.inputs.spec import quotable, resolve_path
from evsim.inputs.trips import (
    ELEVATION_RANGE_M,
    MAX_GAP_S,
    MEASURED_COLUMNS,
    Gap,
    MeasuredLog,
    find_gaps,
    grade_from_gps_elevation,
)
from evsim.resources import data_dir

if TYPE_CHECKING:
    import polars

__all__ = [
    "Cycle",
    "bundled_cycle_names",
    "bundled_trip_file",
    "bundled_trip_names",
    "constant_speed",
    "cycle_table",
    "load_bundled",
    "read_cycle_csv",
    "resample",
    "resolve_cycle",
]

# 1 km/h = 1000 m / 3600 s exactly.
_KMH_PER_MPS = 3.6
# A sample counts as standing still below this speed (as in cycles/validate.py) [m/s].
_IDLE_SPEED_MPS = 0.1 / _KMH_PER_MPS
# Largest |grade| accepted [%] (100 % = 45 degrees).
_MAX_GRADE_PCT = 100.0
# Largest CSV file read by default [bytes].
_DEFAULT_MAX_BYTES = 50_000_000
# Largest number of samples a generated or resampled cycle may have (80 MB per array).
_MAX_SAMPLES = 10_000_000
#: Longest time between two samples of a cycle CSV [s]: one hour. Standard cycles
#: are sampled at 1 s and logs at 1-10 s; a step of hours is a typo (a time in the
#: speed column, an exponent) that would otherwise drive far past every stop.
MAX_STEP_S = 3600.0
#: Largest |acceleration| between two samples of a cycle CSV [m/s^2]. A road tyre's
#: grip (friction coefficient ~1.0-1.2, so |a| <= mu * g ~ 12 m/s^2) bounds what any
#: road vehicle can do; 15 m/s^2 (1.5 g) is above every road car's launch and
#: braking. A larger one is a unit or time typo (0-50 km/h in 1 ns).
MAX_ACCELERATION_MPS2 = 15.0
#: Highest speed a cycle CSV may hold [km/h]: the bound of a scenario's constant
#: speed too, above every road vehicle's top speed (the fastest production cars
#: stay under 500 km/h). A larger one is a unit typo (m/s as km/h is only 3.6x;
#: mm/s or an exponent is not).
MAX_SPEED_KMH = 500.0
#: Longest time between two samples of a plain cycle CSV that is not a gap in it [s].
#: Standard cycles are sampled at 1 Hz (every bundled one is); a step of more than
#: 10 s in such a file is a hole (lost rows, a cut-and-paste slip) that the reader
#: bridges with a straight line from the speed before to the speed after, which
#: nothing in the file asked for. Such a step is kept, and each one becomes a
#: warning of every run of the cycle (the file, the row, the time and the length;
#: :func:`evsim.runs.results.gap_warnings`). A cycle written as breakpoints (a
#: cruise as two rows 600 s apart) gets the warning too: its speed *is* the
#: straight line, and the warning says so. A logged trip is held to
#: :data:`evsim.inputs.trips.MAX_GAP_S` (5 s: a 1 Hz logger's lost samples) instead.
MAX_CYCLE_GAP_S = 10.0
#: Gaps whose row is looked up in the file (the rest keep only their time).
_MAX_LOCATED_GAPS = 20

_TIME = "time_s"
# Speed columns and the divisor that turns their unit into m/s.
_SPEED_COLUMNS = {"speed_kmh": _KMH_PER_MPS, "speed_mps": 1.0}
_GRADE = "grade_pct"
_ELEVATION = "elevation_m"
_VALID_COLUMNS = (_TIME, *_SPEED_COLUMNS, _GRADE, _ELEVATION, *MEASURED_COLUMNS)
_HEADER_HELP = (
    "a header row with time_s, exactly one of speed_kmh or speed_mps, "
    "optionally one of grade_pct or elevation_m, and any measured columns of a logged trip"
)
# Bundled logged trips: cycles/measured/<set>/trips/<trip>.csv, named "<set>/<trip>".
_MEASURED_DIR = "measured"
_TRIP_NAME = re.compile(r"[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+")
_GRADE_RANGE = f"a grade between -{_MAX_GRADE_PCT:g} and {_MAX_GRADE_PCT:g} %"
_NEWLINE = re.compile(r"\r\n|\r|\n")


# --------------------------------------------------------------------------- Cycle


@dataclass(frozen=True, eq=False)
class Cycle:
    """A drive cycle: speed samples, linear between samples.

    Parameters
    ----------
    name : str
        Short name: the bundled name (``"nedc"``) or the file stem.
    time_s : numpy.ndarray
        Sample times [s], float64, starting at 0, strictly increasing.
    speed_mps : numpy.ndarray
        Vehicle speed at each sample [m/s], finite, >= 0.
    grade_pct : numpy.ndarray or None
        Road grade [%] (100 * rise / horizontal run) per sample, held over the
        interval that starts at the sample; ``None`` means flat, i.e. the
        scenario's slope applies.
    source : str
        Where the data came from: ``"bundled:<name>"``, the absolute path of a
        user file, or ``"constant:<v>kmh:<duration>s"`` (``...:<distance>km``).
    sha256 : str
        SHA-256 hex digest of the file bytes, or of ``source`` for generated
        cycles.
    description : str
        First comment line of the file, if any.
    measured : MeasuredLog or None
        The measured signals of a logged trip, on the log's own time axis
        (kept as read when the cycle is resampled); None for a plain cycle.
    gaps : tuple of Gap
        The file's steps longer than :data:`MAX_CYCLE_GAP_S` (a logged trip's:
        :data:`evsim.inputs.trips.MAX_GAP_S`), with the row that ends each, in
        time order: the input is a straight line across them. Kept when the
        cycle is resampled; empty for a generated cycle.
    gap_limit_s : float
        The limit ``gaps`` were found with [s].
    resampled_from : tuple of float or None
        For a cycle made by :func:`resample`: the original's distance [m], the
        median and the smallest spacing of its samples [s], and how many of its
        intervals are shorter than the new spacing (their speed changes are
        left out), which say what the resampling changed; None for a cycle as
        read.

    Notes
    -----
    The arrays are copied to float64 and made read-only, so a ``Cycle`` can be
    shared safely. Invalid arrays raise :class:`~evsim.errors.CycleError`.
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_pct: np.ndarray | None
    source: str
    sha256: str
    description: str = ""
    measured: MeasuredLog | None = None
    gaps: tuple[Gap, ...] = ()
    gap_limit_s: float = MAX_CYCLE_GAP_S
    resampled_from: tuple[float, float, float, int] | None = None

    def __post_init__(self) -> None:
        time_s = _frozen_array(self.time_s)
        speed_mps = _frozen_array(self.speed_mps)
        grade_pct = None if self.grade_pct is None else _frozen_array(self.grade_pct)
        _check_arrays(self.source, time_s, speed_mps, grade_pct)
        object.__setattr__(self, "time_s", time_s)
        object.__setattr__(self, "speed_mps", speed_mps)
        object.__setattr__(self, "grade_pct", grade_pct)

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Duration [s]: the last sample time (the first is 0)."""
        return float(self.time_s[-1])

    @property
    def distance_m(self) -> float:
        """Distance [m]: trapezoidal integral of speed over time.

        ``d = sum_i (v_i + v_(i+1)) / 2 * (t_(i+1) - t_i)``, exact for a speed
        that is linear between samples.
        """
        return float(np.trapezoid(self.speed_mps, self.time_s))

    @property
    def max_speed_mps(self) -> float:
        """Highest speed [m/s]."""
        return float(self.speed_mps.max())

    @property
    def mean_speed_mps(self) -> float:
        """Mean speed including stops [m/s]: distance / duration."""
        return self.distance_m / self.duration_s

    def __repr__(self) -> str:
        grade = "flat" if self.grade_pct is None else "graded"
        return (
            f"Cycle(name={self.name!r}, n_samples={self.n_samples}, "
            f"duration_s={self.duration_s:g}, distance_m={self.distance_m:.1f}, "
            f"{grade}, source={self.source!r})"
        )


def _frozen_array(values: object) -> np.ndarray:
    arr = np.array(values, dtype=np.float64, copy=True)
    arr.flags.writeable = False
    return arr


def _check_arrays(
    source: str, time_s: np.ndarray, speed_mps: np.ndarray, grade_pct: np.ndarray | None
) -> None:
    """Raise CycleError unless the arrays form a valid cycle (sample = 0-based index)."""
    if time_s.ndim != 1 or time_s.size < 2:
        raise CycleError(
            "time_s must be a 1-D array of at least 2 samples",
            file=source,
            key="time_s",
            value=time_s.shape,
            expected="shape (n,) with n >= 2",
        )
    arrays = {"time_s": time_s, "speed_mps": speed_mps}
    if grade_pct is not None:
        arrays["grade_pct"] = grade_pct
    for key, arr in arrays.items():
        if arr.shape != time_s.shape:
            raise CycleError(
                f"{key} has a different shape from time_s",
                file=source,
                key=key,
                value=arr.shape,
                expected=f"shape {time_s.shape}",
            )
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise CycleError(
                file=source, key=f"{key}[{i}]", value=float(arr[i]), expected="a finite number"
            )
    if time_s[0] != 0.0:
        raise CycleError(file=source, key="time_s[0]", value=float(time_s[0]), expected="0")
    steps = np.flatnonzero(np.diff(time_s) <= 0.0)
    if steps.size:
        i = int(steps[0]) + 1
        raise CycleError(
            file=source,
            key=f"time_s[{i}]",
            value=float(time_s[i]),
            expected=f"a time greater than time_s[{i - 1}] = {float(time_s[i - 1])!r}",
        )
    negative = np.flatnonzero(speed_mps < 0.0)
    if negative.size:
        i = int(negative[0])
        raise CycleError(
            file=source, key=f"speed_mps[{i}]", value=float(speed_mps[i]), expected="a speed >= 0"
        )
    if grade_pct is not None:
        steep = np.flatnonzero(np.abs(grade_pct) > _MAX_GRADE_PCT)
        if steep.size:
            i = int(steep[0])
            raise CycleError(
                file=source,
                key=f"grade_pct[{i}]",
                value=float(grade_pct[i]),
                expected=_GRADE_RANGE,
            )


# --------------------------------------------------------------------------- bundled cycles


def bundled_cycle_names() -> list[str]:
    """Names of the bundled cycles: the sorted stems of ``cycles/*.csv``."""
    return sorted(p.stem for p in data_dir("cycles").glob("*.csv") if p.is_file())


def bundled_trip_names() -> list[str]:
    """Names of the bundled logged trips, ``"<set>/<trip>"``: ``cycles/measured/<set>/trips/<trip>.csv``.

    They are not among :func:`bundled_cycle_names` (``evsim cycles`` lists the
    standard cycles); :func:`load_bundled` and scenarios accept them.
    """
    root = data_dir("cycles") / _MEASURED_DIR
    if not root.is_dir():
        return []
    return sorted(
        f"{p.parent.parent.name}/{p.stem}" for p in root.glob("*/trips/*.csv") if p.is_file()
    )


def bundled_trip_file(name: str) -> Path:
    """The file of the bundled trip ``name`` (``"tum_i3/TripA03"``: set, then trip)."""
    group, trip = name.split("/")
    return data_dir("cycles") / _MEASURED_DIR / group / "trips" / f"{trip}.csv"


def load_bundled(name: str) -> Cycle:
    """Load a bundled cycle or logged trip by name.

    Parameters
    ----------
    name : str
        One of :func:`bundled_cycle_names`, e.g. ``"nedc"`` or ``"wltc_class3b"``,
        or of :func:`bundled_trip_names`, e.g. ``"tum_i3/TripA03"``.

    Returns
    -------
    Cycle
        With ``source = "bundled:<name>"``; a trip is named by its file stem
        (``"TripA03"``).

    Raises
    ------
    CycleError
        If there is no bundled cycle of that name (with a "did you mean" hint).
    """
    if "/" in name:
        trips = bundled_trip_names()
        if name not in trips:
            hint = did_you_mean(name, trips)
            raise CycleError(
                f"unknown bundled trip{hint}",
                key="cycle",
                value=name,
                expected=f"one of {', '.join(trips) or '(none bundled)'}, or a path to a CSV file",
            )
        trip = name.split("/")[1]
        path = bundled_trip_file(name)
        return _read(path, name=trip, source=f"bundled:{name}", max_bytes=_DEFAULT_MAX_BYTES)
    names = bundled_cycle_names()
    if name not in names:
        hint = did_you_mean(name.lower(), names)
        raise CycleError(
            f"unknown bundled cycle{hint}",
            key="cycle",
            value=name,
            expected=f"one of {', '.join(names)}, or a path to a CSV file",
        )
    path = data_dir("cycles") / f"{name}.csv"
    return _read(path, name=name, source=f"bundled:{name}", max_bytes=_DEFAULT_MAX_BYTES)


def resolve_cycle(spec: str, *, base_dir: Path | None = None) -> Cycle:
    """Load a cycle named by a scenario: a bundled name or a CSV path.

    Parameters
    ----------
    spec : str
        A bundled name (``"nedc"``), a bundled logged trip ``"<set>/<trip>"``
        whose set is bundled (``"tum_i3/TripA03"``: no ``.csv``, one ``/``),
        or a path: any other string that contains ``/`` (or ``\\``) or ends
        in ``.csv``.
    base_dir : pathlib.Path, optional
        Folder that relative paths are resolved against (usually the folder of
        the scenario file); default the current directory.

    Returns
    -------
    Cycle
    """
    if not isinstance(spec, str) or not spec:
        raise CycleError(
            "empty cycle name",
            key="cycle",
            value=spec,
            expected="a bundled cycle name or a path to a CSV file",
            has_value=True,
        )
    if _TRIP_NAME.fullmatch(spec) and not spec.lower().endswith(".csv"):
        group = spec.split("/")[0]
        if group in {name.split("/")[0] for name in bundled_trip_names()}:
            return load_bundled(spec)
    if "/" in spec or "\\" in spec or spec.lower().endswith(".csv"):
        path = Path(spec).expanduser()
        if not path.is_absolute():
            # resolved, so messages and results name the file without "../" detours
            path = resolve_path(
                (Path(base_dir) if base_dir is not None else Path.cwd()) / path,
                error=CycleError,
                key="cycle",
                expected="an existing CSV file",
            )
        return read_cycle_csv(path)
    return load_bundled(spec)


# --------------------------------------------------------------------------- strict reader


def read_cycle_csv(
    path: str | os.PathLike[str], *, name: str | None = None, max_bytes: int = _DEFAULT_MAX_BYTES
) -> Cycle:
    """Read a drive-cycle CSV file strictly.

    Format: optional ``#`` comment lines (the first becomes the description)
    and blank lines, then a header with ``time_s``, exactly one of
    ``speed_kmh`` / ``speed_mps`` and optionally one of ``grade_pct`` /
    ``elevation_m``, in any order; then one row per sample. Times [s] start
    at 0 and increase strictly, by at most :data:`MAX_STEP_S` (3600 s) per
    row (a step longer than :data:`MAX_CYCLE_GAP_S`, 10 s, is kept and listed in
    ``Cycle.gaps``: a warning of every run of the cycle); speeds are finite,
    >= 0 and <= :data:`MAX_SPEED_KMH` (500 km/h) and
    change by at most :data:`MAX_ACCELERATION_MPS2` (15 m/s^2) times the step;
    grades lie within
    +-100 %. Numbers are ASCII decimals (``1.5``, ``-2e3``): other scripts'
    digits (Arabic-Indic, full-width), which Python's ``float`` would read, are
    not numbers here. Blank lines are ignored; a UTF-8 byte-order mark is accepted.

    An ``elevation_m`` column [m] is converted to a grade per sample, the grade
    of the interval that starts at the sample,
    ``grade_i = 100 * (h_(i+1) - h_i) / ds_i`` with the trapezoidal distance
    ``ds_i = (v_i + v_(i+1)) / 2 * (t_(i+1) - t_i)``; a standstill interval
    (``ds_i = 0``) must have no elevation change and gets grade 0; the last
    sample copies the grade before it.

    A *logged trip* is a file that also has any of the measured columns of
    :data:`evsim.inputs.trips.MEASURED_COLUMNS`. Its measured columns and its
    ``elevation_m`` may have empty cells (missing samples, counted per column);
    ``time_s``, the speed and ``grade_pct`` may not. Its ``elevation_m`` is a
    GPS elevation, turned into a grade by
    :func:`evsim.inputs.trips.grade_from_gps_elevation` (steps removed,
    smoothed over distance) instead of the exact differences above. The
    measurements are kept as ``Cycle.measured``, with the stretches without
    samples longer than :data:`evsim.inputs.trips.MAX_GAP_S`.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    name : str, optional
        Cycle name; default the file stem.
    max_bytes : int
        Largest file accepted [bytes].

    Returns
    -------
    Cycle
        With ``source`` the absolute path and ``sha256`` of the file bytes.

    Raises
    ------
    CycleError
        For a missing, unreadable, empty, binary or too large file, or any
        breach of the format; the message names the file, the row (1-based
        line number) or column, the value and what is valid.
    """
    p = Path(path).expanduser().absolute()
    return _read(p, name=name if name is not None else p.stem, source=str(p), max_bytes=max_bytes)


def _read(path: Path, *, name: str, source: str, max_bytes: int) -> Cycle:
    data = _read_bytes(path, max_bytes)
    text = _decode(path, data)
    header_line, columns, body, description = _split_header(path, text)
    trip = any(c in MEASURED_COLUMNS for c in columns)
    may_be_empty = (
        {c for c in columns if c in MEASURED_COLUMNS or c == _ELEVATION} if trip else set()
    )
    table, empty, locate = _parse_rows(path, body, header_line, columns, may_be_empty)
    time_s, speed_mps, grade_pct = _check_table(path, table, empty, columns, locate, trip)
    measured = None
    limit = MAX_GAP_S if trip else MAX_CYCLE_GAP_S
    gaps = _located_gaps(find_gaps(time_s, limit), time_s, locate)
    if trip:
        measured = _measured_log(path, table, empty, columns, locate, time_s, speed_mps, gaps)
        if measured.elevation is not None:
            grade_pct = measured.elevation.grade_pct
    return Cycle(
        name=name,
        time_s=time_s,
        speed_mps=speed_mps,
        grade_pct=grade_pct,
        source=source,
        sha256=hashlib.sha256(data).hexdigest(),
        description=description,
        measured=measured,
        gaps=gaps,
        gap_limit_s=limit,
    )


def _located_gaps(gaps: tuple[Gap, ...], time_s: np.ndarray, locate: _Locate) -> tuple[Gap, ...]:
    """``gaps`` with the file's line of the sample ending each (the first few: a lookup scans)."""
    out = []
    for i, g in enumerate(gaps):
        if i < _MAX_LOCATED_GAPS:
            k = int(np.searchsorted(time_s, g.time_s + g.duration_s))
            g = replace(g, row=locate(min(k, time_s.size - 1))[0])
        out.append(g)
    return tuple(out)


def _measured_log(
    path: Path,
    table: np.ndarray,
    empty: np.ndarray | None,
    columns: list[str],
    locate: _Locate,
    time_s: np.ndarray,
    speed_mps: np.ndarray,
    gaps: tuple[Gap, ...],
) -> MeasuredLog:
    """The measured columns of a logged trip, checked against their ranges; the GPS grade."""
    kept: dict[str, np.ndarray] = {}
    missing: dict[str, int] = {}
    for c, col in enumerate(columns):
        if col not in MEASURED_COLUMNS and col != _ELEVATION:
            continue
        values = table[:, c].copy()
        if empty is not None:
            values[empty[:, c]] = np.nan
            missing[col] = int(empty[:, c].sum())
        else:
            missing[col] = 0
        unit, _, lo, hi = MEASURED_COLUMNS.get(col, ("m", "GPS elevation", *ELEVATION_RANGE_M))
        bad = np.flatnonzero((values < lo) | (values > hi))
        if bad.size:
            k = int(bad[0])
            line_no, fields = locate(k)
            expected = (
                f"a value >= {lo:g} {unit}"
                if math.isinf(hi)
                else f"a value between {lo:g} and {hi:g} {unit}"
            )
            raise CycleError(
                "value out of range",
                file=path,
                key=f"row {line_no}, column {col}",
                value=fields[c],
                expected=expected,
            )
        kept[col] = values
    elevation = None
    if _ELEVATION in kept:
        elevation = grade_from_gps_elevation(time_s, speed_mps, kept[_ELEVATION], file=path)
    return MeasuredLog(
        time_s=time_s,
        speed_mps=speed_mps,
        columns=kept,
        missing=missing,
        gaps=gaps,
        elevation=elevation,
    )


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes < 1:
        raise CycleError(key="max_bytes", value=max_bytes, expected="a whole number of bytes >= 1")
    try:
        info = path.stat()
    except FileNotFoundError:
        raise CycleError("no such file", file=path, expected="an existing CSV file") from None
    except OSError as exc:
        raise CycleError(f"cannot read file: {exc.strerror or exc}", file=path) from None
    if stat.S_ISDIR(info.st_mode):
        raise CycleError("is a directory", file=path, expected="a CSV file")
    if not stat.S_ISREG(info.st_mode):
        raise CycleError("not a regular file", file=path, expected="a CSV file")
    if info.st_size > max_bytes:
        raise CycleError(
            "file too large",
            file=path,
            value=f"{info.st_size} bytes",
            expected=f"at most {max_bytes} bytes (max_bytes)",
        )
    try:
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise CycleError(f"cannot read file: {exc.strerror or exc}", file=path) from None
    if len(data) > max_bytes:
        raise CycleError(
            "file too large",
            file=path,
            value=f"more than {max_bytes} bytes",
            expected=f"at most {max_bytes} bytes (max_bytes)",
        )
    if not data:
        raise CycleError(
            "empty file", file=path, expected=f"{_HEADER_HELP}, then at least 2 data rows"
        )
    return data


def _decode(path: Path, data: bytes) -> str:
    nul = data.find(b"\x00")
    if nul >= 0:
        row = data.count(b"\n", 0, nul) + 1
        raise CycleError(
            f"binary file (NUL byte at byte offset {nul})",
            file=path,
            key=f"row {row}",
            expected="a UTF-8 text CSV file",
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        row = data.count(b"\n", 0, exc.start) + 1
        raise CycleError(
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at byte offset {exc.start})",
            file=path,
            key=f"row {row}",
            expected="a UTF-8 text CSV file",
        ) from None
    return text.removeprefix("\ufeff")


def _split_header(path: Path, text: str) -> tuple[int, list[str], str, str]:
    """Find the header; return (its line number, column names, text after it, description)."""
    description: str | None = None
    line_no = 0
    pos = 0
    while pos < len(text):
        match = _NEWLINE.search(text, pos)
        end, nxt = (match.start(), match.end()) if match else (len(text), len(text))
        line = text[pos:end]
        line_no += 1
        pos = nxt
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if description is None:
                description = stripped[1:].strip()
            continue
        columns = _check_header(path, line, line_no)
        return line_no, columns, text[pos:], description or ""
    raise CycleError(
        "no header row (only comments or blank lines)", file=path, expected=_HEADER_HELP
    )


def _check_header(path: Path, line: str, line_no: int) -> list[str]:
    key = f"row {line_no} (header)"
    try:
        fields = next(csv.reader([line], strict=True))
    except csv.Error as exc:
        raise CycleError(
            f"malformed header: {exc}", file=path, key=key, expected=_HEADER_HELP
        ) from None
    columns = [f.strip() for f in fields]
    if tuple(c.removeprefix("\ufeff") for c in columns) == MAP_HEADER:
        raise CycleError(
            f"a motor map ({','.join(MAP_HEADER)}), not a drive cycle",
            file=path,
            key=key,
            expected=f"{_HEADER_HELP} (a map belongs in a vehicle's motor.map)",
        )
    for i, col in enumerate(columns):
        if col not in _VALID_COLUMNS:
            if not quotable(re.split(r"[;\t]", col)):
                # not a CSV of ours (``/etc/shadow``): name the header expected, quote nothing
                what = "not a cycle CSV header"
            elif ";" in col or "\t" in col:
                what = (
                    f"unknown column {col!r} (column {i + 1}) (columns must be separated by commas)"
                )
            else:
                what = f"unknown column {col!r} (column {i + 1}){did_you_mean(col, _VALID_COLUMNS)}"
            raise CycleError(
                what,
                file=path,
                key=key,
                expected=f"{_HEADER_HELP}; valid columns: {', '.join(_VALID_COLUMNS)}",
            )
        if columns.index(col) != i:
            raise CycleError(
                f"column {col!r} appears twice (columns {columns.index(col) + 1} and {i + 1})",
                file=path,
                key=key,
                expected="each column once",
            )
    if _TIME not in columns:
        raise CycleError(
            f"missing column {_TIME!r}", file=path, key=key, value=line, expected=_HEADER_HELP
        )
    speeds = [c for c in columns if c in _SPEED_COLUMNS]
    if len(speeds) != 1:
        what = "no speed column" if not speeds else "two speed columns"
        raise CycleError(
            what, file=path, key=key, value=line, expected="exactly one of speed_kmh, speed_mps"
        )
    if _GRADE in columns and _ELEVATION in columns:
        raise CycleError(
            "both grade_pct and elevation_m",
            file=path,
            key=key,
            value=line,
            expected="at most one of grade_pct, elevation_m",
        )
    return columns


_Locate = Callable[[int], tuple[int, list[str]]]


def _parse_rows(
    path: Path, body: str, header_line: int, columns: list[str], may_be_empty: set[str]
) -> tuple[np.ndarray, np.ndarray | None, _Locate]:
    """Parse the data rows into an (n, ncols) float64 table.

    Returns the table, the mask of empty cells (None when there is none; an
    empty cell is allowed only in the columns of ``may_be_empty`` and reads
    as NaN) and ``locate(k) -> (line number, raw fields)`` of data row ``k``
    (0-based), used only to word error messages.
    """
    ncols = len(columns)

    def locate(k: int) -> tuple[int, list[str]]:
        for i, (line_no, fields) in enumerate(_scan_rows(path, body, header_line, ncols)):
            if i == k:
                return line_no, fields
        raise IndexError(k)  # unreachable: k comes from the same rows

    table = _parse_fast(body, ncols)
    empty = None
    if table is None:
        table, empty = _parse_slow(path, body, header_line, columns, may_be_empty)
    return table, empty, locate


def _parse_fast(body: str, ncols: int) -> np.ndarray | None:
    """Parse a plain body (no quotes, '\\n' or '\\r\\n' line ends) or return None.

    Accepts exactly what :func:`_parse_slow` accepts, with the same values;
    anything unusual returns None so that the slow path reports the error.
    """
    if '"' in body or "_" in body or "#" in body or not body.isascii():
        return None
    if body.count("\r") != body.count("\r\n"):
        return None  # a lone CR is a line break for csv; let the slow path count lines
    commas = ncols - 1
    lines = body.split("\n")
    while lines and _is_blank(lines[-1]):
        lines.pop()
    if set(map(str.count, lines, repeat(","))) - {commas}:
        lines = [line for line in lines if not _is_blank(line)]
        if set(map(str.count, lines, repeat(","))) - {commas}:
            return None
    if not lines:
        return np.empty((0, ncols))
    try:
        values = array("d", map(float, ",".join(lines).split(",")))
    except ValueError:
        return None
    return np.frombuffer(values, dtype=np.float64).reshape(-1, ncols).copy()


def _is_blank(line: str) -> bool:
    """True for an empty line, whitespace, or only commas (a spreadsheet's empty row)."""
    return not line.replace(",", "").strip()


def _scan_rows(
    path: Path, body: str, header_line: int, ncols: int
) -> Iterator[tuple[int, list[str]]]:
    """Yield (line number, fields) of each data row; raise on malformed rows."""
    reader = csv.reader(io.StringIO(body, newline=""), strict=True)
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise CycleError(
                f"malformed CSV ({exc})",
                file=path,
                key=f"row {header_line + reader.line_num}",
                expected="comma-separated numbers",
            ) from None
        line_no = header_line + reader.line_num
        if all(not f.strip() for f in fields):
            continue  # blank line, or only commas (as spreadsheets export empty rows)
        if len(fields) == ncols and not fields[0].lstrip().startswith("#"):
            yield line_no, fields
            continue
        if fields[0].lstrip().startswith("#"):
            raise CycleError(
                "comment line after the header",
                file=path,
                key=f"row {line_no}",
                value=",".join(fields),
                expected="comment lines only before the header",
            )
        raise CycleError(
            f"{len(fields)} field{'' if len(fields) == 1 else 's'}",
            file=path,
            key=f"row {line_no}",
            value=",".join(fields),
            expected=f"{ncols} fields, as in the header",
        )


def _parse_slow(
    path: Path, body: str, header_line: int, columns: list[str], may_be_empty: set[str]
) -> tuple[np.ndarray, np.ndarray | None]:
    values = array("d")
    empty: list[int] = []  # flat indices of the empty cells
    for line_no, fields in _scan_rows(path, body, header_line, len(columns)):
        for col, field in zip(columns, fields, strict=True):
            if col in may_be_empty and not field.strip():
                empty.append(len(values))
                values.append(math.nan)
                continue
            try:
                if "_" in field or not field.isascii():  # float() reads "١٢" and "１２"
                    raise ValueError(field)
                values.append(float(field))
            except ValueError:
                raise CycleError(
                    "not a number",
                    file=path,
                    key=f"row {line_no}, column {col}",
                    value=field,
                    expected="a decimal number (ASCII digits)",
                ) from None
    table = np.frombuffer(values, dtype=np.float64).reshape(-1, len(columns)).copy()
    if not empty:
        return table, None
    mask = np.zeros(table.size, dtype=bool)
    mask[empty] = True
    return table, mask.reshape(table.shape)


def _check_table(
    path: Path,
    table: np.ndarray,
    empty: np.ndarray | None,
    columns: list[str],
    locate: _Locate,
    trip: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Check the parsed values; return (time_s, speed_mps, grade_pct or None).

    Empty cells (``empty``, allowed only where the parser allowed them) are
    not values to check; a logged trip's elevation is left to
    :func:`_measured_log` (its grade is the GPS filter's).
    """

    def fail(k: int, col: str, message: str | None, expected: str) -> CycleError:
        line_no, fields = locate(k)
        return CycleError(
            message,
            file=path,
            key=f"row {line_no}, column {col}",
            value=fields[columns.index(col)],
            expected=expected,
        )

    n = table.shape[0]
    if n < 2:
        raise CycleError(
            f"{n} data row{'' if n == 1 else 's'}",
            file=path,
            key="rows",
            expected="at least 2 data rows after the header",
        )
    finite = np.isfinite(table)
    if empty is not None:
        finite |= empty
    bad = np.flatnonzero(~finite)
    if bad.size:
        k, c = divmod(int(bad[0]), table.shape[1])
        raise fail(k, columns[c], "not finite", "a finite number (nan and inf are not allowed)")

    time_s = table[:, columns.index(_TIME)]
    (speed_col,) = (c for c in columns if c in _SPEED_COLUMNS)
    speed_mps = table[:, columns.index(speed_col)] / _SPEED_COLUMNS[speed_col] + 0.0
    if time_s[0] != 0.0:
        raise fail(0, _TIME, "the first time is not 0", "0 (a cycle starts at time_s = 0)")
    back = np.flatnonzero(np.diff(time_s) <= 0.0)
    if back.size:
        k = int(back[0]) + 1
        prev_line, prev_fields = locate(k - 1)
        prev = prev_fields[columns.index(_TIME)].strip()
        raise fail(k, _TIME, "time does not increase", f"a time > {prev} (row {prev_line})")
    dt = np.diff(time_s)
    long = np.flatnonzero(dt > MAX_STEP_S)
    if long.size:
        k = int(long[0]) + 1
        prev_line, prev_fields = locate(k - 1)
        prev = prev_fields[columns.index(_TIME)].strip()
        raise fail(
            k,
            _TIME,
            f"a step of {float(dt[k - 1]):.6g} s after row {prev_line} (time {prev})",
            f"a step of at most {MAX_STEP_S:g} s between rows",
        )
    negative = np.flatnonzero(speed_mps < 0.0)
    if negative.size:
        raise fail(int(negative[0]), speed_col, "negative speed", "a speed >= 0")
    too_fast = np.flatnonzero(speed_mps > MAX_SPEED_KMH / _KMH_PER_MPS)
    if too_fast.size:
        raise fail(
            int(too_fast[0]),
            speed_col,
            "speed above any road vehicle's",
            f"a speed <= {MAX_SPEED_KMH:g} km/h ({MAX_SPEED_KMH / _KMH_PER_MPS:.1f} m/s)",
        )
    accel = np.abs(np.diff(speed_mps)) / dt
    hard = np.flatnonzero(accel > MAX_ACCELERATION_MPS2)
    if hard.size:
        k = int(hard[0]) + 1
        prev_line, _ = locate(k - 1)
        raise fail(
            k,
            speed_col,
            f"an acceleration of {float(accel[k - 1]):.6g} m/s^2 from row {prev_line}",
            f"|acceleration| <= {MAX_ACCELERATION_MPS2:g} m/s^2 (1.5 g, above any road vehicle)",
        )

    grade_pct: np.ndarray | None = None
    if _GRADE in columns:
        grade_pct = table[:, columns.index(_GRADE)]
        steep = np.flatnonzero(np.abs(grade_pct) > _MAX_GRADE_PCT)
        if steep.size:
            raise fail(int(steep[0]), _GRADE, "grade too steep", _GRADE_RANGE)
    elif _ELEVATION in columns and not trip:
        grade_pct = _grade_from_elevation(path, time_s, speed_mps, table, columns, locate)
    return time_s, speed_mps, grade_pct


def _grade_from_elevation(
    path: Path,
    time_s: np.ndarray,
    speed_mps: np.ndarray,
    table: np.ndarray,
    columns: list[str],
    locate: _Locate,
) -> np.ndarray:
    """Grade per sample [%] from elevation per sample [m].

    ``grade_i = 100 * (h_(i+1) - h_i) / ds_i`` for the interval that starts at
    sample ``i``, with ``ds_i = (v_i + v_(i+1)) / 2 * (t_(i+1) - t_i)`` [m];
    0 for a standstill interval without elevation change; the last sample
    copies the grade before it.
    """
    col = columns.index(_ELEVATION)
    ds_m = 0.5 * (speed_mps[1:] + speed_mps[:-1]) * np.diff(time_s)
    dh_m = np.diff(table[:, col])
    moving = ds_m > 0.0
    jump = np.flatnonzero(~moving & (dh_m != 0.0))
    if jump.size:
        k = int(jump[0])
        line_a, fields_a = locate(k)
        line_b, fields_b = locate(k + 1)
        raise CycleError(
            f"elevation_m changes between row {line_a} and row {line_b} "
            "while the vehicle stands still (distance 0 m)",
            file=path,
            key=f"row {line_a}, column {_ELEVATION}",
            value=f"{fields_a[col].strip()} -> {fields_b[col].strip()} m",
            expected="a constant elevation while the speed is 0",
        )
    interval_pct = np.zeros_like(ds_m)
    np.divide(100.0 * dh_m, ds_m, out=interval_pct, where=moving)
    grade_pct = np.append(interval_pct, interval_pct[-1])
    steep = np.flatnonzero(np.abs(grade_pct[:-1]) > _MAX_GRADE_PCT)
    if steep.size:
        k = int(steep[0])
        line_a, _ = locate(k)
        line_b, _ = locate(k + 1)
        raise CycleError(
            f"grade computed from elevation_m between row {line_a} and row {line_b} is too steep",
            file=path,
            key=f"row {line_a}, column {_ELEVATION}",
            value=f"{float(grade_pct[k]):.6g} %",
            expected=_GRADE_RANGE,
        )
    return grade_pct


# --------------------------------------------------------------------------- generated cycles


def constant_speed(
    speed_kmh: float,
    *,
    duration_s: float | None = None,
    distance_km: float | None = None,
    dt_s: float = 1.0,
) -> Cycle:
    """A constant-speed trace without ramps (the paper's constant-speed input).

    The speed is ``speed_kmh`` from ``t = 0`` to the end time ``T``: either
    ``duration_s``, or ``T = distance / speed``. Samples every ``dt_s``; the
    last sample lands exactly at ``T`` (the last interval may be shorter).

    Parameters
    ----------
    speed_kmh : float
        Speed [km/h], finite and > 0.
    duration_s : float, optional
        Duration [s], > 0. Give exactly one of ``duration_s`` and ``distance_km``.
    distance_km : float, optional
        Distance [km], > 0.
    dt_s : float
        Sample spacing [s], > 0.

    Returns
    -------
    Cycle
        ``name = "constant_<v>kmh"``, ``source = "constant:<v>kmh:<T>s"`` (or
        ``...:<d>km``; ``:dt<dt>s`` appended when ``dt_s != 1``), ``sha256``
        of ``source``, no grade.
    """
    speed = _positive("speed_kmh", speed_kmh, "km/h")
    dt = _positive("dt_s", dt_s, "s")
    speed_mps = speed / _KMH_PER_MPS
    if duration_s is not None and distance_km is None:
        end_s = _positive("duration_s", duration_s, "s")
        extent = f"{_fmt(end_s)}s"
    elif distance_km is not None and duration_s is None:
        distance = _positive("distance_km", distance_km, "km")
        end_s = distance * 1000.0 / speed_mps
        extent = f"{_fmt(distance)}km"
        if not math.isfinite(end_s):
            raise CycleError(key="distance_km", value=distance_km, expected="a smaller distance")
    else:
        raise CycleError(
            "give exactly one of duration_s and distance_km",
            key="duration_s/distance_km",
            value=(duration_s, distance_km),
            expected="one number > 0 and the other None",
        )
    time_s = _uniform_grid(end_s, dt)
    source = f"constant:{_fmt(speed)}kmh:{extent}"
    if dt != 1.0:
        source += f":dt{_fmt(dt)}s"
    return Cycle(
        name=f"constant_{_fmt(speed)}kmh",
        time_s=time_s,
        speed_mps=np.full(time_s.shape, speed_mps),
        grade_pct=None,
        source=source,
        sha256=hashlib.sha256(source.encode()).hexdigest(),
        description=f"constant {_fmt(speed)} km/h for {_fmt(end_s)} s, no ramps",
    )


def _resampled_from(cycle: Cycle, dt_s: float) -> tuple[float, float, float, int]:
    """What :func:`resample` changes: the original's distance [m], median and smallest
    spacing [s], and its intervals shorter than ``dt_s`` (a relative 1e-9 is rounding)."""
    steps = np.diff(cycle.time_s)
    shorter = int(np.count_nonzero(steps < dt_s * (1.0 - 1e-9)))
    return cycle.distance_m, float(np.median(steps)), float(steps.min()), shorter


def resample(cycle: Cycle, dt_s: float) -> Cycle:
    """Resample a cycle onto a uniform time grid.

    Speed is interpolated linearly, grade is held from the previous original
    sample. The grid is ``0, dt, 2 dt, ...`` with its last point at the end
    time (the last interval may be shorter). When the new grid contains every
    original sample time, the distance is unchanged.

    Parameters
    ----------
    cycle : Cycle
        The cycle to resample.
    dt_s : float
        New sample spacing [s], > 0.

    Returns
    -------
    Cycle
        Same name, source, sha256 (they identify the input data), description
        and measured log (on its own time axis, unchanged); ``resampled_from``
        holds the original's distance and sample spacing.
    """
    _positive("dt_s", dt_s, "s")
    time_s = _uniform_grid(cycle.duration_s, _positive("dt_s", dt_s, "s"))
    speed_mps = np.maximum(np.interp(time_s, cycle.time_s, cycle.speed_mps), 0.0)
    grade_pct = None
    if cycle.grade_pct is not None:
        idx = np.searchsorted(cycle.time_s, time_s, side="right") - 1
        grade_pct = cycle.grade_pct[np.clip(idx, 0, cycle.n_samples - 1)]
    return Cycle(
        name=cycle.name,
        time_s=time_s,
        speed_mps=speed_mps,
        grade_pct=grade_pct,
        source=cycle.source,
        sha256=cycle.sha256,
        description=cycle.description,
        measured=cycle.measured,
        gaps=cycle.gaps,
        gap_limit_s=cycle.gap_limit_s,
        resampled_from=cycle.resampled_from or _resampled_from(cycle, dt_s),
    )


def _uniform_grid(end_s: float, dt_s: float) -> np.ndarray:
    """``0, dt, 2 dt, ...`` [s], with the last point exactly at ``end_s``."""
    ratio = end_s / dt_s
    if not math.isfinite(ratio) or ratio + 2 > _MAX_SAMPLES:
        raise CycleError(
            "too many samples",
            key="dt_s",
            value=dt_s,
            expected=f"at most {_MAX_SAMPLES} samples over {end_s:g} s (a larger dt_s)",
        )
    k = math.floor(ratio)
    if ratio - k > 1.0 - 1e-9:  # e.g. 2.9999999999 from rounding: the grid point is the end
        k += 1
    grid = np.arange(k + 1, dtype=np.float64) * dt_s
    if k >= 1 and abs(end_s - grid[-1]) <= 1e-9 * dt_s:
        grid[-1] = end_s
    else:
        grid = np.append(grid, end_s)
    return grid


def _positive(key: str, value: object, unit: str) -> float:
    """Return ``value`` as a float; raise CycleError unless it is a finite number > 0."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        number = float(value)
        if math.isfinite(number) and number > 0:
            return number
    raise CycleError(key=key, value=value, expected=f"a finite number > 0 {unit}")


def _fmt(x: float) -> str:
    """Canonical text of a number: ``50`` for 50.0, else the shortest repr."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


# --------------------------------------------------------------------------- table


def cycle_table(names: list[str] | None = None) -> polars.DataFrame:
    """Statistics of bundled cycles, computed from the data.

    Parameters
    ----------
    names : list of str, optional
        Bundled cycle names; default all of :func:`bundled_cycle_names`.

    Returns
    -------
    polars.DataFrame
        One row per cycle with columns ``name``, ``duration_s`` [s],
        ``distance_km`` [km], ``max_speed_kmh`` and ``mean_speed_kmh`` [km/h]
        (mean including stops = distance / duration), ``idle_pct`` [%] (share
        of the time in intervals whose both ends are below 0.1 km/h) and
        ``description``.
    """
    import polars as pl

    rows = []
    for name in bundled_cycle_names() if names is None else names:
        c = load_bundled(name)
        still = (c.speed_mps[1:] < _IDLE_SPEED_MPS) & (c.speed_mps[:-1] < _IDLE_SPEED_MPS)
        idle_s = float(np.diff(c.time_s)[still].sum())
        rows.append(
            {
                "name": c.name,
                "duration_s": c.duration_s,
                "distance_km": c.distance_m / 1000.0,
                "max_speed_kmh": c.max_speed_mps * _KMH_PER_MPS,
                "mean_speed_kmh": c.mean_speed_mps * _KMH_PER_MPS,
                "idle_pct": 100.0 * idle_s / c.duration_s,
                "description": c.description,
            }
        )
    schema = {
        "name": pl.String,
        "duration_s": pl.Float64,
        "distance_km": pl.Float64,
        "max_speed_kmh": pl.Float64,
        "mean_speed_kmh": pl.Float64,
        "idle_pct": pl.Float64,
        "description": pl.String,
    }
    return pl.DataFrame(rows, schema=schema)
