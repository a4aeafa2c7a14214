"""Read and write motor + inverter efficiency maps (CSV), strictly.

Format (the same as the ADVISOR-derived tables in evsim's sources, so they
drop in unchanged): optional ``#`` comment lines, then the header
``speed_rpm,torque_nm,efficiency`` and one row per grid point. The points
must form a full rectangular grid (every speed with every torque, once).
Efficiency is a fraction in [0, 1] (DC input of the inverter to the shaft).
Rows with negative torque, if any, form the recuperation map at ``|T|``
(they must mirror the positive torques); without them the motoring map
serves both directions (Bhatt 2016's choice).
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from evsim.errors import MapError, did_you_mean
from evsim.inputs.spec import quotable, resolve_path
from evsim.model.components import EfficiencyMap
from evsim.resources import data_dir

#: Largest speed [rpm] and |torque| [N m] a map may hold: no traction motor comes within
#: a factor of 30 of either (some 30,000 rpm; some 20,000 N m at a wheel). The bound is a
#: guard against a unit mix-up, and keeps the map finite in the recording's float32
#: (an axis of 1e300 overflowed there).
MAX_SPEED_RPM = 1_000_000.0
MAX_TORQUE_NM = 1_000_000.0
HEADER = ("speed_rpm", "torque_nm", "efficiency")
MAX_BYTES = 20_000_000


_READ: dict[tuple[str, int, int], EfficiencyMap] = {}


def bundled_map_names() -> list[str]:
    """The maps shipped in ``evsim/data/motors/``, by name (file stem): ``e2o_asm``, ..."""
    return sorted(p.stem for p in data_dir("motors").glob("*.csv"))


def is_map_name(value: str) -> bool:
    """True when a ``motor.map`` value names a bundled map: no path separator, no suffix."""
    return "/" not in value and "\\" not in value and not Path(value).suffix and value != ""


def resolve_map(value: str, base_dir: Path, *, file: str, key: str = "motor.map") -> Path:
    """The map file a vehicle file's ``motor.map`` means, as an absolute path.

    A value without a path separator and without a suffix (``e2o_asm``) names a
    bundled map (:func:`bundled_map_names`); anything else is a CSV path, relative
    to the vehicle file's folder ``base_dir`` unless absolute (``~`` expanded).
    Errors name the vehicle file ``file`` and ``key``, the value and what is valid.
    """
    names = bundled_map_names()
    valid = f"a bundled map name ({', '.join(names)}) or a CSV path relative to the vehicle file"
    if is_map_name(value):
        if value not in names:
            raise MapError(
                f"no bundled motor map of that name{did_you_mean(value, names)}",
                file=file,
                key=key,
                value=value,
                expected=valid,
            )
        return data_dir("motors") / f"{value}.csv"
    mp = Path(value).expanduser()
    if not mp.is_absolute():
        mp = base_dir / mp
    mp = resolve_path(mp, error=MapError, file=file, key=key, expected="an existing CSV file")
    if not mp.exists():
        raise MapError(
            f"motor map file not found ({mp})",
            file=file,
            key=key,
            value=value,
            expected=f"an existing CSV file: {valid}",
        )
    return mp


def map_summary(path: Path) -> dict[str, float | int | bool | str]:
    """Name, grid and ranges of a map file, for listings (``evsim vehicles``)."""
    m = read_map_csv(path)
    return {
        "name": path.stem,
        "file": str(path),
        "speeds": int(m.speed_rpm.size),
        "torques": int(m.torque_nm.size),
        "speed_min_rpm": float(m.speed_rpm[0]),
        "speed_max_rpm": float(m.speed_rpm[-1]),
        "torque_min_nm": float(m.torque_nm[0]),
        "torque_max_nm": float(m.torque_nm[-1]),
        "efficiency_max": float(np.nanmax(m.efficiency)),
        "regen_map": m.regen_efficiency is not None,
    }


def read_map_csv(path: str | Path) -> EfficiencyMap:
    """Read an efficiency map; every problem is a one-line :class:`MapError`.

    A map read before is returned again while its file is unchanged (same
    path, size and modification time): a scenario's vehicles and variations
    share one map, which would otherwise be parsed once per vehicle.
    """
    p = Path(path)
    try:
        st = p.resolve().stat()
        key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    except (OSError, RuntimeError):  # RuntimeError: a symbolic link loop, reported below
        key = None
    if key is not None and key in _READ:
        return _READ[key]
    m = _read_map_csv(p)
    if key is not None:
        _READ[key] = m
    return m


def _read_map_csv(p: Path) -> EfficiencyMap:
    if not p.exists():
        raise MapError("motor map file not found", file=p, expected="an existing CSV file")
    if p.is_dir():
        raise MapError("is a folder, not a file", file=p, expected="a CSV file")
    if not p.is_file():  # a pipe or a device: its size says nothing, reading may block
        raise MapError("not a regular file (a pipe or a device)", file=p, expected="a CSV file")
    size = p.stat().st_size
    if size == 0:
        raise MapError(
            "file is empty", file=p, expected=f"a header {','.join(HEADER)} and grid rows"
        )
    if size > MAX_BYTES:
        raise MapError(f"file is {size} bytes", file=p, expected=f"a map under {MAX_BYTES} bytes")
    raw = p.read_bytes()
    if b"\0" in raw:
        raise MapError("file is binary (NUL bytes)", file=p, expected="a text CSV")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MapError(f"not UTF-8 text (byte {e.start})", file=p, expected="a text CSV") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark, as spreadsheets save UTF-8 CSV
    values = _fast_rows(text)
    if values is None:  # something to report: the line-by-line reader names the row
        rows = _checked_rows(p, text)
        arr = np.array([r[1:] for r in rows])
        return _assemble(p, raw, arr, lambda: np.array([r[0] for r in rows]))
    return _assemble(p, raw, values, lambda: _data_lines(text))


#: the first line with something on it
_FIRST_LINE = re.compile(r"(?m)^[ \t]*\S[^\n]*")
#: line breaks of str.splitlines() that numpy's reader does not split at (and a lone ``\r``)
_OTHER_BREAKS = "\x0b\x0c\x1c\x1d\x1e"


def _blank_comments(text: str) -> str:
    """``text`` without its whole-line comments: each run of spaces or tabs, ``#`` and the
    rest of its line up to ``\n`` removed (the checked reader's ``line.strip().startswith("#")``).

    The same as ``re.sub(r"(?m)^[ \t]*#[^\n]*", "", text)``, found from each ``#`` instead
    of tried at every position: 0.5 ms for the e2o's map (16,000 rows), not 6 ms.
    """
    parts: list[str] = []
    done = 0  # text[:done] is handled
    k = text.find("#")
    while k >= 0:
        start = text.rfind("\n", 0, k) + 1
        end = text.find("\n", k)
        end = len(text) if end < 0 else end
        if start >= done and not text[start:k].strip(" \t"):
            parts.append(text[done:start])
            done = end
        k = text.find("#", max(k + 1, done))
    parts.append(text[done:])
    return "".join(parts)


def _other_breaks(text: str) -> bool:
    """Whether ``text`` holds a line break of str.splitlines() that numpy's reader does not
    split at: one of :data:`_OTHER_BREAKS`, or a ``\r`` not followed by ``\n``."""
    return any(c in text for c in _OTHER_BREAKS) or text.count("\r") != text.count("\r\n")


def _fast_rows(text: str) -> np.ndarray | None:
    """A well-formed map's values (n x 3), read by numpy's C reader, or None where
    :func:`_checked_rows` must look.

    A map is 16,000 rows; checking each cell in Python took 0.3 s of every
    process that loads the bundled e2o, splitting it into Python floats
    still 30-60 ms, and this reader 35 ms while it scanned the text with
    regular expressions; now 18 ms, 14 of them numpy's reader (issue 15). Here the whole-line comments are blanked (they may
    hold anything), the rest must be ASCII without ``_``, ``#`` or a line break
    numpy does not know (``float`` reads "1_0", "١٢" and "１２"; the checked
    reader takes ``#`` only as a whole line), the header must be evsim's,
    :func:`numpy.loadtxt` must read three fields on every line, and the values
    are checked as arrays (finite, 0 <= speed and |torque| within their bounds,
    0 <= eta <= 1). Any doubt
    returns None, and the row-by-row reader runs instead to name the row and
    the value: the same map or the same error.
    """
    body = _blank_comments(text) if "#" in text else text
    header = _FIRST_LINE.search(body)
    if header is None or tuple(c.strip() for c in header.group(0).split(",")) != HEADER:
        return None
    data = body[header.end() :]
    if not data.isascii() or "_" in data or "#" in data or _other_breaks(text):
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "input contained no data" is a doubt too
            values = np.loadtxt(io.StringIO(data), delimiter=",", dtype=float, ndmin=2)
    except (ValueError, UserWarning):
        return None
    if values.shape[0] < 1 or values.shape[1] != 3:
        return None
    n, t, eta = values[:, 0], values[:, 1], values[:, 2]
    if not (
        np.isfinite(values).all()
        and ((n >= 0) & (n <= MAX_SPEED_RPM) & (np.abs(t) <= MAX_TORQUE_NM)).all()
        and ((eta >= 0) & (eta <= 1)).all()
    ):
        return None
    return values


def _data_lines(text: str) -> np.ndarray:
    """The line numbers of a map's grid rows (for messages: only an error needs them)."""
    lines = [
        i
        for i, line in enumerate(text.splitlines(), start=1)
        if (s := line.strip()) and not s.startswith("#")
    ]
    return np.array(lines[1:])


def _checked_rows(p: Path, text: str) -> list[tuple[int, float, float, float]]:
    """Every grid row of the map, each cell checked; the first fault is a MapError naming it."""
    rows: list[tuple[int, float, float, float]] = []
    header_seen = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        try:  # CSV quoting, as the cycle reader takes it ("speed_rpm","torque_nm",...)
            cells = [c.strip() for c in next(csv.reader([s], strict=True))]
        except csv.Error as e:
            raise MapError(
                f"malformed CSV ({e})",
                file=p,
                key=f"row {lineno}",
                expected="comma-separated fields",
            ) from None
        if not header_seen:
            if tuple(cells) != HEADER:
                # quote a header that looks like one; a file that is not a CSV is not echoed
                parts = [c.strip().strip('"') for c in re.split(r"[;\t]", s)]
                other = ";" if ";" in s else "\t" if "\t" in s else ""
                if other and tuple(parts) == HEADER:  # a spreadsheet's export in its locale
                    raise MapError(
                        f"columns separated by {'semicolons' if other == ';' else 'tabs'}",
                        file=p,
                        key=f"row {lineno}",
                        value=s,
                        expected=f"{','.join(HEADER)}, the columns separated by commas",
                    )
                # a map's own words with units, capitals or per cent ("Speed [rpm]"): safe to
                # quote, and what the names must be is said
                words = [re.sub(r"[^a-z]", "", c.lower())[:5] for c in cells]
                ours = words[:3] == ["speed", "torqu", "effic"]
                raise MapError(
                    "wrong header" if quotable(cells) or ours else "not a motor map CSV header",
                    file=p,
                    key=f"row {lineno}",
                    value=s if quotable(cells) or ours else None,
                    expected=",".join(HEADER)
                    + (
                        " (these names exactly: the unit is in the name, efficiency a fraction 0-1)"
                        if ours
                        else ""
                    ),
                )
            header_seen = True
            continue
        if len(cells) != 3:
            raise MapError(
                f"{len(cells)} fields", file=p, key=f"row {lineno}", value=s, expected="3 fields"
            )
        vals: list[float] = []
        for name, c in zip(HEADER, cells, strict=True):
            try:
                if "_" in c or not c.isascii():  # float() reads "1_0", "١٢" and "１２"
                    raise ValueError(c)
                x = float(c)
            except ValueError:
                raise MapError(
                    "not a number",
                    file=p,
                    key=f"row {lineno}, column {name}",
                    value=c,
                    expected="a decimal number (ASCII digits)",
                ) from None
            if not math.isfinite(x):
                raise MapError(
                    "not finite",
                    file=p,
                    key=f"row {lineno}, column {name}",
                    value=c,
                    expected="a finite number (nan and inf are not allowed)",
                )
            vals.append(x)
        n, t, eta = vals
        if n < 0:
            raise MapError(
                "negative speed",
                file=p,
                key=f"row {lineno}, column speed_rpm",
                value=cells[0],
                expected="a speed >= 0 rpm (the map covers |n|)",
            )
        if n > MAX_SPEED_RPM or abs(t) > MAX_TORQUE_NM:
            col, unit, limit = (
                ("speed_rpm", "rpm", MAX_SPEED_RPM)
                if n > MAX_SPEED_RPM
                else ("torque_nm", "N m", MAX_TORQUE_NM)
            )
            raise MapError(
                "beyond any traction motor",
                file=p,
                key=f"row {lineno}, column {col}",
                value=cells[0] if col == "speed_rpm" else cells[1],
                expected=f"at most {limit:,.0f} {unit} in magnitude (a unit mix-up?)",
            )
        if not 0.0 <= eta <= 1.0:
            raise MapError(
                "efficiency outside [0, 1]",
                file=p,
                key=f"row {lineno}, column efficiency",
                value=cells[2],
                expected="a fraction 0 <= eta <= 1 (0.92, not 92 %)",
            )
        rows.append((lineno, n, t, eta))
    if not header_seen:
        raise MapError("no header row", file=p, expected=",".join(HEADER))
    if not rows:
        raise MapError("no grid rows", file=p, expected="at least a 2 x 2 grid")
    return rows


def _assemble(
    p: Path, raw: bytes, arr: np.ndarray, linenos: Callable[[], np.ndarray]
) -> EfficiencyMap:
    """The map from its checked rows (``linenos()``: each row's line in the file, asked for
    only to name one in an error): the motoring grid, and the mirrored recuperation one."""
    up = arr[:, 1] >= 0
    motoring = arr[up]
    regen = arr[~up]
    eff, speeds, torques = _grid(p, motoring, lambda k: int(linenos()[np.flatnonzero(up)[k]]))
    regen_eff = None
    if regen.size:
        mirrored = regen.copy()
        mirrored[:, 1] = -mirrored[:, 1]
        rows = np.flatnonzero(~up)
        if torques[0] == 0.0:
            # the 0 N m rows (where no power flows) are both quadrants' edge: a measured map
            # holds them once, among the motoring rows, and the recuperation grid takes them too
            zero = np.flatnonzero(arr[:, 1] == 0.0)
            mirrored = np.concatenate((arr[zero], mirrored))
            rows = np.concatenate((zero, rows))
        regen_eff, s2, t2 = _grid(p, mirrored, lambda k: int(linenos()[rows[k]]))
        same = (
            s2.shape == speeds.shape
            and t2.shape == torques.shape
            and np.array_equal(s2, speeds)
            and np.allclose(t2, torques, rtol=0, atol=0.5)
        )
        if not same:
            raise MapError(
                f"negative-torque rows do not mirror the positive grid ({s2.size} speeds x "
                f"|torques| {_few(t2)} N m against {speeds.size} x {_few(torques)} N m)",
                file=p,
                expected="the same speeds and |torques| as the motoring rows (the 0 N m row, "
                "if any, serves both)",
            )
    digest = hashlib.sha256(raw).hexdigest()
    return EfficiencyMap(speeds, torques, eff, regen_eff, source=f"{p} (sha256 {digest[:12]})")


def _few(x: np.ndarray, most: int = 6) -> str:
    """An axis for a message: its values, or its count and ends when there are many."""
    if x.size <= most:
        return ", ".join(f"{v:g}" for v in x)
    return f"{x.size} from {x[0]:g} to {x[-1]:g}"


def _sorted_unique(x: np.ndarray) -> np.ndarray:
    """``np.unique(x)`` for a float array without NaN, without importing ``numpy.ma`` (15-60 ms a process)."""
    s = np.sort(x)
    return s[np.concatenate(([True], s[1:] != s[:-1]))] if s.size else s


def _grid(
    p: Path, pts: np.ndarray, line_of: Callable[[int], int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The efficiency table of the points ``pts`` (speed, torque, eta), their axes;
    ``line_of(k)``: the file's line of point ``k``."""
    speeds = _sorted_unique(pts[:, 0])
    torques = _sorted_unique(pts[:, 1])
    if speeds.size < 2 or torques.size < 2:
        raise MapError(
            f"grid is {speeds.size} speed(s) x {torques.size} torque(s)",
            file=p,
            expected="at least 2 speeds and 2 torques",
        )
    i = np.searchsorted(speeds, pts[:, 0])
    j = np.searchsorted(torques, pts[:, 1])
    eff = np.full((speeds.size, torques.size), np.nan)
    cell = i * torques.size + j
    counts = np.bincount(cell, minlength=eff.size)
    if (counts > 1).any():  # the first row that repeats a point seen before it
        order = np.argsort(cell, kind="stable")
        repeat = order[1:][cell[order][1:] == cell[order][:-1]]
        k = int(repeat.min())
        raise MapError(
            "duplicate grid point",
            file=p,
            key=f"row {line_of(k)}",
            value=(float(pts[k, 0]), float(pts[k, 1])),
            expected="each (speed, torque) once",
        )
    eff.flat[cell] = pts[:, 2]
    seen = (counts == 1).reshape(eff.shape)
    if not seen.all():
        a, b = (int(x[0]) for x in np.nonzero(~seen))
        raise MapError(
            f"not a rectangular grid: {int(seen.sum())} points for {speeds.size} speeds x "
            f"{torques.size} torques; no row for speed_rpm = {speeds[a]:g}, torque_nm = {torques[b]:g}",
            file=p,
            expected="every speed with every torque exactly once",
        )
    return eff, speeds, torques


def grid_row(path: str | Path, speed_rpm: float, torque_nm: float) -> int | None:
    """The line number of the row of grid point (speed, torque) in a map file read before.

    Only error messages use it (the map keeps values, not rows); None if not found.
    """
    try:
        text = Path(path).read_bytes().decode("utf-8").removeprefix("\ufeff")
    except (OSError, UnicodeDecodeError):
        return None
    for lineno, line in enumerate(text.splitlines(), start=1):
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 3:
            continue
        try:
            n, t = float(cells[0]), float(cells[1])
        except ValueError:
            continue
        if n == speed_rpm and t == torque_nm:
            return lineno
    return None


def write_map_csv(path: str | Path, emap: EfficiencyMap, comment: str = "") -> None:
    """Write a map in the format :func:`read_map_csv` reads (motoring quadrant)."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines.append(",".join(HEADER))
    for i, n in enumerate(emap.speed_rpm):
        for j, t in enumerate(emap.torque_nm):
            lines.append(f"{n:g},{t:g},{emap.efficiency[i, j]:.5f}")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
