"""A logged trip's notes: its weather and extra load, from the index its dataset keeps beside it.

A dataset of logged trips often lists them in one table: the TUM BMW i3
dataset (``cycles/measured/tum_i3/``) keeps its trips as ``trips/TripA16.csv``
and, one folder up, ``trips.csv`` with a row per trip giving the ``weather``
("rainy", "dark, little rainy", "sunny", ...) and a free ``note`` ("+ 160 kg",
"Rush Hour"). Two of those facts change what the car draws and no logged
column carries them: a wet road (the tread displaces water: the rolling
coefficient times ``tyres.rolling_wet_factor``, see
:func:`evsim.physics.road_load.rolling_coefficient_wet`) and an extra load
in the car. :func:`trip_notes` finds a trip's row and reads both, so that a
run of a logged trip gets them without the scenario spelling them out.

What is read, and nothing else:

* ``weather``: the road is wet when the text names rain, drizzle, showers,
  sleet, snow or a wet road (:data:`WET_WEATHER`, case-insensitive); any other
  text is a dry road; an empty cell says nothing (None).
* ``note``: each ``+ N kg`` in it (:data:`EXTRA_LOAD`) is a payload of N kg;
  several add up; a note without one says nothing (None).

The index is looked for as :data:`TRIP_INDEX` in the trip file's own folder,
then in the folder above; the row is the one whose ``trip`` cell is the file's
name without ``.csv``. A folder without an index, or an index without a
``trip`` column or without this trip, gives None: the index is optional, and
a file of the same name that is some other table is not one. An index that
cannot be read as CSV (not UTF-8, a broken quote) is an error naming it. The
measured totals an index may also carry (``energy_wh_measured``, ...) are
never read: a run's references come from its own log.

Which run takes what, and how a scenario turns it off, is
:func:`evsim.runs.runner.apply_trip_notes`'s; results.json says what was read
and what was applied (``runs[].simulated.trip_notes``).
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

from evsim.errors import CycleError
from evsim.inputs.cycles import bundled_trip_file

__all__ = ["EXTRA_LOAD", "TRIP_INDEX", "WET_WEATHER", "TripNotes", "trip_file", "trip_notes"]

#: The file name of a dataset's trip index (the TUM dataset's).
TRIP_INDEX = "trips.csv"
#: Weather words that make the road wet (matched anywhere in the cell, any case).
WET_WEATHER = re.compile(r"rain|drizzl|shower|sleet|snow|\bwet\b", re.IGNORECASE)
#: An extra load in a note: ``+ 160 kg``, ``+70kg``, ``+ 12.5 kg``.
EXTRA_LOAD = re.compile(r"\+\s*(\d+(?:\.\d+)?)\s*kg\b", re.IGNORECASE)
#: The most a note's extra loads may add up to [kg]: the bound of ``loads.payload_kg``,
#: which the note stands for (a scenario's own 1e8 kg is refused; a note's must be too).
MAX_EXTRA_LOAD_KG = 1e5
#: The largest index read [bytes]: a trip index is a few kB; a larger file is not one.
MAX_INDEX_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class TripNotes:
    """What a trip's index row says (see the module's docstring).

    Attributes
    ----------
    index : the ``trips.csv`` the row is in.
    line : the row's (last) line in that file (1 = the header).
    weather, note : the row's cells as written ("" where absent).
    season : the ``season`` cell in lower case ("" where absent): the report groups by it.
    road_wet : True or False from ``weather``; None when it is empty.
    payload_kg : the extra load from ``note`` [kg]; None when it names none.
    """

    index: Path
    line: int
    weather: str
    note: str
    season: str
    road_wet: bool | None
    payload_kg: float | None

    def to_dict(self) -> dict[str, object]:
        return {
            "index": str(self.index),
            "line": self.line,
            "weather": self.weather,
            "note": self.note,
            "season": self.season,
            "road_wet": self.road_wet,
            "payload_kg": self.payload_kg,
        }


def trip_file(source: str | Path) -> Path | None:
    """The file of a cycle's ``source``: a path as it is, a bundled trip's file in the
    package (``bundled:tum_i3/TripA16``), None for a bundled cycle or a constant speed."""
    src = str(source)
    if src.startswith("bundled:"):
        name = src.removeprefix("bundled:")
        return bundled_trip_file(name) if name.count("/") == 1 else None
    if src.startswith("constant:") or not src:
        return None
    return Path(src)


def _index_for(trip_file: Path) -> Path | None:
    for folder in (trip_file.parent, trip_file.parent.parent):
        p = folder / TRIP_INDEX
        if p.is_file() and p.resolve() != trip_file.resolve():
            return p
    return None


def trip_notes(source: Path | str) -> TripNotes | None:
    """The notes of a logged trip from its dataset's index; None if none lists it.

    ``source``: the trip file, or a cycle's ``source`` (:func:`trip_file`).
    """
    trip = trip_file(source)
    if trip is None:
        return None
    index = _index_for(trip)
    if index is None:
        return None
    try:
        if index.stat().st_size > MAX_INDEX_BYTES:
            return None
        text = index.read_text(encoding="utf-8-sig")
        rows = csv.reader(io.StringIO(text, newline=""), strict=True)
        header = next(rows, None)
        if header is None:
            return None
        names = [h.strip().lower() for h in header]
        if "trip" not in names:
            return None
        col = {n: i for i, n in reversed(list(enumerate(names)))}
        for row in rows:
            if len(row) > col["trip"] and row[col["trip"]].strip() == trip.stem:
                return _notes(index, rows.line_num, row, col)
    except UnicodeDecodeError as e:
        raise CycleError(
            "the trip index beside the logged trip is not UTF-8 text",
            file=index,
            value=f"byte {e.start}",
            expected=f"a UTF-8 CSV with a 'trip' column, or loads.trip_notes = 'ignore' "
            f"for the run of {trip.name}",
        ) from None
    except csv.Error as e:
        raise CycleError(
            f"the trip index beside the logged trip is not valid CSV ({e})",
            file=index,
            expected=f"a CSV with a 'trip' column, or loads.trip_notes = 'ignore' "
            f"for the run of {trip.name}",
        ) from None
    return None


def _notes(index: Path, line: int, row: list[str], col: dict[str, int]) -> TripNotes:
    def cell(name: str) -> str:
        i = col.get(name)
        return row[i].strip() if i is not None and i < len(row) else ""

    weather, note, season = cell("weather"), cell("note"), cell("season").lower()
    loads = [float(m) for m in EXTRA_LOAD.findall(note)]
    if loads and not sum(loads) <= MAX_EXTRA_LOAD_KG:  # a digit string of 400 nines is inf
        raise CycleError(
            f"line {line}: the note's extra load adds up to {sum(loads):g} kg",
            file=index,
            value=note,
            expected=f"at most {MAX_EXTRA_LOAD_KG:g} kg ('+ 160 kg'), as loads.payload_kg, or "
            f"loads.trip_notes = 'ignore' for the run of {row[col['trip']].strip()}",
        )
    return TripNotes(
        index=index,
        line=line,
        weather=weather,
        note=note,
        season=season,
        road_wet=bool(WET_WEATHER.search(weather)) if weather else None,
        payload_kg=sum(loads) if loads else None,
    )
