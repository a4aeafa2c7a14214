"""The bundled e2o vehicle file and the vehicle loader (overrides, errors).

Parameter values are compared exactly (they are typed-in inputs, not results)
except the computed tyre diameter (1e-12 relative) and the derived top speed
(0.1 % of the maker's 81 km/h).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from evsim.errors import InputError, ScenarioError
from evsim.inputs.vehicle import bundled_vehicle_names, load_vehicle, parameter_paths

REPO = Path(__file__).resolve().parents[2]

# PAPER.md "Vehicle" table: file path -> value
PAPER_TABLE_I = {
    "vehicle.mass_kg": 1000.0,
    "vehicle.frontal_area_m2": 2.36,
    "vehicle.drag_coefficient": 0.3,
    "vehicle.rotating_mass_factor": 1.1,
    "environment.gravity_mps2": 9.81,
    "environment.air_density_kgpm3": 1.2,
    "tyres.rolling_f0": 0.009,
    "tyres.rolling_f1": 0.0015,
    "tyres.rolling_f4": 0.0012,
    "tyres.bearing_k_b": 0.005,
    "drivetrain.gear_ratio": 8.59,
    "drivetrain.gearbox_efficiency": 0.98,
    "motor.torque_max_nm": 53.0,
    "auxiliary.power_w": 350.0,
    "battery.open_circuit_voltage_v": 53.6,
    "battery.resistance_ohm": 0.008,
    "battery.capacity_ah": 200.0,
    "vehicle.top_speed_kmh": 81.0,
    "vehicle.acceleration_0_60_s": 11.5,
}


def test_e2o_is_bundled():
    assert "e2o" in bundled_vehicle_names()


def test_e2o_components_hold_the_papers_values(e2o):
    assert e2o.chassis.mass_kg == 1000.0
    assert e2o.chassis.frontal_area_m2 == 2.36
    assert e2o.chassis.drag_coefficient == 0.3
    assert e2o.chassis.rotating_mass_factor == 1.1
    assert e2o.environment.gravity_mps2 == 9.81
    assert e2o.environment.air_density_kgpm3 == 1.2
    assert e2o.environment.wind_mps == 0.0
    assert (e2o.tyres.f_r0, e2o.tyres.f_r1, e2o.tyres.f_r4) == (0.009, 0.0015, 0.0012)
    assert e2o.tyres.k_b == 0.005
    assert e2o.tyres.size == "155/70 R13"
    assert e2o.tyres.diameter_m == pytest.approx(0.5472, rel=1e-12)  # computed from the size
    assert e2o.tyres.radius_m == pytest.approx(0.2736, rel=1e-12)
    assert (e2o.gearbox.ratio, e2o.gearbox.efficiency) == (8.59, 0.98)
    assert e2o.motor.torque_max_nm == 53.0
    assert e2o.motor.efficiency_map is not None
    assert e2o.battery.open_circuit_voltage_v == 53.6
    assert e2o.battery.resistance_ohm == 0.008
    assert e2o.battery.capacity_c == 720000.0  # Q_N = 200 Ah
    assert e2o.battery.initial_soc == 1.0
    assert e2o.auxiliary_w == 350.0
    assert e2o.top_speed_kmh == 81.0
    assert e2o.acceleration_0_60_s == 11.5


def test_e2o_parameters_table_and_sources(e2o):
    for path, value in PAPER_TABLE_I.items():
        assert e2o.parameters[path] == value, path
        # issue 2: every parameter of PAPER.md with its source noted beside it
        assert e2o.sources.get(path), f"no source for {path}"
    assert e2o.sources.get("motor.map")
    assert e2o.sources.get("motor.power_max_w")
    assert e2o.sources.get("motor.speed_max_rpm")


def test_e2o_motor_speed_limit_is_the_81_kmh_top_speed(e2o):
    # 6746 rpm / 8.59 x pi x 0.5472 m / 60 = 22.50 m/s
    assert e2o.top_speed_from_motor_mps * 3.6 == pytest.approx(81.0, rel=1e-3)
    # maker: 53 N m to about 3400 rpm, 25.5 bhp (19.0 kW) peak
    assert e2o.motor.power_max_w == pytest.approx(19015.0, rel=1e-3)
    assert e2o.motor.base_speed_rpm == pytest.approx(3426.0, rel=1e-3)


def test_overrides_by_parameter_path():
    v = load_vehicle("e2o", {"drivetrain.gear_ratio": 10.5, "vehicle.mass_kg": 1140.0})
    assert v.gearbox.ratio == 10.5
    assert v.chassis.mass_kg == 1140.0
    assert v.parameters["drivetrain.gear_ratio"] == 10.5
    assert v.tyres.diameter_m == pytest.approx(0.5472, rel=1e-12)
    d = load_vehicle("e2o", {"tyres.diameter_m": 0.6})
    assert d.tyres.diameter_m == 0.6


def test_parameter_paths_cover_the_papers_table():
    paths = parameter_paths()
    assert set(PAPER_TABLE_I) <= set(paths)


def test_unknown_override_is_an_input_error_with_a_hint():
    with pytest.raises(ScenarioError, match="did you mean") as e:
        load_vehicle("e2o", {"drivetrain.gear_ration": 10.5})
    assert isinstance(e.value, InputError)
    assert "drivetrain.gear_ratio" in str(e.value)


def test_out_of_range_override_names_key_and_value():
    with pytest.raises(ScenarioError) as e:
        load_vehicle("e2o", {"vehicle.mass_kg": -5.0})
    msg = str(e.value)
    assert "vehicle.mass_kg" in msg
    assert "-5" in msg


def test_unknown_bundled_name():
    with pytest.raises(ScenarioError, match="unknown bundled vehicle"):
        load_vehicle("e20")


def test_vehicle_file_with_constant_efficiency(tmp_path):
    text = """
