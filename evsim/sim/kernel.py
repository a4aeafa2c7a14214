"""The step kernel of one vehicle, compiled (numba): what :func:`evsim.simulate` runs.

:func:`kernel` composes the equations of :mod:`evsim.physics` (each written
once there, with its equation number, units and source, and compiled by
:func:`evsim.physics.equation.equation`) into the backward model of a step, in
one compiled pass per step; :func:`accumulate` forms the run's cumulative
states in a second; :func:`segment_events` locates the state events; and the
batch engine's :func:`lap_sums` and :func:`variant_steps` run :func:`kernel`
for many variants. A drive cycle of a thousand steps costs tens of
microseconds. No other code evaluates the model: what tests compare it with
are hand calculations, the paper's values, closed forms and invariants.

The functions are compiled one of two ways (:mod:`evsim.physics.equation`):
an installed evsim loads them from the extension module the wheel build
compiled ahead of time (:mod:`evsim.sim.aot`), without importing numba; a
checkout has numba compile them when this module is first imported, caching
the machine code next to it (``__pycache__``; numba's user cache where that
is not writable): the first import after an edit takes a few seconds, later
processes about a second (numba's own start-up, most of it). Array copies are
written as loops: numba's slice assignment compiles a formatted error
message, which cost seconds of compilation. ``NUMBA_DISABLE_JIT=1`` runs the
same functions as plain Python (slowly), for debugging.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evsim.model.components import Vehicle
from evsim.physics import battery as bat
from evsim.physics import braking as brk
from evsim.physics import drivetrain as drv
from evsim.physics import hvac as hvac_mod
from evsim.physics import motor as mot
from evsim.physics import road_load as rl
from evsim.physics import tables
from evsim.physics.equation import MODE, compiled, unchecked

Array = NDArray[np.float64]

if MODE == "jit":
    # numba's cache of the functions below depends on the equations they inline (see
    # evsim.sim._cache); imported only here: on the ahead-of-time module numba is never imported
    from evsim.sim import _cache

    _cache.install()

#: Float columns of the kernel, in the order of the columns of its output (names as step_kernel's).
FLOAT_COLUMNS = (
    "dt_s",
    "speed_mean_mps",
    "acceleration_mps2",
    "mass_kg",
    "slope_pct",
    "rolling_coefficient",
    "force_aero_n",
    "force_rolling_n",
    "force_bearing_n",
    "force_grade_n",
    "force_inertia_n",
    "force_shaft_n",
    "shaft_speed_rpm",
    "shaft_torque_nm",
    "shaft_power_w",
    "brake_power_w",
    "gearbox_loss_w",
    "motor_speed_rpm",
    "motor_torque_nm",
    "motor_torque_max_nm",
    "motor_mech_power_w",
    "motor_elec_power_w",
    "motor_efficiency",
    "motor_loss_w",
    "auxiliary_w",
    "battery_power_w",
    "battery_unmet_w",
    "battery_current_a",
    "battery_voltage_v",
    "battery_ocv_v",
    "battery_loss_w",
    "cell_power_w",
    "battery_resistance_ohm",
    "battery_temperature_c",
    "ambient_temperature_c",
    "hvac_w",
    "recuperation_curtailed_w",
)
FLAG_COLUMNS = (
    "limited",
    "over_torque",
    "over_speed",
    "over_battery",
    "outside_map",
    "full_pack",
    "charge_limited",
)
N_FLOAT, N_FLAG = len(FLOAT_COLUMNS), len(FLAG_COLUMNS)
(
    _DT,
    _V,
    _A,
    _M,
    _SLOPE,
    _FR,
    _FAERO,
    _FROLL,
    _FBEAR,
    _FGRADE,
    _FINERT,
    _FTOT,
    _NSHAFT,
    _TSHAFT,
    _PSHAFT,
    _PBRAKE,
    _GBLOSS,
    _NMOT,
    _TMOT,
    _TMAX,
    _PMECH,
    _PELEC,
    _ETA,
    _MLOSS,
    _AUX,
    _PBATT,
    _UNMET,
    _CUR,
    _VOLT,
    _OCV,
    _BLOSS,
    _PCELL,
    _RBATT,
    _TBATT,
    _TAMB,
    _HVAC,
    _CURTAIL,
) = range(len(FLOAT_COLUMNS))
#: Rows of the per-step inputs ``ext`` of :func:`kernel`: measured extra auxiliary power
#: (HVAC) [W], pack temperature [°C], ambient temperature [°C].
EXT_AUX, EXT_TBATT, EXT_TAMB = range(3)
N_EXT = 3

#: Cumulative rows of :func:`accumulate`: the 11 energy kinds of the balance (engine.ENERGY_KINDS
#: order), then terminal, cell, recovered and traction energy, distance, target distance and
#: charge, all offset by the run's state at the segment's start; then the SOC.
N_KINDS = 11
CUM_TERMINAL, CUM_CELL, CUM_RECOVERED, CUM_TRACTION = range(N_KINDS, N_KINDS + 4)
CUM_DISTANCE, CUM_TARGET_DISTANCE, CUM_CHARGE = range(N_KINDS + 4, N_KINDS + 7)
#: the summed rows; accumulate() adds the SOC after them (from the charge)
N_CUM = N_KINDS + 7
CUM_SOC = N_CUM

# modes, as engine.MODE_NAMES
_STANDSTILL, _MOTORING, _RECUPERATION, _BRAKING, _LIMITED = range(5)
# efficiency models
EFF_CONSTANT, EFF_MAP, EFF_LOSS = range(3)

# the parameter vector (all floats; booleans as 0/1)
_PARAM_NAMES = (
    "mass_kg",
    "frontal_area_m2",
    "drag_coefficient",
    "inertia_factor",
    "f_r0",
    "f_r1",
    "f_r4",
    "k_b",
    "gravity_mps2",
    "air_density_kgpm3",
    "wind_mps",
    "diameter_m",
    "gear_ratio",
    "gearbox_efficiency",
    "regen_fraction",
    "regen_fade_speed_kmh",
    "regen_max_torque_nm",
    "regen_max_power_w",
    "regen_limit_to_envelope",
    "torque_max_nm",
    "power_max_w",
    "speed_max_rpm",
    "efficiency_model",
    "constant_efficiency",
    "copper_w_per_nm2",
    "iron_w_per_radps",
    "windage_w_per_radps3",
    "constant_w",
    "loss_base_speed_rpm",
    "ocv_v",
    "resistance_ohm",
    "map_has_regen",
    "map_speed_uniform",
    "map_torque_uniform",
    "soc_max",
    "has_ocv_table",
    "has_resistance_table",
    "has_charge_table",
    "battery_temperature_c",
    "ambient_temperature_c",
    "hvac_model",
    "hvac_heating_threshold_c",
    "hvac_heating_w_per_k",
    "hvac_heating_max_w",
    "hvac_cooling_threshold_c",
    "hvac_cooling_w_per_k",
    "hvac_cooling_max_w",
    "has_coastdown",
    "coastdown_a_n",
    "coastdown_b_n_per_mps",
    "coastdown_c_n_per_mps2",
    "initial_soc",
    "capacity_c",
    "air_density_from_temperature",
    "rolling_temperature_coefficient_per_k",
    "aux_cold_threshold_c",
    "aux_cold_w_per_k",
    "rolling_wet_factor",
)
_P = {name: i for i, name in enumerate(_PARAM_NAMES)}


class Packed:
    """A vehicle's parameters and map as the compiled kernel takes them (built once per run).

    ``params`` is one vector, or with ``variants`` a matrix of one row per
    variant of a stacked vehicle (the batch engine's: fields that are
    ``(variants, 1)`` columns or scalars; the motor's map is shared).
    """

    __slots__ = (
        "params",
        "regen_table",
        "speed_grid",
        "table",
        "tables1",
        "tables2",
        "torque_grid",
    )

    def __init__(self, veh: Vehicle, variants: int | None = None) -> None:
        ch, ty, gb, mo, ba, rg, env = (
            veh.chassis,
            veh.tyres,
            veh.gearbox,
            veh.motor,
            veh.battery,
            veh.regen,
            veh.environment,
        )
        values: dict[str, object] = {
            "mass_kg": ch.mass_kg,
            "frontal_area_m2": ch.frontal_area_m2,
            "drag_coefficient": ch.drag_coefficient,
            "inertia_factor": np.where(ch.rotating_mass_in_inertia, ch.rotating_mass_factor, 1.0),
            "f_r0": ty.f_r0,
            "f_r1": ty.f_r1,
            "f_r4": ty.f_r4,
            "k_b": ty.k_b,
            "gravity_mps2": env.gravity_mps2,
            "air_density_kgpm3": env.air_density_kgpm3,
            "wind_mps": env.wind_mps,
            "diameter_m": ty.diameter_m,
            "gear_ratio": gb.ratio,
            "gearbox_efficiency": gb.efficiency,
            "regen_fraction": rg.fraction,
            "regen_fade_speed_kmh": rg.fade_speed_kmh,
            "regen_max_torque_nm": rg.max_torque_nm,
            "regen_max_power_w": rg.max_power_w,
            "regen_limit_to_envelope": rg.limit_to_envelope,
            "torque_max_nm": mo.torque_max_nm,
            "power_max_w": mo.power_max_w,
            "speed_max_rpm": mo.speed_max_rpm,
            "ocv_v": ba.open_circuit_voltage_v,
            "resistance_ohm": ba.resistance_ohm,
            "soc_max": ba.soc_max,
            "initial_soc": ba.initial_soc,
            "capacity_c": ba.capacity_c,
            "air_density_from_temperature": env.air_density_from_temperature,
            "rolling_temperature_coefficient_per_k": ty.rolling_temperature_coefficient_per_k,
            "battery_temperature_c": ba.temperature_c,
            "ambient_temperature_c": env.ambient_temperature_c,
            "aux_cold_threshold_c": veh.auxiliary_cold_threshold_c,
            "aux_cold_w_per_k": veh.auxiliary_cold_w_per_k,
            "rolling_wet_factor": np.where(env.road_wet, ty.rolling_wet_factor, 1.0),
        }
        self.tables1, self.tables2 = _battery_tables(ba, values)
        hv = veh.hvac_model
        if hv is not None:
            values["hvac_model"] = 1.0
            values["hvac_heating_threshold_c"] = hv.heating_threshold_c
            values["hvac_heating_w_per_k"] = hv.heating_w_per_k
            values["hvac_heating_max_w"] = hv.heating_max_w
            values["hvac_cooling_threshold_c"] = hv.cooling_threshold_c
            values["hvac_cooling_w_per_k"] = hv.cooling_w_per_k
            values["hvac_cooling_max_w"] = hv.cooling_max_w
        cd = veh.coastdown
        if cd is not None:
            values["has_coastdown"] = 1.0
            values["coastdown_a_n"] = cd.a_n
            values["coastdown_b_n_per_mps"] = cd.b_n_per_mps
            values["coastdown_c_n_per_mps2"] = cd.c_n_per_mps2
        empty = np.zeros(2)
        self.speed_grid, self.torque_grid = empty, empty
        self.table = self.regen_table = np.zeros((2, 2))
        # the same precedence as Motor.efficiency: constant, then map, then loss model
        if mo.constant_efficiency is not None:
            values["efficiency_model"] = EFF_CONSTANT
            values["constant_efficiency"] = mo.constant_efficiency
        elif mo.efficiency_map is not None:
            m = mo.efficiency_map
            values["efficiency_model"] = EFF_MAP
            self.speed_grid = np.ascontiguousarray(m.speed_rpm, dtype=float)
            self.torque_grid = np.ascontiguousarray(m.torque_nm, dtype=float)
            self.table = np.ascontiguousarray(m.efficiency, dtype=float)
            if m.regen_efficiency is not None:
                values["map_has_regen"] = 1.0
                self.regen_table = np.ascontiguousarray(m.regen_efficiency, dtype=float)
            values["map_speed_uniform"], values["map_torque_uniform"] = (
                tables.axis_mode(grid, u)
                for grid, u in zip((self.speed_grid, self.torque_grid), m.uniform, strict=True)
            )
        elif mo.loss_model is not None:
            lm = mo.loss_model
            values["efficiency_model"] = EFF_LOSS
            values["copper_w_per_nm2"] = lm.copper_w_per_nm2
            values["iron_w_per_radps"] = lm.iron_w_per_radps
            values["windage_w_per_radps3"] = lm.windage_w_per_radps3
            values["constant_w"] = lm.constant_w
            values["loss_base_speed_rpm"] = lm.base_speed_rpm
        else:
            raise ValueError("motor has neither a map, a loss model nor a constant efficiency")
        p = np.zeros((1 if variants is None else variants, len(_PARAM_NAMES)))
        for name, value in values.items():
            p[:, _P[name]] = np.asarray(value, dtype=float).reshape(-1)
        self.params = p[0] if variants is None else p


_NO_TABLE1 = np.zeros(2)
_NO_TABLE2 = np.zeros((2, 2))
#: per-step inputs absent: the vehicle's defaults hold (no extra load, its temperatures)
NO_EXT = np.zeros((N_EXT, 0))


def _battery_tables(
    ba: Any, values: dict[str, object]
) -> tuple[tuple[Array, ...], tuple[Array, Array]]:
    """The battery's tables as :func:`kernel` takes them (placeholders where there are none)."""
    c = np.ascontiguousarray
    ocv_soc = ocv_v = r_soc = r_temp = ch_soc = ch_temp = _NO_TABLE1
    r_tab = ch_tab = _NO_TABLE2
    if ba.ocv_table is not None:
        values["has_ocv_table"] = 1.0
        ocv_soc, ocv_v = c(ba.ocv_table.x, dtype=float), c(ba.ocv_table.y, dtype=float)
    if ba.resistance_table is not None:
        values["has_resistance_table"] = 1.0
        rt = ba.resistance_table
        r_soc, r_temp, r_tab = c(rt.x, dtype=float), c(rt.y, dtype=float), c(rt.z, dtype=float)
    if ba.charge_limit is not None:
        values["has_charge_table"] = 1.0
        ct = ba.charge_limit
        ch_soc, ch_temp, ch_tab = c(ct.x, dtype=float), c(ct.y, dtype=float), c(ct.z, dtype=float)
    return (ocv_soc, ocv_v, r_soc, r_temp, ch_soc, ch_temp), (r_tab, ch_tab)


def run_kernel(
    packed: Packed,
    v0: Array,
    v1: Array,
    dt: Array,
    slope: Array,
    payload_kg: float,
    auxiliary_w: float,
    ext: Array = NO_EXT,
    q0: float = 0.0,
    independent: bool = False,
    debt0: float = -1.0,
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int8]]:
    """(floats[n, FLOAT_COLUMNS], flags[FLAG_COLUMNS, n], mode[n]) of the steps; see :func:`kernel`."""
    return kernel_unchecked(
        packed.params,
        packed.speed_grid,
        packed.torque_grid,
        packed.table,
        packed.regen_table,
        packed.tables1,
        packed.tables2,
        v0,
        v1,
        dt,
        slope,
        ext,
        float(payload_kg),
        float(auxiliary_w),
        float(q0),
        independent,
        float(debt0),
    )


