"""Components: frozen dataclasses of SI parameters, composed into a :class:`Vehicle`.

They hold parameters and delegate to :mod:`evsim.physics`; they hold no state
of a run (the engine keeps that). One dataclass per component, as in FASTSim 3.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from evsim.constants import AH_TO_C, KMH_TO_MPS, RPM_TO_RADPS
from evsim.physics import motor as motor_physics
from evsim.physics.equation import elementwise

Array = NDArray[np.float64]


#: The vehicle's switches, by parameter path: a study varies them as false/true, and the
#: batch engine groups variants by their value (the kernel branches on them).
BOOL_PATHS = ("vehicle.rotating_mass_in_inertia", "regen.limit_to_envelope")


@dataclass(frozen=True)
class Chassis:
    """Body and mass. mass_kg includes everything carried (the paper's 1000 kg)."""

    mass_kg: float
    frontal_area_m2: float
    drag_coefficient: float
    rotating_mass_factor: float = 1.0
    #: Whether the simulated inertia force uses lambda (the paper is silent).
    rotating_mass_in_inertia: bool = True


@dataclass(frozen=True)
class Tyres:
    size: str
    diameter_m: float
    f_r0: float
    f_r1: float
    f_r4: float
    #: Bearing / mechanical friction constant k_B, eq. (4).
    k_b: float
    #: ISO 28580 temperature coefficient K_t of the rolling resistance [1/K] (0: none).
    rolling_temperature_coefficient_per_k: float = 0.0
    #: Factor on the rolling coefficient on a wet road (Environment.road_wet); 1: none.
    rolling_wet_factor: float = 1.0

    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2.0


@dataclass(frozen=True)
class Gearbox:
    ratio: float
    efficiency: float


@dataclass(frozen=True, eq=False)
class EfficiencyMap:
    """Motor + inverter efficiency over (speed, torque), motoring quadrant.

    ``efficiency[i, j]`` is eta at ``speed_rpm[i]``, ``torque_nm[j]``.
    ``regen_efficiency`` (same grid), when given, is used in recuperation;
    otherwise the motoring map is used (the paper's choice).
    """

    speed_rpm: Array
    torque_nm: Array
    efficiency: Array
    regen_efficiency: Array | None = None
    source: str = ""

    def lookup(
        self, speed_rpm: ArrayLike, torque_nm: ArrayLike, regen: bool = False
    ) -> tuple[Array, NDArray[np.bool_]]:
        """(efficiency, outside-grid mask) at each (speed, torque): :func:`~evsim.physics.motor.map_efficiency`."""
        speeds, torques, motoring, recuperation = self._contiguous
        tab = recuperation if (regen and recuperation is not None) else motoring
        su, tu = self.uniform
        n, t = np.broadcast_arrays(
            np.asarray(speed_rpm, dtype=float), np.asarray(torque_nm, dtype=float)
        )
        # the compiled loop takes its own writable, contiguous copies of the points
        eta, outside = motor_physics.map_efficiency_at(
            speeds, torques, tab, int(su), int(tu), np.array(n.ravel()), np.array(t.ravel())
        )
        return eta.reshape(n.shape), outside.reshape(n.shape)

    @functools.cached_property
    def _contiguous(self) -> tuple[Array, Array, Array, Array | None]:
        """The axes and tables as the compiled lookup takes them (made once, not per call)."""
        regen = self.regen_efficiency
        return (
            np.ascontiguousarray(self.speed_rpm, dtype=float),
            np.ascontiguousarray(self.torque_nm, dtype=float),
            np.ascontiguousarray(self.efficiency, dtype=float),
            None if regen is None else np.ascontiguousarray(regen, dtype=float),
        )

    @functools.cached_property
    def uniform(self) -> tuple[bool, bool]:
        """Whether the speed and the torque axis are evenly spaced (looked up by arithmetic)."""
        return motor_physics.is_uniform(self.speed_rpm), motor_physics.is_uniform(self.torque_nm)


@dataclass(frozen=True)
class LossModel:
    """Coefficients of :func:`evsim.physics.motor.induction_drive_loss_w`."""

    copper_w_per_nm2: float
    iron_w_per_radps: float
    windage_w_per_radps3: float
    constant_w: float
    base_speed_rpm: float

    def loss_w(self, torque_nm: ArrayLike, speed_rpm: ArrayLike) -> Array:
        """Loss [W] at each (torque, speed): :func:`~evsim.physics.motor.induction_drive_loss_w`."""
        return elementwise(self._loss, torque_nm, speed_rpm)

    def efficiency(self, torque_nm: ArrayLike, speed_rpm: ArrayLike) -> Array:
        """Motoring efficiency at each (torque, speed): :func:`~evsim.physics.motor.efficiency_from_loss`."""
        return elementwise(
            lambda t, n: motor_physics.efficiency_from_loss(t, n, self._loss(t, n)),
            torque_nm,
            speed_rpm,
        )

    def _loss(self, t: float, n: float) -> float:
        return motor_physics.induction_drive_loss_w(
            t,
            n,
            self.copper_w_per_nm2,
            self.iron_w_per_radps,
            self.windage_w_per_radps3,
            self.constant_w,
            self.base_speed_rpm,
        )

    def to_map(self, speed_max_rpm: float, torque_max_nm: float, source: str = "") -> EfficiencyMap:
        """Tabulate on the grid evsim ships: 0..speed_max step 100 rpm, 0..torque_max step 0.5 N m."""
        speeds = np.arange(0.0, speed_max_rpm + 1e-9, 100.0)
        torques = np.arange(0.0, torque_max_nm + 1e-9, 0.5)
        n, t = np.meshgrid(speeds, torques, indexing="ij")
        return EfficiencyMap(speeds, torques, self.efficiency(t, n), source=source)


@dataclass(frozen=True, eq=False)
class Motor:
    """Motor + inverter: efficiency (map, loss model or constant) and torque envelope."""

    torque_max_nm: float
    power_max_w: float
    speed_max_rpm: float
    efficiency_map: EfficiencyMap | None = None
    loss_model: LossModel | None = None
    constant_efficiency: float | None = None
    map_file: str | None = None

    @property
    def base_speed_rpm(self) -> float:
        return self.power_max_w / (self.torque_max_nm * RPM_TO_RADPS)

    def max_torque_nm(self, speed_rpm: ArrayLike) -> Array:
        """The torque envelope at each speed: :func:`~evsim.physics.motor.max_torque_nm`."""
        return elementwise(
            lambda n: motor_physics.max_torque_nm(
                n, self.torque_max_nm, self.power_max_w, self.speed_max_rpm
            ),
            speed_rpm,
        )

    def efficiency(
        self, speed_rpm: ArrayLike, torque_nm: ArrayLike, regen: bool | ArrayLike = False
    ) -> tuple[Array, NDArray[np.bool_]]:
        """(eta, outside-map mask) at the operating points; regen may be a mask."""
        n = np.asarray(speed_rpm, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        if self.constant_efficiency is not None:
            shape = np.broadcast_shapes(n.shape, t.shape)
            return np.full(shape, self.constant_efficiency), np.zeros(shape, dtype=bool)
        if self.efficiency_map is not None:
            m = self.efficiency_map
            if m.regen_efficiency is not None and np.any(regen):
                eta_m, out_m = m.lookup(n, t, regen=False)
                eta_r, out_r = m.lookup(n, t, regen=True)
                r = np.broadcast_to(np.asarray(regen, dtype=bool), eta_m.shape)
                return np.where(r, eta_r, eta_m), np.where(r, out_r, out_m)
            return m.lookup(n, t)
        if self.loss_model is not None:
            eta = self.loss_model.efficiency(t, n)
            return eta, np.zeros(eta.shape, dtype=bool)
        raise ValueError("motor has neither a map, a loss model nor a constant efficiency")


@dataclass(frozen=True, eq=False)
class Table1D:
    """A characteristic ``y(x)``: strictly increasing ``x``, piecewise linear, clamped at the ends."""

    x: Array
    y: Array
    source: str = ""


@dataclass(frozen=True, eq=False)
class Table2D:
    """A characteristic ``z(x, y)`` of shape ``(len(x), len(y))``: bilinear, clamped at the edges."""

    x: Array
    y: Array
    z: Array
    source: str = ""


@dataclass(frozen=True)
class Battery:
    """The pack: an Rint source (:mod:`evsim.physics.battery`).

    ``open_circuit_voltage_v`` and ``resistance_ohm`` hold unless a table replaces
    them: ``ocv_table`` (U_B0 over SOC), ``resistance_table`` (R_Bi over SOC and
    pack temperature [°C]). ``charge_limit`` is the battery management's largest
    charging power [W] over SOC and temperature; at or above ``soc_max`` the pack
    takes no charge. ``temperature_c`` is the pack temperature when no input gives
    it over time. The defaults (no tables, ``soc_max`` 1) are the paper's pack.
    """

    open_circuit_voltage_v: float
    resistance_ohm: float
    capacity_ah: float
    initial_soc: float = 1.0
    ocv_table: Table1D | None = None
    resistance_table: Table2D | None = None
    charge_limit: Table2D | None = None
    soc_max: float = 1.0
    temperature_c: float = 25.0

    @property
    def capacity_c(self) -> float:
        return self.capacity_ah * AH_TO_C

    @property
    def energy_wh(self) -> float:
        return self.open_circuit_voltage_v * self.capacity_ah


@dataclass(frozen=True)
class Regen:
    """Recuperation: how much braking power goes back through gearbox and motor.

    ``fraction`` of the braking demand is offered to the motor (the rest is
    friction braking: a blend); the motor side is then capped by
    ``max_torque_nm`` and ``max_power_w``; below ``fade_speed_kmh`` the
    recuperated share falls linearly to zero at standstill.
    ``limit_to_envelope`` also caps the regenerative torque at the motoring
    envelope. The paper's model: full recuperation, no limits.
    """

    fraction: float = 1.0
    max_torque_nm: float = math.inf
    max_power_w: float = math.inf
    fade_speed_kmh: float = 0.0
    limit_to_envelope: bool = False


@dataclass(frozen=True)
class Environment:
    gravity_mps2: float = 9.81
    air_density_kgpm3: float = 1.2
    wind_mps: float = 0.0
    #: Ambient temperature when no input gives it over time [°C] (the HVAC model reads it).
    ambient_temperature_c: float = 20.0
    #: Air density from the ambient temperature (ideal gas) instead of air_density_kgpm3.
    air_density_from_temperature: bool = False
    #: The road is wet (a run's input, from its weather notes): Tyres.rolling_wet_factor applies.
    road_wet: bool = False


@dataclass(frozen=True)
class HvacModel:
    """Coefficients of :func:`evsim.physics.hvac.hvac_power_w` (HVAC power from the ambient)."""

    heating_threshold_c: float
    heating_w_per_k: float
    heating_max_w: float
    cooling_threshold_c: float
    cooling_w_per_k: float
    cooling_max_w: float


@dataclass(frozen=True)
class Coastdown:
    """Road load F = A + B v + C v^2 from a coast-down test (:func:`evsim.physics.road_load.coastdown_force_n`).

    Replaces drag, rolling and bearing resistance (eqs. 1-4) when a vehicle gives it.
    """

    a_n: float
    b_n_per_mps: float
    c_n_per_mps2: float


@dataclass(frozen=True, eq=False)
class Vehicle:
    name: str
    chassis: Chassis
    tyres: Tyres
    gearbox: Gearbox
    motor: Motor
    battery: Battery
    auxiliary_w: float
    regen: Regen = field(default_factory=Regen)
    #: The base load's growth in the cold (:func:`evsim.physics.hvac.cold_base_load_w`):
    #: W per kelvin of ambient below the threshold [°C]; 0: a base load independent of it.
    auxiliary_cold_w_per_k: float = 0.0
    auxiliary_cold_threshold_c: float = 20.0
    environment: Environment = field(default_factory=Environment)
    #: HVAC power modelled from the ambient temperature (None: no HVAC load modelled).
    hvac_model: HvacModel | None = None
    #: Coast-down road load, replacing eqs. (1)-(4) (None: the paper's road load).
    coastdown: Coastdown | None = None
    #: Maker's stated top speed (for the report; the engine uses the motor's speed limit).
    top_speed_kmh: float | None = None
    #: Maker's 0-60 km/h time [s], for the performance check.
    acceleration_0_60_s: float | None = None
    #: Parameter path -> where the value comes from.
    sources: dict[str, str] = field(default_factory=dict)
    #: The flat parameter table the vehicle was built from (path -> value), for reports.
    parameters: dict[str, Any] = field(default_factory=dict)
    file: str = ""

    @property
    def top_speed_from_motor_mps(self) -> float:
        """Speed at which the motor reaches its speed limit [m/s]."""
        shaft_rpm = self.motor.speed_max_rpm / self.gearbox.ratio
        return shaft_rpm * math.pi * self.tyres.diameter_m / 60.0

    def source_of(self, path: str) -> str:
        """Where the value at ``path`` comes from: its own source, else its table's ("" if none).

        A vehicle file may give one source for a whole table (``"battery.ocv_table" = ...``):
        it is the source of each of the table's columns.
        """
        while path:
            if path in self.sources:
                return self.sources[path]
            path = path.rpartition(".")[0]
        return ""

    def with_(self, **changes: Any) -> Vehicle:
        return replace(self, **changes)


def kmh(v: float) -> float:
    return v * KMH_TO_MPS
