"""The BMW i3 preset on logged trips, end to end through the command line (issue 13).

A scenario in a temporary folder outside the repository names two TUM trips by
absolute path (TripB37 with a 70 kg payload, TripA22) and runs them with the
measured and with the modelled HVAC; the results are checked against what this
file computes from the trip CSVs itself. Also: the preset's fitted values have
sources, asking for an HVAC load the input or the vehicle cannot give is an
input error, and a summer trip whose heater signal fails the plausibility check
says so.

Tolerances:

* ``TRAPEZOID`` 1e-9 relative: the measured pack energy against this file's own
  trapezoid rule over U I (the same sums in a possibly different order);
* ``HVAC`` 1e-6 relative: the simulated HVAC energy against this file's own sum
  of the HVAC model (or the logged power) over the steps;
* exact equality for the mass (vehicle mass + payload, one float addition).
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest

from evsim.cli import main
from evsim.inputs.vehicle import load_vehicle
from evsim.physics.equation import elementwise
from evsim.physics.hvac import hvac_power_w

REPO = Path(__file__).resolve().parents[2]
TRIPS = REPO / "cycles" / "measured" / "tum_i3" / "trips"
PRESET = "bmw_i3_60ah"
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html", "-q")
TRAPEZOID = 1e-9
HVAC = 1e-6
PAYLOAD_KG = 70.0


def scenario_text(hvac: str) -> str:
    return f"""\
[scenario]
name = "i3_two_trips_{hvac}"

[vehicle]
preset = "{PRESET}"

[loads]
hvac = "{hvac}"

[[runs]]
id = "B37"
cycle = "{TRIPS / "TripB37.csv"}"
repeat = false
loads = {{ payload_kg = {PAYLOAD_KG} }}

[[runs]]
id = "A22"
cycle = "{TRIPS / "TripA22.csv"}"
repeat = false
"""


def read_trip(name: str) -> dict[str, np.ndarray]:
    """The trip CSV's columns, empty cells bridged linearly from their neighbours."""
    data = np.genfromtxt(TRIPS / f"{name}.csv", delimiter=",", names=True, dtype=float)
    t = data["time_s"]
    out = {"time_s": t}
    for col in data.dtype.names:
        y = data[col]
        ok = np.isfinite(y)
        out[col] = np.interp(t, t[ok], y[ok]) if ok.any() else y
    return out


def run_cli(folder: Path, text: str) -> tuple[int, Path]:
    """Write the scenario into ``folder`` and run ``evsim SCENARIO --out folder/out``."""
    folder.mkdir(parents=True, exist_ok=True)
    assert REPO not in folder.resolve().parents  # outside the repository
    scenario = folder / "scenario.toml"
    scenario.write_text(text)
    out = folder / "out"
    return main([str(scenario), "--out", str(out), *NO_EXTRAS]), out


def outputs(out: Path) -> tuple[dict, dict]:  # type: ignore[type-arg]
    """results.json's runs by id, and each run's mass [kg] from its time series."""
    results = json.loads((out / "results.json").read_text())
    runs = {r["id"]: r for r in results["runs"]}
    mass = {rid: pq.read_table(out / "timeseries" / f"{rid}.parquet")["mass_kg"] for rid in runs}
    return runs, {rid: np.unique(np.asarray(m)) for rid, m in mass.items()}


@pytest.fixture(scope="module")
def i3():  # type: ignore[no-untyped-def]
    return load_vehicle(PRESET)


@pytest.fixture(scope="module", params=["measured", "model"])
def two_trips(request, tmp_path_factory):  # type: ignore[no-untyped-def]
    """(hvac mode, exit status, runs by id, masses by id) of the two-trip scenario."""
    rc, out = run_cli(tmp_path_factory.mktemp(f"i3_{request.param}"), scenario_text(request.param))
    runs, mass = outputs(out) if rc == 0 else ({}, {})
    return request.param, rc, runs, mass


# --------------------------------------------------------------------------- the preset