# Explicit signatures: compiled (or loaded from the cache) when this module is imported, and
# never again for other argument types (a read-only or strided array is an error, not a
# silent second compilation); the engine passes plain arrays (engine._plain).
# (numba's type names, as strings: the ahead-of-time module's processes never import numba)
_F1 = "float64[::1]"
_F2 = "float64[:, ::1]"
_B1 = "boolean[::1]"
_B2 = "boolean[:, ::1]"
_I8 = "int8[::1]"
_I64 = "int64[::1]"
_T1 = f"UniTuple({_F1}, 6)"
_T2 = f"UniTuple({_F2}, 2)"
_F = "float64"
_BOOL = "boolean"
_INT = "int64"


#: the vehicle's packed inputs after its parameter row(s): the map's speed and torque axes,
#: its motoring and recuperation tables, the battery's 1-D and 2-D tables (Packed)
_PACKED = (_F1, _F1, _F2, _F2, _T1, _T2)


def _sig(result: tuple[str, ...], *args: str) -> str:
    """A numba signature string: ``Tuple((result...))(args...)``."""
    return f"Tuple(({', '.join(result)}))({', '.join(args)})"


@compiled(
    _sig(
        (_F2, _B2, _I8),
        _F1,
        *_PACKED,
        _F1,
        _F1,
        _F1,
        _F1,
        _F2,
        _F,
        _F,
        _F,
        _BOOL,
        _F,
    ),
)
def kernel(
    p: Array,
    speed_grid: Array,
    torque_grid: Array,
    table: Array,
    regen_table: Array,
    tables1: tuple[Array, ...],
    tables2: tuple[Array, Array],
    v0: Array,
    v1: Array,
    dt: Array,
    slope: Array,
    ext: Array,
    payload_kg: float,
    auxiliary_w: float,
    q0: float,
    independent: bool,
    debt0: float,
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int8]]:
    """Backward model of steps ``v0 -> v1`` over ``dt`` [m/s, s] on ``slope`` [%], one pass.

    Each step is evaluated at its mean speed ``v = (v0 + v1)/2`` with the constant
    acceleration ``(v1 - v0)/dt`` (see :mod:`evsim.sim.engine`), by the equations
    of :mod:`evsim.physics`, in the direction of the power flow:

    1. road load at the wheel, eqs. (1)-(4), grade and inertia
       (:mod:`~evsim.physics.road_load`); drag and grade force are zero at
       standstill, where the brakes hold the car;
    2. wheel power, eq. (6); when braking, the share offered to the motor and
       its recuperation limits (:mod:`~evsim.physics.braking`), the rest
       friction-braked;
    3. gearbox, eqs. (7)-(11), losing in the direction of the flow
       (:mod:`~evsim.physics.drivetrain`);
    4. motor torque envelope, efficiency (map, loss model or constant) and DC
       power, eq. (12) (:mod:`~evsim.physics.motor`);
    5. battery: auxiliary load (base, plus the base load's growth in the cold,
       plus HVAC measured in ``ext`` or modelled from the ambient temperature,
       :mod:`~evsim.physics.hvac`) plus drive;
       charging limited by a full pack and the battery management's charge
       limit (the curtailed recuperation goes to the friction brakes, flagged);
       discharge clipped at the pack's limit U0^2/(4R) (the rest booked as unmet
       and flagged); current by eq. (13) with U_B0 and R_Bi at the step's start
       SOC and pack temperature (:mod:`~evsim.physics.battery`).

    The state couples the steps: the SOC at each step's start is
    ``SOC_0 - (q0 + charge of the steps before) / Q_N`` (eq. 14; ``q0`` the charge
    drawn before the first step, SOC_0 and Q_N the vehicle's; with ``independent``
    every step starts from ``q0``: alternatives for one step, not a sequence),
    so a pack whose voltage, resistance or charge limit depends on it is
    evaluated step by step, and the current is constant inside a step.

    Energy the pack could not deliver is never recovered. Under the ``ignore``
    policy a step over the pack's discharge limit still follows the trace, so
    the vehicle gains kinetic (or potential) energy the battery never paid for
    (booked as unmet). ``debt0`` [J] is that energy not yet paid back at the
    first step; recuperation pays it back before it charges the pack (the
    repaid power is booked as negative unmet: the balance still closes), and
    at standstill (a step ending at 0 m/s) the vehicle holds no kinetic energy,
    so what is left is written off. Without this a vehicle whose every
    acceleration is cut at the limit recovers the whole kinetic energy of the
    trace when it brakes and draws less than nothing (a 1e300 kg car priced at
    -17,956 Wh/km). A negative ``debt0`` keeps no debt: the ``follow`` policy,
    where the vehicle only does what the pack allows, and the batch, which
    hands battery-limited variants to the engine.

    Returns ``(n, N_FLOAT)`` floats (step ``i``'s :data:`FLOAT_COLUMNS` side by
    side in row ``i``), the ``(N_FLAG, n)`` rows of :data:`FLAG_COLUMNS` and the
    drive mode of each step. The floats are step-major because the loop writes
    40 values per step: into 40 rows, each store needs a row pointer of its own,
    more than the registers hold, and the spilled pointers cost a quarter of the
    kernel's time (e2o on UDDS, the two layouts interleaved in one process: 130
    -> 101 ns per step on numba's JIT, 136 -> 104 on the ahead-of-time module;
    issue 15). The engine reads a quantity as the column ``floats[:, k]``.
    Scalars (payload, auxiliary load) hold for every step; ``slope`` has one
    value per step; ``ext`` (rows :data:`EXT_AUX`,
    :data:`EXT_TBATT`, :data:`EXT_TAMB`) one per step, or no columns for the
    vehicle's defaults. When the curtailed recuperation changes the motor's
    operating point its efficiency is the one read at the uncurtailed point.
    """
    n = v0.size
    out = np.empty((n, N_FLOAT))  # step-major (see the docstring)
    flags = np.empty((N_FLAG, n), dtype=np.bool_)
    mode = np.empty(n, dtype=np.int8)
    mass = p[0] + payload_kg
    area, cw, lam = p[1], p[2], p[3]
    f_r0, f_r1, f_r4, k_b = p[4], p[5], p[6], p[7]
    g, rho, wind = p[8], p[9], p[10]
    diameter, ratio, eta_gb = p[11], p[12], p[13]
    regen_fraction, fade_kmh, regen_t, regen_p, regen_env = p[14], p[15], p[16], p[17], p[18]
    t_max, p_max, n_max = p[19], p[20], p[21]
    eff_model, eta_const = int(p[22]), p[23]
    k_cu, k_fe, k_w, p_0, n_base = p[24], p[25], p[26], p[27], p[28]
    u0, r_batt = p[29], p[30]
    has_regen_map, speed_uniform, torque_uniform = p[31] > 0, int(p[32]), int(p[33])
    soc_max, has_ocv, has_r, has_ch = p[34], p[35] > 0, p[36] > 0, p[37] > 0
    t_batt_default, t_amb_default, hvac_on = p[38], p[39], p[40] > 0
    hv_h0, hv_hk, hv_hmax, hv_c0, hv_ck, hv_cmax = p[41], p[42], p[43], p[44], p[45], p[46]
    has_cd, cd_a, cd_b, cd_c = p[47] > 0, p[48], p[49], p[50]
    soc_initial, capacity_c = p[51], p[52]
    rho_from_t, k_t = p[53] > 0, p[54]
    aux_cold_c, aux_cold_k = p[55], p[56]
    wet = p[57]
    ocv_soc, ocv_tab, r_soc, r_temp, ch_soc, ch_temp = tables1
    r_tab, ch_tab = tables2
    has_ext = ext.shape[1] > 0
    u0_const, r_const = u0, r_batt
    radius = diameter / 2.0
    p_limit = bat.max_discharge_power_w(u0, r_batt)
    q = q0
    debt = debt0
    slope_prev = math.nan
    cos_theta = sin_theta = 0.0
    # what depends on the ambient temperature alone, evaluated where it changes (once per run
    # without per-step inputs): air density, the tyres' temperature factor, HVAC, cold base load
    t_a_prev = math.nan
    rho_i = rho
    roll_t = hvac_t = cold_t = 0.0
    for i in range(n):
        s = slope[i]
        if s != slope_prev:  # slopes are mostly constant: the trigonometry once per value
            cos_theta, sin_theta = rl.slope_angle(s)
            slope_prev = s
        a0, a1, h = v0[i], v1[i], dt[i]
        v = 0.5 * (a0 + a1)
        acc = (a1 - a0) / h
        moving = v > 0.0
        t_b, t_a, hvac = t_batt_default, t_amb_default, 0.0
        if has_ext:
            hvac = ext[EXT_AUX, i]
            t_b, t_a = ext[EXT_TBATT, i], ext[EXT_TAMB, i]
        if t_a != t_a_prev:
            t_a_prev = t_a
            rho_i = rl.air_density_kgpm3(t_a) if rho_from_t else rho
            if k_t != 0.0:
                roll_t = rl.rolling_temperature_factor(t_a, k_t)
            if hvac_on:
                hvac_t = hvac_mod.hvac_power_w(t_a, hv_h0, hv_hk, hv_hmax, hv_c0, hv_ck, hv_cmax)
            if aux_cold_k != 0.0:
                cold_t = hvac_mod.cold_base_load_w(t_a, aux_cold_c, aux_cold_k)
        # 1. road load
        if has_cd:
            f_r = 0.0
            f_roll, f_aero = rl.coastdown_force_n(v, cd_a, cd_b, cd_c, wind, cos_theta)
            f_aero = f_aero if moving else 0.0
            f_bear = 0.0
        else:
            f_aero = rl.aero_drag_n(v, rho_i, area, cw, wind) if moving else 0.0
            f_r = rl.rolling_coefficient(v, f_r0, f_r1, f_r4)
            if k_t != 0.0:
                f_r = f_r * roll_t
            if wet != 1.0:
                f_r = rl.rolling_coefficient_wet(f_r, wet)
            f_roll = rl.rolling_resistance_n(v, mass, g, f_r, cos_theta)
            f_bear = rl.bearing_friction_n(v, mass, g, k_b)
        f_grade = rl.grade_force_n(mass, g, sin_theta) if moving else 0.0
        f_inert = rl.inertia_force_n(mass, acc, lam)
        f_total = f_aero + f_roll + f_bear + f_grade + f_inert
        p_wheel = drv.shaft_power_w(f_total, v)
        # 2. braking: the share offered to the motor, the rest friction-braked
        braking = p_wheel < 0.0
        p_drive = p_wheel
        if braking:
            p_drive = p_wheel * brk.recuperation_share(regen_fraction, fade_kmh, v)
        # 3. gearbox, in the direction of the flow
        n_shaft = drv.shaft_speed_rpm(v, diameter)
        n_motor = drv.motor_speed_rpm(n_shaft, ratio)
        omega = drv.angular_speed_radps(n_motor)
        p_motor = drv.motor_mech_power_w(p_drive, eta_gb)
        # 4. motor: envelope, recuperation limits, torque, efficiency, DC power
        n_abs = abs(n_motor)
        t_env = mot.max_torque_nm(n_motor, t_max, p_max, n_max)
        if braking:
            cap = brk.recuperation_power_cap_w(regen_p, regen_t, t_env, regen_env, omega)
            p_motor = max(p_motor, -cap)
        t_motor = drv.torque_from_power_nm(p_motor, omega)
        if braking:
            p_drive = drv.wheel_power_from_motor_w(p_motor, eta_gb)
        p_brake = p_drive - p_wheel if braking else 0.0
        gb_loss = p_motor - p_drive
        outside = False
        if eff_model == EFF_CONSTANT:
            eta = eta_const
        elif eff_model == EFF_MAP:
            # each table passed as itself: binding the chosen one to a name costs two atomic
            # reference-count updates per step, a quarter of the kernel's time (perf, issue 15)
            if has_regen_map and p_motor < 0.0:
                eta, outside = mot.map_efficiency(
                    speed_grid,
                    torque_grid,
                    regen_table,
                    speed_uniform,
                    torque_uniform,
                    n_abs,
                    t_motor,
                )
            else:
                eta, outside = mot.map_efficiency(
                    speed_grid, torque_grid, table, speed_uniform, torque_uniform, n_abs, t_motor
                )
            if eta <= 0.0 and p_motor > 0.0:  # no data there (motoring: the motoring table)
                eta = mot.nearest_map_efficiency(
                    speed_grid,
                    torque_grid,
                    table,
                    speed_uniform,
                    torque_uniform,
                    n_abs,
                    t_motor,
                    t_max,
                    p_max,
                    n_max,
                )
                outside = True
        else:
            loss = mot.induction_drive_loss_w(t_motor, n_abs, k_cu, k_fe, k_w, p_0, n_base)
            eta = mot.efficiency_from_loss(t_motor, n_abs, loss)
        p_elec = mot.electrical_power_w(p_motor, eta) if moving else 0.0
        # 5. battery, at the step's start state
        if hvac_on:
            hvac += hvac_t
        aux = auxiliary_w + hvac
        if aux_cold_k != 0.0:
            aux += cold_t
        full_pack = charge_limited = False
        curtailed = 0.0
        # the pack's state at the step's start (eq. 14)
        soc = bat.soc_from_charge(q, capacity_c, soc_initial)
        u0 = bat.open_circuit_voltage_v(u0_const, has_ocv, ocv_soc, ocv_tab, soc)
        r_batt = bat.internal_resistance_ohm(r_const, has_r, r_soc, r_temp, r_tab, soc, t_b)
        p_limit = bat.max_discharge_power_w(u0, r_batt)
        if aux + p_elec < 0.0:
            ch_table = bat.charge_power_limit_w(soc, soc_max, has_ch, ch_soc, ch_temp, ch_tab, t_b)
            ch_full = bat.charge_to_full_power_w(soc, soc_max, capacity_c, h, u0, r_batt)
            ch_max = min(ch_table, ch_full)
            if -(aux + p_elec) > ch_max:
                # the pack takes no more: recuperation curtailed, the friction brakes take it
                full_pack = ch_full <= ch_table
                charge_limited = not full_pack
                p_elec_new = -ch_max - aux
                p_motor_new = p_elec_new / eta if eta > 0 else 0.0
                p_drive_new = drv.wheel_power_from_motor_w(p_motor_new, eta_gb)
                curtailed = p_drive_new - p_drive
                p_elec, p_motor, p_drive = p_elec_new, p_motor_new, p_drive_new
                t_motor = drv.torque_from_power_nm(p_motor, omega)
                p_brake = p_drive - p_wheel
                gb_loss = p_motor - p_drive
        demand = aux + p_elec
        over_battery = demand > p_limit
        p_batt = min(demand, p_limit)
        if debt > 0.0 and p_batt < 0.0:
            # recuperation first pays back the energy the pack never delivered
            p_batt = 0.0 if debt >= -p_batt * h else p_batt + debt / h
        current = bat.battery_current_a(p_batt, u0, r_batt)
        if not independent:
            q += current * h
            if debt >= 0.0:
                debt = 0.0 if a1 <= 0.0 else max(debt + (demand - p_batt) * h, 0.0)
        # limits and mode
        over_torque = t_motor > t_env * (1 + 1e-12) and p_motor > 0
        n_peak = drv.motor_speed_rpm(drv.shaft_speed_rpm(max(a0, a1), diameter), ratio)
        over_speed = n_peak > n_max * (1 + 1e-12)
        limited = over_torque or over_speed or over_battery
        if not moving:
            m = _STANDSTILL
        elif limited:
            m = _LIMITED
        elif not braking:
            m = _MOTORING
        elif p_motor < 0:
            m = _RECUPERATION
        else:
            m = _BRAKING
        mode[i] = m
        out[i, _DT] = h
        out[i, _V] = v
        out[i, _A] = acc
        out[i, _M] = mass
        out[i, _SLOPE] = s
        out[i, _FR] = f_r
        out[i, _FAERO] = f_aero
        out[i, _FROLL] = f_roll
        out[i, _FBEAR] = f_bear
        out[i, _FGRADE] = f_grade
        out[i, _FINERT] = f_inert
        out[i, _FTOT] = f_total
        out[i, _NSHAFT] = n_shaft
        out[i, _TSHAFT] = drv.shaft_torque_nm(f_total, radius)
        out[i, _PSHAFT] = p_wheel
        out[i, _PBRAKE] = p_brake
        out[i, _GBLOSS] = gb_loss
        out[i, _NMOT] = n_motor
        out[i, _TMOT] = t_motor
        out[i, _TMAX] = t_env
        out[i, _PMECH] = p_motor
        out[i, _PELEC] = p_elec
        out[i, _ETA] = eta if moving else 0.0
        out[i, _MLOSS] = p_elec - p_motor
        out[i, _AUX] = aux
        out[i, _PBATT] = p_batt
        out[i, _UNMET] = demand - p_batt
        out[i, _CUR] = current
        out[i, _VOLT] = bat.terminal_voltage_v(u0, r_batt, current)
        out[i, _OCV] = u0
        out[i, _BLOSS] = bat.resistive_loss_w(r_batt, current)
        out[i, _PCELL] = bat.cell_power_w(u0, current)
        out[i, _RBATT] = r_batt
        out[i, _TBATT] = t_b
        out[i, _TAMB] = t_a
        out[i, _HVAC] = hvac
        out[i, _CURTAIL] = curtailed
        flags[0, i] = limited
        flags[1, i] = over_torque
        flags[2, i] = over_speed
        flags[3, i] = over_battery
        flags[4, i] = outside and moving
        flags[5, i] = full_pack
        flags[6, i] = charge_limited
    return out, flags, mode