name = "test car"
[vehicle]
mass_kg = 1200.0
frontal_area_m2 = 2.0
drag_coefficient = 0.3
[tyres]
size = "205/55 R16"
rolling_f0 = 0.01
[drivetrain]
gear_ratio = 9.0
gearbox_efficiency = 0.97
[motor]
constant_efficiency = 0.9
torque_max_nm = 200.0
power_max_w = 80000.0
speed_max_rpm = 12000.0
[battery]
open_circuit_voltage_v = 350.0
resistance_ohm = 0.1
capacity_ah = 100.0
"""
    p = tmp_path / "car.toml"
    p.write_text(text)
    v = load_vehicle(str(p))
    # 16 in x 25.4 mm + 2 x 205 mm x 55 %
    assert v.tyres.diameter_m == pytest.approx(16 * 0.0254 + 2 * 0.205 * 0.55, rel=1e-12)
    assert v.motor.constant_efficiency == 0.9
    assert v.auxiliary_w == 0.0  # default
    two = tmp_path / "two.toml"
    two.write_text(
        text.replace("constant_efficiency = 0.9", 'constant_efficiency = 0.9\nmap = "x.csv"')
    )
    with pytest.raises(ScenarioError, match="exactly one"):
        load_vehicle(str(two))


def test_a_shared_map_is_checked_again_for_a_motor_that_reaches_further(tmp_path):
    """The map check is remembered per map and torque envelope, never across envelopes.

    The map holds eta 0.9 up to 40 N m and 0 at 60 N m: a 40 N m motor never
    reaches the zero, a 60 N m one does. The same map file (one shared map object)
    must pass for the first, fail for the second, and fail again when asked again.
    """
    (tmp_path / "m.csv").write_text(
        "speed_rpm,torque_nm,efficiency\n"
        + "".join(
            f"{n},{t},{0.0 if t == 60 else 0.9}\n" for n in (0, 4000, 8000) for t in (0, 40, 60)
        ),
        encoding="utf-8",
    )
    with open(REPO / "evsim" / "data" / "vehicles" / "e2o.toml", encoding="utf-8") as f:
        text = f.read()
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(re.sub(r"(?m)^map = .*$", 'map = "m.csv"', text, count=1), encoding="utf-8")
    small = {"motor.torque_max_nm": 40.0, "motor.speed_max_rpm": 8000.0}
    for _ in range(2):
        assert load_vehicle(str(vehicle), small).motor.torque_max_nm == 40.0
    for _ in range(2):
        with pytest.raises(ScenarioError, match="infinite electrical power"):
            load_vehicle(str(vehicle), {**small, "motor.torque_max_nm": 60.0})


def test_a_tables_source_is_the_source_of_its_columns_in_the_report() -> None:
    """The i3 gives [sources] "battery.ocv_table" etc.: the report's rows for the table's
    columns showed no source, as if the file had given none."""
    from types import SimpleNamespace

    from evsim.output.report import _vehicle

    i3 = load_vehicle("bmw_i3_60ah")
    rows = {
        r["path"]: r["source"]
        for g in _vehicle(SimpleNamespace(vehicle=i3))["groups"]
        for r in g["rows"]
    }
    table = i3.sources["battery.ocv_table"]
    assert table.startswith("TUM i3 trips, Rint fit 0.3-0.9")
    assert rows["battery.ocv_table.ocv_v"] == table
    assert rows["battery.ocv_table.soc"] == table
    assert rows["auxiliary.hvac_model.heating_max_w"] == i3.sources["auxiliary.hvac_model"]
    # a leaf's own source wins over its table's; a leaf outside any sourced table has none
    assert rows["vehicle.mass_kg"] == i3.sources["vehicle.mass_kg"]
    assert rows["environment.wind_mps"] == ""