def test_preset_loads_with_its_state_dependent_pack(i3):
    spec = tomllib.loads(Path(i3.file).read_text())
    ba = i3.battery
    np.testing.assert_array_equal(ba.ocv_table.x, spec["battery"]["ocv_table"]["soc"])
    np.testing.assert_array_equal(ba.ocv_table.y, spec["battery"]["ocv_table"]["ocv_v"])
    rt = spec["battery"]["resistance_table"]
    np.testing.assert_array_equal(ba.resistance_table.z, rt["resistance_ohm"])
    ct = spec["battery"]["charge_limit"]
    np.testing.assert_array_equal(ba.charge_limit.z, ct["max_charge_power_w"])
    assert ba.charge_limit.z.shape == (len(ct["soc"]), len(ct["temperature_c"]))
    assert i3.hvac_model is not None
    assert i3.hvac_model.heating_w_per_k == spec["auxiliary"]["hvac_model"]["heating_w_per_k"]
    assert i3.chassis.mass_kg == spec["vehicle"]["mass_kg"]
    assert i3.auxiliary_w == spec["auxiliary"]["power_w"]


#: What the preset's header says is fitted: the battery, auxiliary and HVAC sub-models and the
#: drive's unknowns (rolling resistance, drivetrain losses, recuperation share).
FITTED = (
    "battery.capacity_ah",
    "battery.ocv_table",
    "battery.resistance_table",
    "battery.charge_limit",
    "auxiliary.power_w",
    "auxiliary.cold_w_per_k",
    "auxiliary.hvac_model",
    "tyres.rolling_f0",
    "tyres.rolling_temperature_coefficient_per_k",
    "tyres.rolling_wet_factor",
    "drivetrain.gearbox_efficiency",
    "regen.fraction",
)


def commented_fitted_paths(text: str) -> list[str]:
    """Parameter paths whose line (or table header) has a comment calling the value fitted."""
    paths, table = [], ""
    for line in text.splitlines():
        code, _, comment = line.partition("#")
        header = re.match(r"\s*\[([\w.]+)\]", code)
        if header:
            table = header.group(1)
            path = table
        else:
            key = re.match(r"\s*([A-Za-z_]\w*)\s*=", code)
            if not key or table in ("", "sources"):
                continue
            path = f"{table}.{key.group(1)}"
        if re.search(r"\bfitted\b", comment, re.I) and not re.search(r"not fitted", comment, re.I):
            paths.append(path)
    return paths


def test_every_fitted_value_has_a_source(i3):
    text = Path(i3.file).read_text()
    fitted = set(FITTED) | set(commented_fitted_paths(text))
    assert "tyres.rolling_f0" in commented_fitted_paths(text)  # the scan finds them
    for path in sorted(fitted):
        # a table's source covers its columns
        covering = [k for k in i3.sources if path == k or path.startswith(k + ".")]
        assert covering, f"{path} is fitted but has no entry in [sources]"
        assert all(i3.sources[k].strip() for k in covering), path
    # and every source names a parameter the vehicle has (a typo would hide a missing one)
    for key in i3.sources:
        assert any(p == key or p.startswith(key + ".") for p in i3.parameters), key


# --------------------------------------------------------------------------- two trips


def test_two_trips_run_outside_the_repository(two_trips):
    hvac, rc, runs, _ = two_trips
    assert rc == 0
    assert set(runs) == {"B37", "A22"}
    for r in runs.values():
        assert isinstance(r["measured"]["energy_wh"], float)
        assert isinstance(r["simulated"]["energy_wh"], float)
        assert r["simulated"]["hvac"] == hvac
        assert r["stop_reason"] == "end of input"


@pytest.mark.parametrize("trip", ["B37", "A22"])
def test_measured_energy_is_the_trapezoid_of_u_times_i(two_trips, trip):
    _, rc, runs, _ = two_trips
    assert rc == 0
    log = read_trip(f"Trip{trip}")
    t = log["time_s"]
    energy_wh = np.trapezoid(log["battery_voltage_v"] * log["battery_current_a"], t) / 3600.0
    r = runs[trip]
    assert r["simulated"]["duration_s"] == pytest.approx(t[-1] - t[0], rel=1e-12)
    assert r["measured"]["energy_wh"] == pytest.approx(energy_wh, rel=TRAPEZOID)


def test_payload_is_in_the_runs_mass(two_trips, i3):
    _, rc, runs, mass = two_trips
    assert rc == 0
    assert runs["B37"]["payload_kg"] == PAYLOAD_KG
    assert runs["A22"]["payload_kg"] == 0.0
    np.testing.assert_array_equal(mass["B37"], [i3.chassis.mass_kg + PAYLOAD_KG])
    np.testing.assert_array_equal(mass["A22"], [i3.chassis.mass_kg])