@compiled()
def _step_energies(f: Array, i: int, vt0: float, vt1: float, e: Array) -> None:
    """Step ``i``'s rows of :func:`accumulate` into ``e`` [J, m, C] (see there)."""
    h = f[i, _DT]
    v = f[i, _V]
    e[0] = f[i, _FAERO] * v * h
    e[1] = f[i, _FROLL] * v * h
    e[2] = f[i, _FBEAR] * v * h
    e[3] = f[i, _FGRADE] * v * h
    e[4] = f[i, _FINERT] * v * h
    e[5] = f[i, _PBRAKE] * h
    e[6] = f[i, _GBLOSS] * h
    e[7] = f[i, _MLOSS] * h
    e[8] = f[i, _BLOSS] * h
    e[9] = f[i, _AUX] * h
    e[10] = -f[i, _UNMET] * h
    e[CUM_TERMINAL] = f[i, _PBATT] * h
    e[CUM_CELL] = f[i, _PCELL] * h
    pm = f[i, _PMECH]
    e[CUM_RECOVERED] = (-pm if pm < 0 else 0.0) * h
    ps = f[i, _PSHAFT]
    e[CUM_TRACTION] = (ps if ps > 0 else 0.0) * h
    e[CUM_DISTANCE] = v * h
    e[CUM_TARGET_DISTANCE] = 0.5 * (vt0 + vt1) * h
    e[CUM_CHARGE] = f[i, _CUR] * h


