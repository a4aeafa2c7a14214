"""A logged trip's notes from its dataset's trips.csv (evsim.inputs.trip_notes).

Exact assertions: the notes are read from text, so each value is what the row says.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from evsim.errors import CycleError
from evsim.inputs.trip_notes import trip_notes

REPO = Path(__file__).resolve().parents[2]
BUNDLED = REPO / "cycles" / "measured" / "tum_i3"

HEADER = "trip,season,weather,note\n"


def dataset(tmp_path: Path, rows: str, *, header: str = HEADER, beside: bool = False) -> Path:
    """A trip file ``trips/TripX01.csv`` and an index (one folder up, or ``beside`` it)."""
    trips = tmp_path / "trips"
    trips.mkdir()
    trip = trips / "TripX01.csv"
    trip.write_text("time_s,speed_kmh\n0,0\n1,1\n", encoding="utf-8")
    (trips if beside else tmp_path).joinpath("trips.csv").write_text(header + rows, "utf-8")
    return trip


def test_bundled_index_gives_the_rain_and_the_loads_its_notes_say():
    got = {
        p.stem: (n.road_wet, n.payload_kg)
        for p in sorted((BUNDLED / "trips").glob("*.csv"))
        if (n := trip_notes(p)) is not None
    }
    assert len(got) == 20  # every bundled trip has its row
    assert sorted(k for k, (wet, _) in got.items() if wet) == ["TripA16", "TripB02"]
    assert {k: kg for k, (_, kg) in got.items() if kg is not None} == {
        "TripB25": 70.0,
        "TripB33": 160.0,
        "TripB34": 160.0,
    }


def test_a_quoted_weather_with_a_comma_and_its_line(tmp_path):
    trip = dataset(tmp_path, 'TripA01,summer,sunny,\nTripX01,winter,"dark, little rainy",\n')
    n = trip_notes(trip)
    assert n is not None
    assert (n.weather, n.road_wet, n.payload_kg, n.line) == ("dark, little rainy", True, None, 3)
    assert n.index == tmp_path / "trips.csv"


@pytest.mark.parametrize(
    ("weather", "wet"),
    [
        ("rainy", True),
        ("Light DRIZZLE", True),
        ("showers later", True),
        ("snow", True),
        ("sleet", True),
        ("wet road", True),
        ("sunny", False),
        ("slightly cloudy", False),
        ("sunrise", False),
        ("between", False),  # "wet" only as a word
        ("", None),
    ],
)
def test_which_weather_makes_the_road_wet(tmp_path, weather, wet):
    trip = dataset(tmp_path, f"TripX01,summer,{weather},\n")
    n = trip_notes(trip)
    assert n is not None
    assert n.road_wet is wet


@pytest.mark.parametrize(
    ("note", "kg"),
    [
        ("+ 160 kg", 160.0),
        ("+70kg", 70.0),
        ("+ 12.5 KG, rush hour", 12.5),
        ("+ 70 kg + 90 kg", 160.0),
        ("Rush Hour", None),
        ("- 70 kg", None),  # a load taken out is not a payload
        ("160 kg", None),  # not said as extra
        ("", None),
    ],
)
def test_extra_load_from_the_note(tmp_path, note, kg):
    trip = dataset(tmp_path, f'TripX01,winter,cloudy,"{note}"\n')
    n = trip_notes(trip)
    assert n is not None
    assert n.payload_kg == kg


def test_an_index_in_the_trips_own_folder(tmp_path):
    trip = dataset(tmp_path, "TripX01,summer,rainy,\n", beside=True)
    n = trip_notes(trip)
    assert n is not None
    assert n.road_wet
    assert n.index == trip.parent / "trips.csv"


@pytest.mark.parametrize(
    ("header", "rows"),
    [
        (HEADER, "TripA01,summer,rainy,\n"),  # not listed
        ("name,weather\n", "TripX01,rainy\n"),  # some other table: no trip column
        ("", ""),  # empty file
    ],
)
def test_no_row_for_the_trip_is_no_notes(tmp_path, header, rows):
    assert trip_notes(dataset(tmp_path, rows, header=header)) is None


def test_no_index_is_no_notes(tmp_path):
    trip = tmp_path / "TripX01.csv"
    trip.write_text("time_s,speed_kmh\n0,0\n", encoding="utf-8")
    assert trip_notes(trip) is None


def test_an_index_that_is_not_utf8_names_itself(tmp_path):
    trip = dataset(tmp_path, "")
    (tmp_path / "trips.csv").write_bytes(b"trip,weather\nTripX01,r\xe9gen\n")
    with pytest.raises(CycleError) as e:
        trip_notes(trip)
    msg = str(e.value)
    assert str(tmp_path / "trips.csv") in msg
    assert "UTF-8" in msg
    assert "trip_notes" in msg


def test_an_index_with_a_broken_quote_names_itself(tmp_path):
    trip = dataset(tmp_path, 'TripX01,summer,"rainy,\n')
    with pytest.raises(CycleError) as e:
        trip_notes(trip)
    assert str(tmp_path / "trips.csv") in str(e.value)
    assert "not valid CSV" in str(e.value)


def test_a_bundled_trip_by_its_source_and_cycles_without_notes():
    n = trip_notes("bundled:tum_i3/TripB33")
    assert n is not None
    assert (n.payload_kg, n.season, n.index) == (160.0, "winter", BUNDLED / "trips.csv")
    assert trip_notes("bundled:nedc") is None  # a drive cycle: no index
    assert trip_notes("constant:50") is None


@pytest.mark.parametrize(
    ("note", "total"),
    [
        ("+ 99999999 kg", "1e+08"),
        ("+ " + "9" * 400 + " kg", "inf"),
        ("+ 60000 kg + 50000 kg", "110000"),
    ],
)
def test_an_extra_load_beyond_loads_payload_kgs_bound_is_refused(tmp_path, note, total):
    """BUG (probe): a note's '+ N kg' skipped the bound a scenario's payload_kg has
    (<= 100,000 kg): 1e8 kg ran as a 100,000-tonne car, 400 nines (inf) crashed the report.
    Now one line names the index file, its line and the total; 100,000 kg itself is fine."""
    trip = dataset(tmp_path, f'TripX01,winter,cloudy,"{note}"\n')
    with pytest.raises(CycleError) as e:
        trip_notes(trip)
    msg = str(e.value)
    assert msg.startswith(
        f"{tmp_path / 'trips.csv'}: line 2: the note's extra load adds up to {total} kg"
    )
    assert "at most 100000 kg" in msg
    assert "loads.trip_notes = 'ignore'" in msg
    (tmp_path / "trips.csv").write_text(HEADER + 'TripX01,winter,cloudy,"+ 100000 kg"\n', "utf-8")
    assert trip_notes(trip).payload_kg == 100000.0