@pytest.mark.parametrize("trip", ["B37", "A22"])
def test_simulated_hvac_energy(two_trips, i3, trip):
    """Each step holds its first sample's value: the logged heater + compressor power, or the
    HVAC model at the logged ambient temperature."""
    hvac, rc, runs, _ = two_trips
    assert rc == 0
    log = read_trip(f"Trip{trip}")
    dt = np.diff(log["time_s"])
    sim = runs[trip]["simulated"]
    if hvac == "model":
        hv = i3.hvac_model
        coeffs = (
            hv.heating_threshold_c,
            hv.heating_w_per_k,
            hv.heating_max_w,
            hv.cooling_threshold_c,
            hv.cooling_w_per_k,
            hv.cooling_max_w,
        )
        power = elementwise(hvac_power_w, log["ambient_temperature_c"][:-1], *coeffs)
    else:
        assert sim["hvac_note"] is None  # these two trips' heater signals are plausible
        power = np.maximum(log["heating_power_w"], 0.0) + np.maximum(log["aircon_power_w"], 0.0)
        power = power[:-1]
    expected_wh = float(np.sum(power * dt)) / 3600.0
    assert expected_wh > 10.0  # both trips draw HVAC power
    assert sim["hvac_wh"] == pytest.approx(expected_wh, rel=HVAC)


# --------------------------------------------------------------------------- input errors


def one_run(vehicle: str, cycle: str, hvac: str) -> str:
    return f"""\
[scenario]
name = "hvac_error"

[vehicle]
preset = "{vehicle}"

[[runs]]
id = "r"
cycle = "{cycle}"
repeat = false
loads = {{ hvac = "{hvac}" }}
"""


@pytest.mark.parametrize(
    ("vehicle", "cycle", "hvac"),
    [
        (PRESET, "nedc", "measured"),  # a plain cycle has no logged HVAC power
        ("e2o", "nedc", "model"),  # the e2o has no HVAC model
        ("e2o", str(TRIPS / "TripB37.csv"), "model"),  # nor on a logged trip
    ],
)
def test_an_hvac_load_the_run_cannot_give_is_an_input_error(tmp_path, capsys, vehicle, cycle, hvac):
    rc, out = run_cli(tmp_path, one_run(vehicle, cycle, hvac))
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "loads.hvac" in err
    assert f"'{hvac}'" in err
    assert "Traceback" not in err
    assert not (out / "results.json").exists()


def test_implausible_summer_heater_is_reported(tmp_path):
    """TripA06 (summer, 26.5 °C): its logged heater power exceeds the pack's whole draw at
    standstill; the run says so and uses the model's heating half instead."""
    rc, out = run_cli(tmp_path, one_run(PRESET, str(TRIPS / "TripA06.csv"), "measured"))
    assert rc == 0
    runs, _ = outputs(out)
    note = runs["r"]["simulated"]["hvac_note"]
    assert isinstance(note, str)
    assert "heating_power_w" in note
    assert "HVAC model" in note


def test_real_trips_do_not_drown_in_warnings(two_trips):
    """The logged trips carry no warning they do not deserve (issue 14, item 4).

    The i3 preset is a road car (no implausible value), the trips stay below its
    150 km/h top speed, they end with their input without a stop asked for, and
    TripB37 and TripA22 have no hole longer than the 5 s gap limit.
    """
    _, rc, runs, _ = two_trips
    assert rc == 0
    for r in runs.values():
        assert r["warnings"] == [], r["warnings"]
        assert not [e for e in r["events"] if e["kind"] == "data_gap"]


def test_no_bundled_trip_has_a_gap_to_warn_of():
    """The 20 TUM trips are logged at 1 Hz with no hole over the 5 s limit: no gap warning."""
    from evsim.inputs.cycles import bundled_trip_names, resolve_cycle
    from evsim.inputs.trips import MAX_GAP_S
    from evsim.runs.results import gap_warnings

    names = bundled_trip_names()
    assert len(names) == 20
    for name in names:
        c = resolve_cycle(name)
        assert float(np.diff(c.time_s).max()) <= MAX_GAP_S, name  # this file's own count
        assert (c.gaps, gap_warnings(c)) == ((), []), name