@compiled(
    _sig((_F2, _F1), _F2, _F1, _F1, _F1, _F, _F),
)
def accumulate(
    f: Array, vt0: Array, vt1: Array, offsets: Array, soc0: float, capacity_c: float
) -> tuple[Array, Array]:
    """Cumulative states of a segment from the kernel's floats ``f`` (``(n, N_FLOAT)``).

    Returns (cum[N_CUM + 1, n], sums[N_CUM]) where row ``r < N_CUM`` is
    ``offsets[r] + cumsum(x_r)`` (the run's state at the segment's start plus
    the segment's sum, in step order as ``np.cumsum``) with the per-step
    quantities of :func:`_step_energies`: the energies of
    :func:`evsim.sim.engine.step_energies_j` (``E = F v dt`` for the road loads,
    ``P dt`` for the rest), terminal ``P_batt dt``, cell ``U0 I dt``,
    recovered ``-P_mech dt`` where ``P_mech < 0``, traction ``P_shaft dt``
    where ``P_shaft > 0``, distance ``v dt``, target distance
    ``(v_t0 + v_t1)/2 dt`` and charge ``I dt``. The last row is the SOC,
    ``soc0 - Q / Q_N`` (eq. 14). ``sums[r]`` is the segment's own sum.
    """
    n = f.shape[0]
    cum = np.empty((N_CUM + 1, n))
    run = np.zeros(N_CUM)
    e = np.empty(N_CUM)
    for i in range(n):
        _step_energies(f, i, vt0[i], vt1[i], e)
        for r in range(N_CUM):
            run[r] += e[r]
            cum[r, i] = offsets[r] + run[r]
        cum[CUM_SOC, i] = soc0 - cum[CUM_CHARGE, i] / capacity_c
    return cum, run


# --------------------------------------------------------------------------- state events

#: Codes of :func:`segment_events`: a mode change, then the start and the end of each limit
#: flag (FLAG_COLUMNS[1:] order: over_torque, over_speed, over_battery, outside_map).
EV_MODE = 0
#: (the limit flags are FLAG_COLUMNS[1:]; N_FLAG - 1 of them)
EV_START = tuple(range(1, N_FLAG))
EV_END = tuple(range(N_FLAG, 2 * N_FLAG - 1))


@compiled()
def _interp(x: float, xp: Array, fp: Array, j: int) -> float:
    """``np.interp(x, xp, fp)`` for ``xp[0] <= x <= xp[-1]``, searching from interval ``j``.

    The same formula and the same exact cases as numpy's (a sample's own value at
    a sample time), so results equal the vectorised call's.
    """
    n = xp.size
    while j + 1 < n and xp[j + 1] <= x:
        j += 1
    while j > 0 and xp[j] > x:
        j -= 1
    if j >= n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if math.isnan(y):
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(y) and fp[j] == fp[j + 1]:
            y = fp[j]
    return y


@compiled(
    _sig(
        (_F2, _I64, _I64),
        _F2,
        _B2,
        _I8,
        _F1,
        _F1,
        _F1,
        _F1,
        _F1,
        _F,
        _F,
        _F,
        _F1,
        _F1,
        _INT,
        _B1,
        _F,
        _BOOL,
    ),
)
def segment_events(
    f: Array,
    flags: NDArray[np.bool_],
    mode: NDArray[np.int8],
    t0: Array,
    t1: Array,
    v0: Array,
    v1: Array,
    vt1: Array,
    t_start: float,
    d_start: float,
    soc_start: float,
    distance: Array,
    soc: Array,
    last_mode: int,
    prev_flags: NDArray[np.bool_],
    v_top: float,
    with_modes: bool,
) -> tuple[Array, NDArray[np.int64], NDArray[np.int64]]:
    """State events of a segment, located inside their steps.

    * A **mode change** between steps ``j-1`` and ``j`` (``last_mode`` is the
      previous segment's last mode; -1 for none) happens at the zero of the
      shaft power interpolated between the two steps' mid-points when the
      power changes sign smoothly (both moving, the same acceleration);
      otherwise, starting, stopping or at a jump of the acceleration, at the
      sample ``t0[j]``.
    * A **limit** (over torque, over speed, over battery, outside the map)
      starts inside its first step: over speed where the speed passes the top
      speed ``v_top`` in an accelerating step; over torque where the torque
      margin ``T_max - T`` changes sign between the mid-points of the
      previous and this step; otherwise at ``t0[j]``. It ends at the start of
      the first step without it. ``prev_flags`` (updated in place) carries
      each flag over from the previous segment.

    Distance and SOC at each event are interpolated linearly in time between
    the step ends (``distance``, ``soc``, with the segment's start values
    ``t_start``, ``d_start``, ``soc_start`` before them), as ``np.interp``.
    Returns ``(values[n_ev, 6], codes[n_ev], counts[N_FLAG])``: per event its
    time, distance, SOC and three numbers for its message (the modes before
    and after; the torque, the envelope's torque and the speed; the target
    speed), its code (``EV_*``) and the number of steps with each flag.
    """
    n = t1.size
    t_all = np.empty(n + 1)
    d_all = np.empty(n + 1)
    soc_all = np.empty(n + 1)
    t_all[0], d_all[0], soc_all[0] = t_start, d_start, soc_start
    for i in range(n):
        t_all[i + 1], d_all[i + 1], soc_all[i + 1] = t1[i], distance[i], soc[i]
    cap = 64
    vals = np.empty((cap, 6))
    codes = np.empty(cap, dtype=np.int64)
    counts = np.zeros(N_FLAG, dtype=np.int64)
    k = 0
    prev_mode = last_mode if last_mode >= 0 else (int(mode[0]) if n else 0)
    times = np.empty(N_FLAG * 2)
    ecodes = np.empty(N_FLAG * 2, dtype=np.int64)
    # whether the step before has a limit flag (prev_flags before the first): steps with none,
    # before or now, have no limit event (most steps; their flags are only counted)
    any_before = False
    for r in range(N_FLAG - 1):
        any_before = any_before or prev_flags[r]
    for j in range(n):
        any_now = False
        for r in range(N_FLAG):
            flag = flags[r, j]
            counts[r] += flag
            if r > 0:
                any_now = any_now or flag
        found = 0
        m0 = prev_mode
        m1 = int(mode[j])
        if with_modes and m1 != prev_mode:
            tm1 = 0.5 * (t0[j] + t1[j])
            pb = f[j, _PSHAFT]
            if j == 0:
                ta, pa, acc_a = t_all[0], pb, math.nan
            else:
                ta, pa, acc_a = 0.5 * (t0[j - 1] + t1[j - 1]), f[j - 1, _PSHAFT], f[j - 1, _A]
            crossing = ((pa > 0) != (pb > 0)) and pa != pb
            acc_b = f[j, _A]
            smooth = (
                crossing
                and prev_mode != _STANDSTILL
                and m1 != _STANDSTILL
                and abs(acc_a - acc_b) <= 1e-12 + 1e-9 * abs(acc_b)
            )
            if smooth:
                frac = min(max(pa / (pa - pb), 0.0), 1.0)
                tt = ta + (tm1 - ta) * frac
            else:
                tt = t0[j]
            times[found] = tt
            ecodes[found] = EV_MODE
            found += 1
        for r in range(N_FLAG - 1 if any_now or any_before else 0):
            now = flags[r + 1, j]
            before = prev_flags[r] if j == 0 else flags[r + 1, j - 1]
            if now and not before:
                tt = t0[j]
                if r == 1:  # over speed
                    if v1[j] > v0[j] and v0[j] < v_top:
                        tt = t0[j] + (t1[j] - t0[j]) * (v_top - v0[j]) / (v1[j] - v0[j])
                elif r == 0 and j > 0:  # over torque
                    m_a = f[j - 1, _TMAX] - f[j - 1, _TMOT]
                    m_b = f[j, _TMAX] - f[j, _TMOT]
                    if m_a > 0 > m_b:
                        tm0 = 0.5 * (t0[j - 1] + t1[j - 1])
                        tm1 = 0.5 * (t0[j] + t1[j])
                        tt = tm0 + (tm1 - tm0) * m_a / (m_a - m_b)
                times[found] = tt
                ecodes[found] = EV_START[r]
                found += 1
            elif before and not now:
                times[found] = t0[j]
                ecodes[found] = EV_END[r]
                found += 1
        prev_mode = m1
        any_before = any_now
        for e in range(found):
            if k == cap:  # grow (element by element: numba's slice assignment is slow to compile)
                cap *= 2
                vals2 = np.empty((cap, 6))
                codes2 = np.empty(cap, dtype=np.int64)
                for x in range(k):
                    codes2[x] = codes[x]
                    for y in range(6):
                        vals2[x, y] = vals[x, y]
                vals, codes = vals2, codes2
            tt = times[e]
            c = ecodes[e]
            vals[k, 0] = tt
            vals[k, 1] = _interp(tt, t_all, d_all, j)
            vals[k, 2] = _interp(tt, t_all, soc_all, j)
            if c == EV_MODE:
                vals[k, 3] = float(m0)
                vals[k, 4] = float(m1)
                vals[k, 5] = 0.0
            elif c == EV_START[0]:
                vals[k, 3] = f[j, _TMOT]
                vals[k, 4] = f[j, _TMAX]
                vals[k, 5] = f[j, _NMOT]
            else:
                vals[k, 3] = vt1[j]
                vals[k, 4] = 0.0
                vals[k, 5] = 0.0
            codes[k] = c
            k += 1
    if n:
        for r in range(N_FLAG - 1):
            prev_flags[r] = flags[r + 1, n - 1]
    return vals[:k], codes[:k], counts


# --------------------------------------------------------------------------- batch

#: Rows of :func:`lap_sums`: the energy rows of :func:`accumulate` up to traction (kinds,
#: terminal, cell, recovered, traction), then the number of steps with each flag.
N_CELL_ENERGY = CUM_TRACTION + 1
N_CELL = N_CELL_ENERGY + N_FLAG


_F3 = "float64[:, :, ::1]"


@compiled(
    _sig(
        (_F2, _F2, _F3),
        _F2,
        *_PACKED,
        _F1,
        _F1,
        _F1,
        _F1,
        _BOOL,
        _F1,
        _F1,
        _F1,
        _I64,
        _I64,
        _F2,
        _F1,
        _BOOL,
        _INT,
        _INT,
    ),
    nogil=True,
)
def lap_sums(
    params: Array,
    speed_grid: Array,
    torque_grid: Array,
    table: Array,
    regen_table: Array,
    tables1: tuple[Array, ...],
    tables2: tuple[Array, Array],
    v0: Array,
    v1: Array,
    dt: Array,
    grade: Array,
    has_grade: bool,
    slope: Array,
    payload_kg: Array,
    auxiliary_w: Array,
    start: NDArray[np.int64],
    upto: NDArray[np.int64],
    init: Array,
    q_start: Array,
    want_charge: bool,
    every: int,
    block: int,
) -> tuple[Array, Array, Array]:
    """Sums over steps ``start[r] .. upto[r]-1`` of a lap for every variant: the batch engine's.

    Variant ``r`` (row ``r`` of ``params``) runs :func:`kernel` on slope
    ``grade + slope[r]`` (or ``slope[r]`` without a grade column) with its
    own payload and auxiliary load, ``block`` steps at a time (bounded
    memory whatever the lap's length). The sums start from ``init[:, r]``
    and add the steps in order, as the engine accumulates them; ``q_start[r]``
    is the charge drawn before step ``start[r]`` (it sets the SOC the kernel
    starts from; only a full pack depends on it here). Returns

    * the charge drawn by the end of each step, from step 0, ``cumsum(I dt)``
      [C] as ``(variants, steps)`` when ``want_charge`` (else an empty array;
      summed as ``np.cumsum`` sums, so bit for bit its result);
    * ``(N_CELL, variants)`` sums: the energies of each kind [J], then the
      count of steps with each flag;
    * with ``every > 0``, checkpoints ``(N_CELL, variants, n)``: the running
      sums before steps ``0, every, 2 every, ...``, from which a later call
      sums a partial lap in at most ``every`` steps (bit for bit the same
      as from the start).

    Each variant is summed on its own (in a running-sum vector of its own;
    the next checkpoint is a counter, not a division per step), so a call on
    a range of the rows gives those rows' values of the whole: compiled
    ``nogil``, the batch engine runs ranges of a chunk's variants in threads
    at once (:func:`evsim.sim.batch._by_rows`), with results that do not
    depend on the number of threads. Nearly all of the time is :func:`kernel`'s
    own (about 90 % on NEDC).
    """
    nv = params.shape[0]
    m = v0.size
    dq = np.empty((nv, m) if want_charge else (0, 0))
    sums = np.empty((N_CELL, nv))
    n_ck = (m + every - 1) // every if every > 0 else 0
    ck = np.empty((N_CELL, nv, n_ck))
    e = np.empty(N_CUM)
    run = np.empty(N_CELL)  # the variant's running sums (contiguous, not a strided column)
    no_ext = np.zeros((N_EXT, 0))  # (a global array is read-only to numba: a local one)
    for r in range(nv):
        for q in range(N_CELL):
            run[q] = init[q, r]
        q_run = q_start[r]
        cq = 0.0
        # the next step whose running sums are kept: a counter, not a division per step
        next_ck = (start[r] + every - 1) // every * every if every > 0 else -1
        for a in range(start[r], upto[r], block):
            b = min(a + block, upto[r])
            whole = a == 0 and b == m
            va = v0 if whole else v0[a:b].copy()
            vb = v1 if whole else v1[a:b].copy()
            h = dt if whole else dt[a:b].copy()
            slope_row = np.empty(b - a)
            for i in range(b - a):
                slope_row[i] = grade[a + i] + slope[r] if has_grade else slope[r]
            f, flags, _mode = kernel(
                params[r],
                speed_grid,
                torque_grid,
                table,
                regen_table,
                tables1,
                tables2,
                va,
                vb,
                h,
                slope_row,
                no_ext,
                payload_kg[r],
                auxiliary_w[r],
                q_run,
                False,
                -1.0,  # no debt: battery-limited variants are re-run by the engine
            )
            for i in range(b - a):
                if a + i == next_ck:
                    for q in range(N_CELL):
                        ck[q, r, next_ck // every] = run[q]
                    next_ck += every
                _step_energies(f, i, va[i], vb[i], e)
                for q in range(N_CELL_ENERGY):
                    run[q] += e[q]
                for q in range(N_FLAG):
                    if flags[q, i]:
                        run[N_CELL_ENERGY + q] += 1.0
                q_run += e[CUM_CHARGE]
                if want_charge:  # np.cumsum's sums: the first step's charge, then each added
                    cq = e[CUM_CHARGE] if a + i == 0 else cq + e[CUM_CHARGE]
                    dq[r, a + i] = cq
        for q in range(N_CELL):
            sums[q, r] = run[q]
    return dq, sums, ck


@compiled(
    _sig(
        (_F2, _B2),
        _F2,
        *_PACKED,
        _F1,
        _F1,
        _F1,
        _F1,
        _F1,
        _F1,
        _F1,
    ),
    nogil=True,
)
def variant_steps(
    params: Array,
    speed_grid: Array,
    torque_grid: Array,
    table: Array,
    regen_table: Array,
    tables1: tuple[Array, ...],
    tables2: tuple[Array, Array],
    v0: Array,
    v1: Array,
    dt: Array,
    slope: Array,
    payload_kg: Array,
    auxiliary_w: Array,
    q0: Array,
) -> tuple[Array, NDArray[np.bool_]]:
    """One step per variant (row ``r`` of ``params`` steps ``v0[r] -> v1[r]``, ``q0[r]`` drawn
    before it): the kernel's float rows and flags as ``(N_FLOAT, variants)`` and
    ``(N_FLAG, variants)``. Compiled ``nogil``: the batch engine evaluates ranges
    of the variants in threads at once (each row on its own, so bit for bit the
    same as in one call)."""
    nv = params.shape[0]
    out = np.empty((N_FLOAT, nv))
    fl = np.empty((N_FLAG, nv), dtype=np.bool_)
    a = np.empty(1)
    b = np.empty(1)
    h = np.empty(1)
    s = np.empty(1)
    no_ext = np.zeros((N_EXT, 0))
    for r in range(nv):
        a[0], b[0], h[0], s[0] = v0[r], v1[r], dt[r], slope[r]
        f, flags, _mode = kernel(
            params[r],
            speed_grid,
            torque_grid,
            table,
            regen_table,
            tables1,
            tables2,
            a,
            b,
            h,
            s,
            no_ext,
            payload_kg[r],
            auxiliary_w[r],
            q0[r],
            True,
            -1.0,
        )
        for q in range(N_FLOAT):
            out[q, r] = f[0, q]
        for q in range(N_FLAG):
            fl[q, r] = flags[q, 0]
    return out, fl


@compiled(
    _sig((_I64, _B1), _F2, _F1, _F1),
)
def first_reaching(
    cum: Array, offset: Array, target: Array
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Per row ``r``: the first ``k`` with ``offset[r] + cum[r, k] >= target[r]``, and whether there is one.

    Where a row never reaches its target ``k`` is 0 (as ``np.argmax`` of a row
    of False). The batch engine's threshold search: the same comparison as
    ``np.argmax(offset[:, None] + cum >= target[:, None], axis=1)``, bit for
    bit, but each row is scanned only up to its crossing and no
    ``(rows, steps)`` temporaries are made.
    """
    nv, m = cum.shape
    k = np.zeros(nv, dtype=np.int64)
    hit = np.zeros(nv, dtype=np.bool_)
    for r in range(nv):
        q, t = offset[r], target[r]
        for i in range(m):
            if q + cum[r, i] >= t:
                k[r] = i
                hit[r] = True
                break
    return k, hit


#: the engine's per-run calls, without the ahead-of-time module's argument check
#: (:func:`evsim.physics.equation.unchecked`: the engine passes its own plain arrays)
kernel_unchecked = unchecked(kernel)
accumulate_unchecked = unchecked(accumulate)
segment_events_unchecked = unchecked(segment_events)
