"""Many variants of a vehicle on one input, evaluated at once: vectorised over a variant axis.

What it computes
----------------
For every variant, exactly what :func:`evsim.sim.engine.simulate` reports for a
repeating input under the ``ignore`` policy: the range (distance, time, lap)
at each SOC threshold, and at the stop (the lowest threshold) the distance,
duration, charge, energies of every kind of the balance, terminal and cell
energy, recovered and traction energy and the limit flags. It agrees with
``simulate`` to round-off (tests hold ranges to 1e-9 relative).

How
---
Under ``ignore`` the vehicle follows the trace whatever it demands, so every
lap of a repeated input is the same: one lap is evaluated for every variant
by the compiled kernel simulate runs (:func:`evsim.sim.kernel.lap_sums`, one
row of parameters per variant, from the vehicle's parameters stacked as
``(n_variants, 1)`` columns), and the run is then solved lap-free. With the
lap's cumulative charge ``q_k`` (step ends), its total ``Q_lap`` and its
highest prefix ``q_max``, a threshold charge ``Q_thr`` is first reached in
lap ``j = ceil((Q_thr - q_max) / Q_lap)`` (0-based, ``j >= 0``), at the first
step of that lap with ``j Q_lap + q_k >= Q_thr``; inside the step charge is
linear in time (constant current), as in the engine. The lowest threshold
ends the run: like the engine, its step is split at the crossing and the
split step re-evaluated at its own mean speed until the crossing time is
self-consistent. Totals at the stop are ``j`` laps plus the partial lap.
"Laps" are accumulated by the engine's own sequential sums, so even the
round-off follows it.

One pass over the lap sums each variant's lap and keeps the charge of each
step (what locates the thresholds) and the running sums every
:data:`CHECKPOINT_STEPS` steps; the partial lap before the stop's step is
then summed on from the checkpoint before it. No per-step energies are kept.
Memory is bounded: variants are processed in chunks of at most
``chunk_cells`` kernel cells (variant x step), and the kernel runs on at
most :data:`KERNEL_BLOCK_STEPS` steps at a time, however long the lap.
Chunks run in this process, in a pool of local processes, or on a Dask
cluster; chunk boundaries depend only on
``chunk_cells``, never on the number of workers, so every way of running
gives bit-identical results. Each chunk returns only its variants' summaries.
In this process (a batch too small for the pool, or ``workers=1``) the
compiled passes of a chunk split its variants over ``NUMBA_NUM_THREADS``
threads (:func:`_by_rows`; plain threads joined inside each call, so no
threading layer is started and a later ``fork`` is safe); pool and Dask
workers run one thread each, the pool's processes already using the cores.
Every variant is evaluated on its own, so the split changes nothing in the
results either.

Where the time goes (issue 15, e2o on NEDC): nearly all of it is the
kernel's per-step work; what is around it is kept small. Chunks are large
(:data:`CHUNK_CELLS`), so their fixed cost in numpy is a few per cent; the
threshold search scans each variant's cumulative charge only up to its
crossing, compiled (:func:`evsim.sim.kernel.first_reaching`), without
``(variants, steps)`` temporaries; the split step's fixed point re-evaluates
only the variants still iterating.

What falls back
---------------
Inputs the lap argument does not cover are evaluated variant by variant with
:func:`evsim.sim.engine.simulate` (and logged, never silently): the ``follow``
policy (the achieved speed depends on the vehicle), scheduled events, and
distance, time or lap stops; after the batch, the variants whose first lap
met a full pack or the pack's power limit (see :func:`_battery_limited`).
Grade columns are covered (per-step slope).
A parameter the kernel only takes as a scalar (it branches on it in Python)
splits the batch into groups of equal values; :func:`scalar_only_parameters`
says which those are for the installed engine.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cache
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from evsim.constants import RPM_TO_RADPS
from evsim.errors import InputError, did_you_mean
from evsim.model.components import (
    BOOL_PATHS,
    Battery,
    Chassis,
    Gearbox,
    Motor,
    Regen,
    Tyres,
    Vehicle,
)
from evsim.physics.equation import MODE
from evsim.sim.engine import (
    ENERGY_KINDS,
    LOAD_PATHS,
    RunResult,
    RunSettings,
    StepParams,
    Trace,
    compiled_kernels,
    simulate,
    step_energies_j,
    threshold_label,
)

Array = NDArray[np.float64]

#: Default bound on the kernel cells (variants x steps) of one chunk: each cell keeps its
#: step's charge and the cumulative charge (two float64) and 1/CHECKPOINT_STEPS of the
#: running sums, about 40 MB per worker. Large enough that a chunk's fixed cost (the
#: threshold search, the split step, in numpy over the chunk's variants) is small beside
#: its kernel time: at 131,072 cells (111 NEDC variants) it was about a third, and at
#: 524,288 (444) still a fifth once the kernel had become 23 % faster (issue 15: 4,000
#: NEDC variants in one thread, 5 alternating rounds, 5.99 -> 6.63 M cells/s with this
#: bound; a worker's peak RSS 54 -> 78 MB at 10,000 variants).
CHUNK_CELLS = 2_097_152
#: Longest run of steps the compiled kernel evaluates at once for one variant (its working
#: memory: about 40 floats for each of these steps).
KERNEL_BLOCK_STEPS = 65_536
#: Running sums are kept every this many steps of the first pass, so the second (the partial
#: lap before a stop) evaluates at most this many steps per variant (half on average: with
#: 32, about 1.4 % of a NEDC lap on top of the first pass).
CHECKPOINT_STEPS = 32

#: Below this many kernel cells a batch runs in this process unless workers are asked for.
SMALL_BATCH_CELLS = 2_000_000
#: How long to try to reach a Dask scheduler before giving up [s].
DASK_CONNECT_TIMEOUT_S = 20.0
#: How much longer the handshake after the connection may take before evsim gives up [s].
DASK_HANDSHAKE_GRACE_S = 10.0

#: Parameter path -> (component attribute of Vehicle, field). ``None`` component: the Vehicle itself.
PATH_FIELDS: dict[str, tuple[str | None, str]] = {
    "vehicle.mass_kg": ("chassis", "mass_kg"),
    "vehicle.frontal_area_m2": ("chassis", "frontal_area_m2"),
    "vehicle.drag_coefficient": ("chassis", "drag_coefficient"),
    "vehicle.rotating_mass_factor": ("chassis", "rotating_mass_factor"),
    "vehicle.rotating_mass_in_inertia": ("chassis", "rotating_mass_in_inertia"),
    "vehicle.top_speed_kmh": (None, "top_speed_kmh"),
    "vehicle.acceleration_0_60_s": (None, "acceleration_0_60_s"),
    "environment.gravity_mps2": ("environment", "gravity_mps2"),
    "environment.air_density_kgpm3": ("environment", "air_density_kgpm3"),
    "environment.wind_mps": ("environment", "wind_mps"),
    "environment.ambient_temperature_c": ("environment", "ambient_temperature_c"),
    "environment.road_wet": ("environment", "road_wet"),
    "vehicle.coastdown.a_n": ("coastdown", "a_n"),
    "vehicle.coastdown.b_n_per_mps": ("coastdown", "b_n_per_mps"),
    "vehicle.coastdown.c_n_per_mps2": ("coastdown", "c_n_per_mps2"),
    "tyres.diameter_m": ("tyres", "diameter_m"),
    "tyres.rolling_f0": ("tyres", "f_r0"),
    "tyres.rolling_f1": ("tyres", "f_r1"),
    "tyres.rolling_f4": ("tyres", "f_r4"),
    "tyres.bearing_k_b": ("tyres", "k_b"),
    "tyres.rolling_temperature_coefficient_per_k": (
        "tyres",
        "rolling_temperature_coefficient_per_k",
    ),
    "tyres.rolling_wet_factor": ("tyres", "rolling_wet_factor"),
    "drivetrain.gear_ratio": ("gearbox", "ratio"),
    "drivetrain.gearbox_efficiency": ("gearbox", "efficiency"),
    "motor.torque_max_nm": ("motor", "torque_max_nm"),
    "motor.power_max_w": ("motor", "power_max_w"),
    "motor.speed_max_rpm": ("motor", "speed_max_rpm"),
    "motor.constant_efficiency": ("motor", "constant_efficiency"),
    "motor.loss_model.copper_w_per_nm2": ("motor.loss_model", "copper_w_per_nm2"),
    "motor.loss_model.iron_w_per_radps": ("motor.loss_model", "iron_w_per_radps"),
    "motor.loss_model.windage_w_per_radps3": ("motor.loss_model", "windage_w_per_radps3"),
    "motor.loss_model.constant_w": ("motor.loss_model", "constant_w"),
    "motor.loss_model.base_speed_rpm": ("motor.loss_model", "base_speed_rpm"),
    "battery.open_circuit_voltage_v": ("battery", "open_circuit_voltage_v"),
    "battery.resistance_ohm": ("battery", "resistance_ohm"),
    "battery.capacity_ah": ("battery", "capacity_ah"),
    "battery.initial_soc": ("battery", "initial_soc"),
    "battery.soc_max": ("battery", "soc_max"),
    "battery.temperature_c": ("battery", "temperature_c"),
    "auxiliary.power_w": (None, "auxiliary_w"),
    "auxiliary.cold_w_per_k": (None, "auxiliary_cold_w_per_k"),
    "auxiliary.cold_threshold_c": (None, "auxiliary_cold_threshold_c"),
    "auxiliary.hvac_model.heating_threshold_c": ("hvac_model", "heating_threshold_c"),
    "auxiliary.hvac_model.heating_w_per_k": ("hvac_model", "heating_w_per_k"),
    "auxiliary.hvac_model.heating_max_w": ("hvac_model", "heating_max_w"),
    "auxiliary.hvac_model.cooling_threshold_c": ("hvac_model", "cooling_threshold_c"),
    "auxiliary.hvac_model.cooling_w_per_k": ("hvac_model", "cooling_w_per_k"),
    "auxiliary.hvac_model.cooling_max_w": ("hvac_model", "cooling_max_w"),
    "regen.fraction": ("regen", "fraction"),
    "regen.max_torque_nm": ("regen", "max_torque_nm"),
    "regen.max_power_w": ("regen", "max_power_w"),
    "regen.fade_speed_kmh": ("regen", "fade_speed_kmh"),
    "regen.limit_to_envelope": ("regen", "limit_to_envelope"),
}
#: Fields the kernel reads in a Python ``if`` in some versions; probed by :func:`scalar_only_parameters`.
_PROBED = ("regen.fade_speed_kmh", "battery.resistance_ohm", "motor.constant_efficiency")
#: Fields that do not enter the physics (reported only).
_REPORT_ONLY = ("vehicle.top_speed_kmh", "vehicle.acceleration_0_60_s")
#: Iterations of the split-step fixed point (the engine stops at 4; see the report to the lead).
_SPLIT_ITERATIONS = 60
#: the kernel's flags (evsim.sim.kernel.FLAG_COLUMNS), in its order
FLAG_KINDS = (
    "limited",
    "over_torque",
    "over_speed",
    "over_battery",
    "outside_map",
    "full_pack",
    "charge_limited",
)


# --------------------------------------------------------------------------- variants


def parameter_value(veh: Vehicle, path: str) -> Any:
    """The value of a parameter path in a vehicle (``None`` where the component is absent)."""
    comp, attr = _field(path)
    obj = _component(veh, comp)
    return None if obj is None else getattr(obj, attr)


def _field(path: str) -> tuple[str | None, str]:
    if path not in PATH_FIELDS:
        raise InputError(
            f"unknown parameter{did_you_mean(path, [*PATH_FIELDS, *LOAD_PATHS])}",
            key=path,
            expected="a parameter path such as drivetrain.gear_ratio (tyres.size: use tyres.diameter_m)",
        )
    return PATH_FIELDS[path]


def _component(veh: Vehicle, comp: str | None) -> Any:
    if comp is None:
        return veh
    if comp == "motor.loss_model":
        return veh.motor.loss_model
    return getattr(veh, comp)


def with_values(veh: Vehicle, values: Mapping[str, Any]) -> Vehicle:
    """A copy of ``veh`` with parameters set by path (scalars, or ``(n, 1)`` arrays for a stack).

    Follows :func:`evsim.inputs.vehicle.build_vehicle`: a loss model whose base speed
    was not given keeps following ``power_max / torque_max``. Load paths
    (``road.*``, ``loads.*``) are not vehicle parameters and are refused.
    """
    by_comp: dict[str | None, dict[str, Any]] = {}
    for path, val in values.items():
        if path in LOAD_PATHS:
            raise InputError(
                "a load, not a vehicle parameter",
                key=path,
                expected="a vehicle path; pass loads to run_batch",
            )
        comp, attr = _field(path)
        if comp == "motor.loss_model" and veh.motor.loss_model is None:
            raise InputError(
                "the vehicle's motor has no loss model",
                key=path,
                expected="a vehicle with [motor.loss_model] (its map or constant efficiency cannot take loss coefficients)",
            )
        if path == "motor.constant_efficiency" and veh.motor.constant_efficiency is None:
            raise InputError(
                "the vehicle's motor has no constant efficiency",
                key=path,
                expected="a vehicle with motor.constant_efficiency",
            )
        by_comp.setdefault(comp, {})[attr] = val
    mo = veh.motor
    lm_changes = by_comp.pop("motor.loss_model", {})
    mo_changes = by_comp.pop("motor", {})
    if (
        mo.loss_model is not None
        and "base_speed_rpm" not in lm_changes
        and veh.parameters.get("motor.loss_model.base_speed_rpm", 0.0) is None
        and ("power_max_w" in mo_changes or "torque_max_nm" in mo_changes)
    ):
        p = mo_changes.get("power_max_w", mo.power_max_w)
        t = mo_changes.get("torque_max_nm", mo.torque_max_nm)
        lm_changes["base_speed_rpm"] = p / (t * RPM_TO_RADPS)
    if lm_changes:
        assert mo.loss_model is not None
        mo_changes["loss_model"] = replace(mo.loss_model, **lm_changes)
    changes: dict[str, Any] = by_comp.pop(None, {})
    if mo_changes:
        changes["motor"] = replace(mo, **mo_changes)
    for comp, ch in by_comp.items():
        assert comp is not None
        changes[comp] = replace(getattr(veh, comp), **ch)
    if all(np.ndim(v) == 0 for v in values.values()):
        params = dict(veh.parameters)
        for path, val in values.items():
            params[path] = val
        changes["parameters"] = params
    return replace(veh, **changes)


@dataclass(frozen=True)
class VariantSet:
    """Variants as a base vehicle and columns of parameter values (one row per variant).

    ``columns`` maps parameter paths (vehicle paths and ``road.slope_pct``,
    ``loads.payload_kg``, ``loads.auxiliary_w``) to 1-D arrays of length ``n``.
    Vehicle parameters absent from ``columns`` keep the base's values; loads
    absent from it come from the run settings.
    """

    base: Vehicle
    columns: dict[str, NDArray[Any]]
    n: int

    def vehicle(self, i: int) -> Vehicle:
        """Variant ``i`` as an ordinary (scalar) Vehicle."""
        vals = {p: _scalar(c[i]) for p, c in self.columns.items() if p not in LOAD_PATHS}
        return with_values(self.base, vals) if vals else self.base

    def settings(self, i: int, settings: RunSettings) -> RunSettings:
        """Run settings of variant ``i`` (its loads)."""
        sl, pl_, aux = _loads(self, settings)
        return replace(
            settings,
            params=StepParams(float(sl[i]), float(pl_[i]), float(aux[i])),
        )


def _scalar(x: Any) -> Any:
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    return float(x)


def variant_set(
    variants: Sequence[Vehicle] | pl.DataFrame | Mapping[str, Any],
    vehicle: Vehicle | None = None,
    bounds: Mapping[str, Any] | None = None,
) -> VariantSet:
    """Normalise what :func:`run_batch` accepts into a :class:`VariantSet` (see its ``bounds``)."""
    if isinstance(variants, pl.DataFrame | Mapping):
        if vehicle is None:
            raise InputError(
                "a parameter table needs a base vehicle",
                key="vehicle",
                expected="run_batch(table, trace, settings, vehicle=load_vehicle(...))",
            )
        cols: dict[str, NDArray[Any]] = {}
        items = (
            [(c, variants[c].to_numpy()) for c in variants.columns]
            if isinstance(variants, pl.DataFrame)
            else [(c, np.asarray(v)) for c, v in variants.items()]
        )
        n = None
        for name, arr in items:
            if name == "variant":
                continue
            if name not in PATH_FIELDS and name not in LOAD_PATHS:
                raise InputError(
                    f"unknown parameter column{did_you_mean(name, [*PATH_FIELDS, *LOAD_PATHS])}",
                    key=name,
                    expected="columns named by parameter paths (and optionally 'variant')",
                )
            a = np.asarray(arr)
            if a.ndim != 1:
                raise InputError("not a column", key=name, value=a.shape, expected="a 1-D column")
            if n is None:
                n = a.size
            elif a.size != n:
                raise InputError(
                    "columns of different lengths", key=name, value=a.size, expected=f"{n} values"
                )
            cols[name] = a.astype(bool) if name in BOOL_PATHS else a.astype(float)
        if n is None:
            n = variants.height if isinstance(variants, pl.DataFrame) else 0
        _check_columns(vehicle, cols, bounds)
        return VariantSet(vehicle, cols, int(n))
    vs = list(variants)
    if not vs:
        raise InputError("no variants", key="variants", expected="at least one vehicle")
    base = vs[0]
    cols = {}
    for path in PATH_FIELDS:
        if path in _REPORT_ONLY:
            continue
        vals = [parameter_value(v, path) for v in vs]
        if any(x is None for x in vals):
            if all(x is None for x in vals):
                continue
            raise InputError(
                "the variants' motors are not of one kind",
                key=path,
                expected="vehicles whose motors all use the same efficiency description",
            )
        if any(x != vals[0] for x in vals):
            cols[path] = np.asarray(vals, dtype=bool if path in BOOL_PATHS else float)
    for v in vs[1:]:
        if not _same_structure(base, v):
            raise InputError(
                "the variants differ in more than numeric parameters (motor map, motor kind)",
                key="variants",
                expected="vehicles that differ only by parameter values; run other maps as separate batches",
            )
    return VariantSet(base, cols, len(vs))


def _same_structure(a: Vehicle, b: Vehicle) -> bool:
    ma, mb = a.motor, b.motor
    if (ma.efficiency_map is None) != (mb.efficiency_map is None):
        return False
    if ma.efficiency_map is not None and mb.efficiency_map is not None:
        ea, eb = ma.efficiency_map, mb.efficiency_map
        if ea is not eb and not (
            np.array_equal(ea.speed_rpm, eb.speed_rpm)
            and np.array_equal(ea.torque_nm, eb.torque_nm)
            and np.array_equal(ea.efficiency, eb.efficiency)
            and _same_table(ea.regen_efficiency, eb.regen_efficiency)
        ):
            return False
    return (ma.loss_model is None) == (mb.loss_model is None) and (
        ma.constant_efficiency is None
    ) == (mb.constant_efficiency is None)


def _same_table(a: Array | None, b: Array | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))


def _check_columns(
    base: Vehicle, cols: dict[str, NDArray[Any]], bounds: Mapping[str, Any] | None
) -> None:
    """Every value finite and within ``bounds`` (spec nodes by path), checked vectorised.

    The bounds are the input formats' (``evsim.inputs.parameters.all_parameter_paths()``),
    handed down by the caller: the engines sit below the readers and never import them.
    """
    specs = bounds or {}
    for path, a in cols.items():
        if path in BOOL_PATHS:
            continue
        comp, _ = PATH_FIELDS.get(path, (None, ""))
        if comp == "motor.loss_model" and base.motor.loss_model is None:
            with_values(base, {path: 1.0})  # raises the explanation
        if path == "motor.constant_efficiency" and base.motor.constant_efficiency is None:
            with_values(base, {path: 0.9})
        node = specs.get(path)
        if node is None:
            bad = ~np.isfinite(a)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(
                    f"variant {i}: not a finite number",
                    key=path,
                    value=float(a[i]),
                    expected="a finite number",
                )
            continue
        bad = ~np.isfinite(a)
        if node.allow_inf:
            bad = np.isnan(a)
        if node.minimum is not None:
            bad |= (a < node.minimum) | ((a == node.minimum) & node.exclusive_minimum)
        if node.maximum is not None:
            bad |= (a > node.maximum) | ((a == node.maximum) & node.exclusive_maximum)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"variant {i}: value out of bounds ({int(bad.sum())} of {a.size} variants)",
                key=path,
                value=float(a[i]),
                expected=node.describe(),
            )


def _loads(vs: VariantSet, s: RunSettings) -> tuple[Array, Array, Array]:
    n = vs.n
    p = s.params
    slope = vs.columns.get("road.slope_pct")
    payload = vs.columns.get("loads.payload_kg")
    aux = vs.columns.get("loads.auxiliary_w")
    if aux is None:
        aux = vs.columns.get("auxiliary.power_w")
    return (
        np.full(n, p.slope_pct) if slope is None else np.asarray(slope, dtype=float),
        np.full(n, p.payload_kg) if payload is None else np.asarray(payload, dtype=float),
        np.full(n, p.auxiliary_w) if aux is None else np.asarray(aux, dtype=float),
    )


# --------------------------------------------------------------------------- what the kernel takes as arrays


@cache
def _probe(path: str) -> bool:
    """Whether the compiled kernel's packing takes ``path`` as an ``(n, 1)`` column, row for row."""
    compiled = compiled_kernels()
    veh = Vehicle(
        "probe",
        Chassis(1000.0, 2.0, 0.3, 1.05),
        Tyres("probe", 0.55, 0.009, 0.001, 0.001, 0.005),
        Gearbox(8.0, 0.97),
        Motor(50.0, 20000.0, 8000.0, constant_efficiency=0.9),
        Battery(50.0, 0.01, 100.0),
        300.0,
        Regen(fraction=0.8, fade_speed_kmh=5.0),
    )
    a, b = {
        "regen.fade_speed_kmh": (0.0, 8.0),
        "battery.resistance_ohm": (0.0, 0.02),
        "motor.constant_efficiency": (0.85, 0.9),
        "vehicle.rotating_mass_in_inertia": (False, True),
        "regen.limit_to_envelope": (False, True),
    }[path]
    try:
        stacked = compiled.Packed(with_values(veh, {path: np.array([[a], [b]], dtype=float)}), 2)
        for i, x in enumerate((a, b)):
            one = compiled.Packed(with_values(veh, {path: x}))
            if not np.array_equal(stacked.params[i], one.params):
                return False
    except (ValueError, TypeError):
        return False
    return True


def scalar_only_parameters() -> list[str]:
    """Parameter paths the kernel cannot take per variant: batches split by their value.

    Empty for the compiled kernel, which takes every parameter per variant;
    kept as a probe so a kernel that cannot is split into groups, not wrong.
    """
    return [p for p in (*_PROBED, *BOOL_PATHS) if not _probe(p)]


# --------------------------------------------------------------------------- chunk evaluation


@dataclass(frozen=True)
class _Task:
    """One chunk of variants: a stacked vehicle and its loads (pickled to workers)."""

    vehicle: Vehicle
    time_s: Array
    speed_mps: Array
    grade_pct: Array | None
    settings: RunSettings
    slope_pct: Array
    payload_kg: Array
    auxiliary_w: Array
    chunk_cells: int
    #: threads the compiled passes split the chunk's variants over (1 in pool and Dask workers)
    threads: int = 1


_SUM_KEYS = (*ENERGY_KINDS, "terminal", "recovered", "traction")
#: Rows of evsim.sim.kernel.lap_sums' sums, by name.
_CELL_KEYS = (*ENERGY_KINDS, "terminal", "cell", "recovered", "traction", *FLAG_KINDS)


def _step_sums(k: dict[str, Array]) -> dict[str, Array]:
    """Per-step quantities summed into a run's totals [J], and flags (0/1)."""
    dt = k["dt_s"]
    en = step_energies_j(k)
    out = {kind: np.broadcast_to(en[kind], k["battery_current_a"].shape) for kind in ENERGY_KINDS}
    out["terminal"] = k["battery_power_w"] * dt
    mm = k["motor_mech_power_w"]
    out["recovered"] = np.where(mm < 0, -mm, 0.0) * dt
    ps = k["shaft_power_w"]
    out["traction"] = np.broadcast_to(np.where(ps > 0, ps, 0.0) * dt, mm.shape)
    for f in FLAG_KINDS:
        out[f] = np.broadcast_to(k[f], mm.shape)
    return out


def _plain(x: Any) -> Array:
    """A writable, contiguous float64 array (the compiled kernel's signature)."""
    return np.require(x, dtype=np.float64, requirements=["C", "W"])


def _col(x: Any, n: int) -> Array:
    """A vehicle field (scalar or (n, 1)) as a length-n vector."""
    return np.broadcast_to(np.asarray(x, dtype=float).reshape(-1), (n,)).astype(float)


#: Fewest variants a thread of :func:`_by_rows` is given: a lap pass (about a millisecond a
#: variant on NEDC), and a single step per variant (about a microsecond each).
_ROWS_PER_THREAD_LAP = 4
_ROWS_PER_THREAD_STEP = 512


def kernel_threads() -> int:
    """Threads a batch run in this process uses for its compiled passes: ``NUMBA_NUM_THREADS``.

    numba's own setting (default: the machine's cores), read from its
    configuration without starting numba's threading layer; 1 where numba
    runs as plain Python (``NUMBA_DISABLE_JIT=1``: the GIL would serialise them).
    On the ahead-of-time module (whose passes release the GIL the same way) the
    same variable is read here, with numba's default, so numba is not imported.
    """
    if MODE == "python":
        return 1
    if MODE == "aot":
        text = os.environ.get("NUMBA_NUM_THREADS", "").strip()
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        try:
            n = int(text) if text else cores
        except ValueError:
            n = cores
        return max(1, n or 1)
    from numba import config  # lazy: numba's configuration, imported where it runs the kernel

    return max(1, int(config.NUMBA_NUM_THREADS))


def _by_rows(threads: int, nv: int, per_thread: int, call: Callable[[int, int], Any]) -> list[Any]:
    """``call(a, b)`` over contiguous ranges of the ``nv`` variants, in ``threads`` threads; results in order.

    The compiled passes release the GIL (``nogil``), so the ranges run at once.
    Every variant is evaluated on its own, so the results do not depend on the
    split (bit for bit, whatever the number of threads). Plain Python threads,
    started and joined inside the call: no thread outlives it (nothing to break
    in a process forked later, unlike a started numba threading layer), and
    this thread takes the first range itself.
    """
    n = min(threads, nv // max(per_thread, 1))
    if n <= 1:
        return [call(0, nv)]
    edges = [nv * i // n for i in range(n + 1)]
    results: list[Any] = [None] * n
    errors: list[BaseException] = []

    def run(i: int) -> None:
        try:
            results[i] = call(edges[i], edges[i + 1])
        except BaseException as e:  # handed to the calling thread
            errors.append(e)

    others = [
        threading.Thread(target=run, args=(i,), name="evsim-batch-rows", daemon=True)
        for i in range(1, n)
    ]
    for t in others:
        t.start()
    try:
        run(0)
    finally:
        for t in others:
            t.join()
    if errors:
        raise errors[0]
    return results


def _eval_chunk(task: _Task) -> dict[str, NDArray[Any]]:
    """Summaries of one chunk of variants (see the module docstring)."""
    ch = _ChunkLap(task)
    out: dict[str, NDArray[Any]] = {}
    for i_thr, thr in enumerate(ch.thresholds):
        label = threshold_label(thr)
        is_lowest = ch.lowest is not None and i_thr == ch.thresholds.index(ch.lowest)
        dist, tim, lapn = ch.threshold_range(thr, is_lowest)
        out[f"range_{label}_m"] = dist
        out[f"time_{label}_s"] = tim
        out[f"lap_{label}"] = lapn
    # the stop: the lowest threshold (its step split at the crossing, as the engine does)
    nv = ch.nv
    totals = {key: np.full(nv, np.nan) for key in (*_SUM_KEYS, *FLAG_KINDS)}
    stop = {
        "distance_m": np.full(nv, np.nan),
        "duration_s": np.full(nv, np.nan),
        "charge_c": np.full(nv, np.nan),
        "n_steps": np.full(nv, -1, dtype=np.int64),
    }
    reason = np.full(nv, "lowest SOC threshold", dtype=object)
    if ch.lowest is None and not ch.settings.repeat:
        # every threshold at or above the initial SOC (met at the start): a single pass
        # drives to the end of its input, as the engine does (a probe's study of a logged
        # trip from its SOC had no distance, energy or elasticity at all)
        reason[:] = "end of input"
        ch._end_of_input(np.ones(nv, dtype=bool), totals, stop)
    elif ch.lowest is None:
        reason[:] = "no threshold below the initial SOC"
    else:
        reason = ch.stop_at_lowest(ch.lowest, out, totals, stop, reason)
    return ch.summaries(out, totals, stop, reason)


class _ChunkLap:
    """One lap of a chunk's variants, evaluated once, and the run solved lap-free from it.

    Building it is pass 1: the lap's totals, each step's charge, and the
    running sums every :data:`CHECKPOINT_STEPS` steps; the partial lap before
    each stop's step (pass 2, :meth:`partial_sums`) then takes at most
    :data:`CHECKPOINT_STEPS` steps from the checkpoint before it.
    """

    def __init__(self, task: _Task) -> None:
        veh, s = task.vehicle, task.settings
        self.settings = s
        self.nv = nv = task.slope_pct.size
        t = task.time_s - task.time_s[0]
        self.dur = float(task.time_s[-1] - task.time_s[0])
        self.t0, self.t1 = t[:-1], t[1:]
        self.dt = self.t1 - self.t0
        self.v0s, self.v1s = task.speed_mps[:-1], task.speed_mps[1:]
        self.grade = None if task.grade_pct is None else task.grade_pct[:-1]
        self.m = m = self.dt.size
        # the compiled kernel (evsim.sim.kernel: numba is imported where a batch runs, not with
        # evsim) with one row of parameters per variant
        self.compiled = compiled = compiled_kernels()
        self.packed = packed = compiled.Packed(veh, nv)
        self.maps = (packed.speed_grid, packed.torque_grid, packed.table, packed.regen_table)
        self.sl_v, self.pay_v, self.aux_v = (
            _plain(x) for x in (task.slope_pct, task.payload_kg, task.auxiliary_w)
        )
        self.no_grade = np.zeros(0)
        self.block_steps = max(1, min(task.chunk_cells, KERNEL_BLOCK_STEPS))
        self.threads = task.threads
        # pass 1
        zeros = np.zeros((compiled.N_CELL, nv))
        # the cumulative charge of each step (np.cumsum's, summed in the kernel's pass)
        self.cumq, lap_tot, self.checkpoints = self.lap_sums(
            np.zeros(nv, dtype=np.int64), np.full(nv, m, dtype=np.int64), zeros, True
        )
        self.lap = dict(zip(_CELL_KEYS, lap_tot, strict=True))
        self.cumd = np.cumsum(0.5 * (self.v0s + self.v1s) * self.dt)
        self.q_lap = self.cumq[:, -1]
        self.q_max = self.cumq.max(axis=1)
        self.d_lap = float(self.cumd[-1])

        self.cap = _col(veh.battery.capacity_c, nv)
        self.soc0 = _col(veh.battery.initial_soc, nv)
        self.tol = 1e-9 * self.cap
        self.thresholds = sorted(s.soc_thresholds, reverse=True)
        pending = [x for x in self.thresholds if np.any(x < self.soc0)]
        self.lowest = pending[-1] if pending else None
        lowest = self.lowest
        self.q_stop = (self.soc0 - lowest) * self.cap if lowest is not None else np.full(nv, np.inf)
        j_low = self.laps_needed(self.q_stop) if lowest is not None else np.full(nv, -1.0)
        j_cap = int(np.max(j_low, initial=0)) + 2
        self.exact_folds = j_cap <= 20_000
        self.rows = np.arange(nv)

    def lap_sums(
        self, start: NDArray[np.int64], upto: NDArray[np.int64], init: Array, first: bool
    ) -> tuple[Array, Array, Array]:
        """evsim.sim.kernel.lap_sums over this chunk's variants (steps start..upto-1), split over the chunk's threads."""
        grade = self.grade
        v0, v1, dt = _plain(self.v0s), _plain(self.v1s), _plain(self.dt)
        gr = self.no_grade if grade is None else _plain(grade)
        start = np.require(start, dtype=np.int64, requirements=["C", "W"])
        upto = np.require(upto, dtype=np.int64, requirements=["C", "W"])
        # the first pass runs from the start; later passes sum inside a run, where a pack
        # is below full (variants whose first lap met a full pack are re-run by simulate)
        q_start = np.zeros(len(start)) if first else np.full(len(start), np.inf)

        def rows(a: int, b: int) -> tuple[Array, Array, Array]:
            return self.compiled.lap_sums(  # type: ignore[no-any-return]
                self.packed.params[a:b],
                *self.maps,
                self.packed.tables1,
                self.packed.tables2,
                v0,
                v1,
                dt,
                gr,
                grade is not None,
                self.sl_v[a:b],
                self.pay_v[a:b],
                self.aux_v[a:b],
                start[a:b],
                upto[a:b],
                init if b - a == self.nv else np.ascontiguousarray(init[:, a:b]),
                q_start[a:b],
                first,
                CHECKPOINT_STEPS if first else 0,
                self.block_steps,
            )

        parts = _by_rows(self.threads, self.nv, _ROWS_PER_THREAD_LAP, rows)
        if len(parts) == 1:
            return parts[0]  # type: ignore[no-any-return]
        dq, sums, ck = zip(*parts, strict=True)
        return (
            np.concatenate(dq, axis=0),
            np.concatenate(sums, axis=1),
            np.concatenate(ck, axis=1),
        )

    def partial_sums(self, kk: NDArray[np.intp]) -> dict[str, Array]:
        """Sums over the steps before ``kk[r]`` of each variant."""
        c = kk // CHECKPOINT_STEPS
        init = np.ascontiguousarray(self.checkpoints[:, np.arange(self.nv), c])
        _, tot, _ = self.lap_sums(c * CHECKPOINT_STEPS, kk, init, False)
        return dict(zip(_CELL_KEYS, tot, strict=True))

    def laps_needed(self, q_thr: Array) -> Array:
        """Whole laps before the one in which the charge reaches ``q_thr`` (-1: never), estimated.

        ``j = ceil((Q_thr - q_max) / Q_lap)``, 0 where the first lap reaches it.
        """
        tol, q_max, q_lap = self.tol, self.q_max, self.q_lap
        with np.errstate(divide="ignore", invalid="ignore"):
            est = np.ceil((q_thr - tol - q_max) / q_lap)
        est = np.where(q_max >= q_thr - tol, 0.0, est)
        ok = (q_lap > 0) | (q_max >= q_thr - tol)
        if not self.settings.repeat:
            ok &= q_max >= q_thr - tol
        return np.where(ok, np.maximum(est, 0.0), -1.0)

    def fold(self, x: Array, j: Array) -> Array:
        """``x`` added ``j`` times to 0.0, sequentially (as the engine accumulates laps)."""
        ji = np.clip(j, 0, None).astype(np.int64)
        if not self.exact_folds:
            return ji * x
        jm = int(ji.max(initial=0))
        if jm == 0:
            return np.zeros_like(np.asarray(x, dtype=float) * ji)
        xx = np.broadcast_to(np.asarray(x, dtype=float), ji.shape)
        reps = np.cumsum(np.broadcast_to(xx[:, None], (ji.size, jm)), axis=1)
        reps = np.concatenate([np.zeros((ji.size, 1)), reps], axis=1)
        return reps[np.arange(ji.size), ji]

    def first_lap(self, q_thr: Array) -> Array:
        """Whole laps before the crossing of ``q_thr``, checked against the engine's own sequential sums."""
        tol, q_max, q_lap = self.tol, self.q_max, self.q_lap
        j = self.laps_needed(q_thr)
        # the estimate is one off at most where the sequential sums round differently
        for _ in range(2):
            ok = j >= 0
            lo = np.where(ok & (j > 0), j - 1, j)
            earlier = ok & (j > 0) & (self.fold(q_lap, lo) + q_max >= q_thr - tol)
            j = np.where(earlier, lo, j)
            later = ok & (self.fold(q_lap, j) + q_max < q_thr - tol)
            j = np.where(later, j + 1, j)
        return j

    def step_of(
        self, q_prev: Array, q_thr: Array, band: Array | float
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """The first step of the lap at whose end ``q_prev + q_k`` reaches ``q_thr - band`` (0 if none), and whether one does.

        Compiled (:func:`evsim.sim.kernel.first_reaching`): each variant's row
        is scanned up to its crossing, with no ``(variants, steps)`` temporaries.
        """
        target = np.ascontiguousarray(q_thr - band, dtype=np.float64)
        return self.compiled.first_reaching(self.cumq, _plain(q_prev), target)  # type: ignore[no-any-return]

    def kernel_at(
        self, idx: Array, v0: Array, v1: Array, dtt: Array, sub: NDArray[np.intp] | None = None
    ) -> dict[str, Array]:
        """One step per variant (step ``idx[r]`` of variant r), as step_kernel's (nv, 1) columns.

        With ``sub``, only the variants ``sub`` (``idx``, ``v0``, ... then have one
        entry per variant of ``sub``): each variant's step is evaluated on its own,
        so a subset's values are those of the whole.
        """
        compiled = self.compiled
        params, sl, pay, aux = self.packed.params, self.sl_v, self.pay_v, self.aux_v
        if sub is not None:
            params, sl, pay, aux = params[sub], sl[sub], pay[sub], aux[sub]
        slope = sl if self.grade is None else self.grade[idx] + sl
        # steps inside a run, past its start: the pack is below full there (q0 > 0 stands for
        # that; no other state enters, as state-dependent batteries take the per-variant path)
        steps = [_plain(x) for x in (v0, v1, dtt, slope)]
        q0 = np.full(pay.size, np.inf)

        def part(a: int, b: int) -> tuple[Array, NDArray[np.bool_]]:
            return compiled.variant_steps(  # type: ignore[no-any-return]
                params[a:b],
                *self.maps,
                self.packed.tables1,
                self.packed.tables2,
                *(x[a:b] for x in steps),
                pay[a:b],
                aux[a:b],
                q0[a:b],
            )

        parts = _by_rows(self.threads, pay.size, _ROWS_PER_THREAD_STEP, part)
        if len(parts) == 1:
            rows, fl = parts[0]
        else:
            rows = np.concatenate([p[0] for p in parts], axis=1)
            fl = np.concatenate([p[1] for p in parts], axis=1)
        k = {name: row[:, None] for name, row in zip(compiled.FLOAT_COLUMNS, rows, strict=True)}
        k.update((name, row[:, None]) for name, row in zip(compiled.FLAG_COLUMNS, fl, strict=True))
        return k

    def threshold_range(self, thr: float, is_lowest: bool) -> tuple[Array, Array, Array]:
        """Distance [m], time [s] and lap (1-based) at which each variant reaches SOC ``thr``.

        Thresholds at or above the initial SOC are reached at the start; the
        lowest is located by :meth:`stop_at_lowest` (its step is split).
        Inside the step charge is linear in time (constant current).
        """
        nv, soc0, dt, v0s, v1s = self.nv, self.soc0, self.dt, self.v0s, self.v1s
        dist = np.full(nv, np.nan)
        tim = np.full(nv, np.nan)
        lapn = np.full(nv, -1, dtype=np.int64)
        at_start = thr >= soc0
        dist[at_start], tim[at_start], lapn[at_start] = 0.0, 0.0, 0
        if not is_lowest and not at_start.all():
            q_thr = (soc0 - thr) * self.cap
            j = self.first_lap(q_thr)
            ok = (j >= 0) & ~at_start
            qp = self.fold(self.q_lap, j)
            kk, _ = self.step_of(qp, q_thr, self.tol)
            qb = np.where(kk > 0, qp + self.cumq[self.rows, np.maximum(kk - 1, 0)], qp)
            cur = self.kernel_at(kk, v0s[kk], v1s[kk], dt[kk])["battery_current_a"][:, 0]
            dtk = dt[kk]
            with np.errstate(divide="ignore", invalid="ignore"):
                tau = np.where(cur > 0, np.clip((q_thr - qb) / cur, 0.0, dtk), dtk)
            t0k = self.t0[kk] + j * self.dur
            dp = self.fold(np.full(nv, self.d_lap), j)
            db = np.where(kk > 0, dp + self.cumd[np.maximum(kk - 1, 0)], dp)
            acc = (v1s[kk] - v0s[kk]) / dtk
            dd = db + v0s[kk] * tau + 0.5 * acc * tau * tau
            dist = np.where(ok, dd, dist)
            tim = np.where(ok, t0k + tau, tim)
            lapn = np.where(ok, j + 1, lapn)
        return dist, tim, lapn

    def stop_at_lowest(
        self,
        lowest: float,
        out: dict[str, NDArray[Any]],
        totals: dict[str, Array],
        stop: dict[str, Array],
        reason: NDArray[Any],
    ) -> NDArray[Any]:
        """The run's stop at the lowest threshold: fills ``out``, ``totals``, ``stop``; returns the stop reasons.

        Variants that never reach it stop at the end of a single pass, or
        never (a repeating input that draws no net charge per lap).
        """
        s = self.settings
        ok, jj, qp, kk, qb, tau = self._stop_crossing(lowest)
        self._split_stop(threshold_label(lowest), ok, jj, qp, kk, qb, tau, out, totals, stop)
        reason = np.where(
            ok,
            reason,
            "no net charge drawn per lap: the threshold is never reached"
            if s.repeat
            else "end of input",
        )
        if not s.repeat:
            self._end_of_input(~ok, totals, stop)
        return reason

    def _stop_crossing(self, lowest: float) -> tuple[Array, Array, Array, Array, Array, Array]:
        """Where the lowest threshold is crossed: (reached, laps before, charge of those laps, step, charge before the step, time into the step).

        The time into the step is the engine's fixed point ``tau = (Q_thr -
        q_before) / I(tau)`` (the split step at its own mean speed), run to
        convergence (its first iterations are the engine's).
        """
        q_stop = self.q_stop
        j = self.first_lap(q_stop)
        ok = (j >= 0) & (lowest < self.soc0)
        jj = np.where(ok, j, 0)
        qp = self.fold(self.q_lap, jj)
        kk, reached = self.step_of(qp, q_stop, 1e-12)
        if not reached.all():
            kk = np.where(reached, kk, self.step_of(qp, q_stop, self.tol)[0])
        qb = np.where(kk > 0, qp + self.cumq[self.rows, np.maximum(kk - 1, 0)], qp)
        v0k, v1k, dtk = self.v0s[kk], self.v1s[kk], self.dt[kk]
        cur = self.kernel_at(kk, v0k, v1k, dtk)["battery_current_a"][:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(cur > 0, np.clip((q_stop - qb) / cur, 0.0, dtk), dtk)
        # the fixed point, for the variants still iterating only (each converges on its own)
        act = np.flatnonzero(ok)
        for _ in range(_SPLIT_ITERATIONS):
            if act.size == 0:
                break
            k_a, v0_a, v1_a, dt_a, tau_a = kk[act], v0k[act], v1k[act], dtk[act], tau[act]
            vtau = v0_a + (v1_a - v0_a) * tau_a / dt_a
            i_sub = self.kernel_at(k_a, v0_a, vtau, np.maximum(tau_a, 1e-12), act)[
                "battery_current_a"
            ][:, 0]
            go = ~(i_sub <= 0)  # a step that draws no current stops where it is (NaN goes on)
            with np.errstate(divide="ignore", invalid="ignore"):
                new = np.clip((q_stop[act] - qb[act]) / i_sub, 0.0, dt_a)
            conv = np.abs(new - tau_a) < 1e-13 * np.maximum(1.0, dt_a)
            tau[act[go]] = new[go]
            act = act[go & ~conv]
        return ok, jj, qp, kk, qb, tau

    def _split_stop(
        self,
        label: str,
        ok: Array,
        jj: Array,
        qp: Array,
        kk: Array,
        qb: Array,
        tau: Array,
        out: dict[str, NDArray[Any]],
        totals: dict[str, Array],
        stop: dict[str, Array],
    ) -> None:
        """Split the stop's step at the crossing and sum the run up to it: ``jj`` laps, the partial lap, the split step.

        A cut within 1e-9 s of the step's end takes the whole step; one at its
        start (past the first step) takes none of it.
        """
        nv, m, dur, q_stop, lap = self.nv, self.m, self.dur, self.q_stop, self.lap
        v0k, v1k, dtk = self.v0s[kk], self.v1s[kk], self.dt[kk]
        t0k = self.t0[kk] + jj * dur
        t1k = self.t1[kk] + jj * dur
        t_cut = t0k + tau
        at_end = np.abs(t_cut - t1k) <= 1e-9
        at_begin = (np.abs(t_cut - t0k) <= 1e-9) & (kk > 0) & ~at_end
        # the split step: speed linear in time up to the cut
        slope_v = (v1k - v0k) / (t1k - t0k)
        v_cut = np.where(at_end, v1k, slope_v * (t_cut - t0k) + v0k)
        t_end = np.where(at_end, t1k, t_cut)
        dt_sub = np.where(at_end, dtk, t_end - t0k)
        ksub = self.kernel_at(kk, v0k, v_cut, np.where(at_begin, dtk, dt_sub))
        sub = {key: np.asarray(v)[:, 0] for key, v in _step_sums(ksub).items()}
        i2 = ksub["battery_current_a"][:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            tau2 = np.where(i2 > 0, np.clip((q_stop - qb) / i2, 0.0, dt_sub), dt_sub)
            acc = (v_cut - v0k) / dt_sub
        dp = self.fold(np.full(nv, self.d_lap), jj)
        cd_before = np.where(kk > 0, self.cumd[np.maximum(kk - 1, 0)], 0.0)
        db = np.where(kk > 0, dp + cd_before, dp)
        dd = db + v0k * tau2 + 0.5 * acc * tau2 * tau2
        d_sub = 0.5 * (v0k + v_cut) * dt_sub
        # partial lap: the steps before the split one
        partial = self.partial_sums(np.where(ok, kk, 0))
        include_sub = ~at_begin
        for key in (*_SUM_KEYS, *FLAG_KINDS):
            full = self.fold(lap[key], jj) if key in _SUM_KEYS else jj * lap[key]
            part = partial[key] + np.where(include_sub, sub[key], 0.0)
            totals[key] = np.where(ok, full + part, np.nan)
        dist_stop = dp + np.where(include_sub, cd_before + d_sub, cd_before)
        cq_before = np.where(kk > 0, self.cumq[self.rows, np.maximum(kk - 1, 0)], 0.0)
        charge = qp + np.where(include_sub, cq_before + i2 * dt_sub, cq_before)
        stop["distance_m"] = np.where(ok, dist_stop, np.nan)
        stop["duration_s"] = np.where(ok, np.where(at_begin, t0k, t_end), np.nan)
        stop["charge_c"] = np.where(ok, charge, np.nan)
        stop["n_steps"] = np.where(ok, jj * m + kk + np.where(include_sub, 1, 0), -1)
        rng = np.where(at_begin, db, dd)
        out[f"range_{label}_m"] = np.where(ok, rng, out.get(f"range_{label}_m", np.nan))
        out[f"time_{label}_s"] = np.where(ok, np.where(at_begin, t0k, t0k + tau2), np.nan)
        out[f"lap_{label}"] = np.where(ok, jj + 1, -1)

    def _end_of_input(
        self, endp: NDArray[np.bool_], totals: dict[str, Array], stop: dict[str, Array]
    ) -> None:
        """A single pass that does not reach the threshold stops at the end of the input: one lap's totals."""
        lap = self.lap
        for key in (*_SUM_KEYS, *FLAG_KINDS):
            totals[key] = np.where(endp, lap[key], totals[key])
        stop["distance_m"] = np.where(endp, self.d_lap, stop["distance_m"])
        stop["duration_s"] = np.where(endp, self.dur, stop["duration_s"])
        stop["charge_c"] = np.where(endp, self.q_lap, stop["charge_c"])
        stop["n_steps"] = np.where(endp, self.m, stop["n_steps"])

    def summaries(
        self,
        out: dict[str, NDArray[Any]],
        totals: dict[str, Array],
        stop: dict[str, Array],
        reason: NDArray[Any],
    ) -> dict[str, NDArray[Any]]:
        """The chunk's summary columns (the batch's raw form, SI), completing ``out``."""
        nv = self.nv
        for key in _SUM_KEYS:
            out[f"e_{key}_j"] = totals[key]
        for f in FLAG_KINDS:
            out[f"{f}_steps"] = np.where(np.isnan(totals[f]), -1, totals[f]).astype(np.int64)
        out.update(stop)
        out["stop_reason"] = reason.astype(str)
        out["soc0"] = self.soc0
        out["capacity_c"] = self.cap
        out["lap_duration_s"] = np.full(nv, self.dur)
        out["lap_charge_c"] = self.q_lap
        # the lap's steps over the pack's limit, whatever the stop (a lap whose braking returns
        # energy the pack never delivered may even seem to draw no net charge)
        out["lap_over_battery_steps"] = self.lap["over_battery"].astype(np.int64)
        out["cells"] = np.full(nv, self.m, dtype=np.int64)
        return out


# --------------------------------------------------------------------------- fallback


def needs_simulate(settings: RunSettings) -> str | None:
    """Why a run's settings need the engine's own loop (``None``: the batch covers them)."""
    if settings.trace_miss != "ignore":
        return f"trace_miss = {settings.trace_miss!r}"
    if settings.events:
        return "scheduled events"
    if math.isfinite(settings.max_distance_m):
        return "a distance stop"
    if math.isfinite(settings.max_time_s):
        return "a time stop"
    if math.isfinite(settings.max_laps):
        return "a lap stop"
    return None


@dataclass(frozen=True)
class _SimTask:
    vehicles: tuple[Vehicle, ...]
    settings: tuple[RunSettings, ...]
    trace: Trace


def _eval_simulate(task: _SimTask) -> dict[str, NDArray[Any]]:
    rows = [
        summarise(simulate(v, task.trace, replace(s, keep_series=False)))
        for v, s in zip(task.vehicles, task.settings, strict=True)
    ]
    return {k: np.asarray([r[k] for r in rows]) for k in rows[0]}


def summarise(r: RunResult) -> dict[str, Any]:
    """A run's result in the batch's raw form (SI), for the fallback and for comparisons."""
    out: dict[str, Any] = {}
    for t in r.thresholds:
        out[f"range_{t.label}_m"] = np.nan if t.distance_m is None else t.distance_m
        out[f"time_{t.label}_s"] = np.nan if t.time_s is None else t.time_s
        out[f"lap_{t.label}"] = -1 if t.lap is None else t.lap
    for kind in ENERGY_KINDS:
        out[f"e_{kind}_j"] = r.totals_j[kind]
    out["e_terminal_j"] = r.terminal_energy_j
    out["e_recovered_j"] = r.recovered_j
    out["e_traction_j"] = r.traction_j
    for f in FLAG_KINDS:
        out[f"{f}_steps"] = r.flags[f"{f}_steps"]
    out["distance_m"] = r.distance_m
    out["duration_s"] = r.duration_s
    out["charge_c"] = r.charge_c
    out["n_steps"] = r.n_steps
    out["stop_reason"] = r.stop_reason
    out["soc0"] = r.vehicle.battery.initial_soc
    out["capacity_c"] = r.vehicle.battery.capacity_c
    out["lap_duration_s"] = r.duration_s / r.laps if r.laps else math.nan
    out["lap_charge_c"] = math.nan
    out["cells"] = r.n_steps
    return out


# --------------------------------------------------------------------------- running chunks


def max_local_workers() -> int:
    """Most local processes a batch starts: the cores (at least 2). The kernel is CPU-bound,
    so more add nothing but memory, and a ``workers`` of a million must not start a process
    per chunk (a probe asked for 60 on 2 cores and got 63 processes)."""
    return max(os.cpu_count() or 1, 2)


def default_workers() -> int:
    """``EVSIM_WORKERS`` (set by ``evsim --workers``) or all cores."""
    env = os.environ.get("EVSIM_WORKERS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise InputError(
                "not an integer", key="EVSIM_WORKERS", value=env, expected="an integer >= 1"
            ) from None
    return os.cpu_count() or 1


class Progress:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, total: int, label: str, *, enabled: bool | None = None) -> None:
        self.total = max(total, 1)
        self.label = label
        self.done = 0
        self.t0 = time.perf_counter()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = 0.0

    def advance(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and self.done < self.total:
            return
        self._last = now
        frac = self.done / self.total
        el = now - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(
            f"\r  {self.label} [{bar:<30}] {self.done}/{self.total} variants  {el:5.1f} s  eta {eta:5.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _dask_client(scheduler: Any) -> Any:
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError(
            "Dask distributed is not installed",
            key="scheduler",
            value=str(scheduler),
            expected="pip install 'evsim[dask]', or no scheduler (local processes)",
        ) from None
    if not isinstance(scheduler, str):
        return scheduler
    # Dask's own timeout bounds the connection, not the handshake after it: a server that
    # accepts and stays silent kept Client() waiting for good, and one that answers with
    # something else made it allocate exabytes (a probe). The connection is made in a
    # thread and given up after the timeout and a grace; any failure is the address's.
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
        except BaseException as e:  # reported below, in the caller's thread
            box["error"] = e

    thread = threading.Thread(target=connect, name="evsim-dask-connect", daemon=True)
    thread.start()
    thread.join(DASK_CONNECT_TIMEOUT_S + DASK_HANDSHAKE_GRACE_S)
    expected = "the address of a running Dask scheduler, e.g. tcp://host:8786"
    if "client" in box:
        return box["client"]
    if thread.is_alive():
        why = f"no Dask handshake within {DASK_CONNECT_TIMEOUT_S + DASK_HANDSHAKE_GRACE_S:g} s"
    else:
        e = box["error"]
        if isinstance(e, KeyboardInterrupt):
            raise e
        why = (
            str(e)
            if isinstance(e, OSError | TimeoutError)
            else f"its reply is not a Dask scheduler's ({type(e).__name__})"
        )
    raise InputError(
        f"cannot reach the Dask scheduler: {' '.join(why.split())[:300]}",
        key="scheduler",
        value=scheduler,
        expected=expected,
    )


#: How often a local worker checks that its parent is still there [s].
POLL_S = 0.25
#: Longest wait for a pool's workers to end on Ctrl-C or an error [s].
ABANDON_S = 0.5
#: Linux's prctl option that sends a signal to a process when its parent dies.
_PR_SET_PDEATHSIG = 1


def _worker_init(parent_pid: int | None) -> None:
    """Set up a local worker process: it leaves Ctrl-C to its parent and dies with it.

    The terminal sends Ctrl-C to every process of the group: the worker ignores
    it (the parent cancels the batch and ends its workers), and takes back the
    default SIGTERM and SIGHUP (the parent's handlers, inherited by ``fork``,
    would turn them into exceptions a worker survives). On Linux the kernel
    kills the worker when its parent dies (``prctl(PR_SET_PDEATHSIG)``); on
    every platform a thread checks every :data:`POLL_S` that the parent is
    still the same, so no worker outlives the main process, even killed with
    SIGKILL. ``parent_pid`` (None: the start method puts a server in between)
    catches a parent that died before the worker started.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    ppid = os.getppid()
    if parent_pid is not None and ppid != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(POLL_S)
            if os.getppid() != ppid:
                os._exit(1)

    threading.Thread(target=watch, name="evsim-parent-watch", daemon=True).start()


def _local_pool(workers: int) -> Any:
    """A :class:`multiprocessing.pool.Pool` of local workers (see :func:`_worker_init`).

    A ``Pool`` rather than a ``ProcessPoolExecutor``: its ``terminate`` ends the
    workers and its own threads (daemons) at once, where an executor whose
    workers are killed can leave its feeder thread blocked on a full pipe and
    the interpreter waiting for it at exit (Python 3.11).
    """
    ctx = multiprocessing.get_context()
    direct = ctx.get_start_method() in ("fork", "spawn")
    return ctx.Pool(
        processes=workers,
        initializer=_worker_init,
        initargs=(os.getpid() if direct else None,),
    )


def _indexed(job: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    """Run one task in a worker, returning its index with its result."""
    fn, i, task = job
    return i, fn(task)


def _abandon(pool: Any) -> None:
    """Stop a pool now, queued chunks dropped and workers ended (on Ctrl-C or an error).

    ``terminate`` runs in a daemon thread given :data:`ABANDON_S`: in the rare
    case it hangs (a worker ended halfway through sending a result), the
    interrupt still goes through, and the daemon threads do not hold the exit.
    """
    t = threading.Thread(target=pool.terminate, name="evsim-pool-terminate", daemon=True)
    t.start()
    t.join(ABANDON_S)


def _run_tasks(
    fn: Callable[[Any], dict[str, NDArray[Any]]],
    tasks: list[Any],
    sizes: list[int],
    *,
    workers: int,
    scheduler: Any,
    progress: Progress | None,
) -> list[dict[str, NDArray[Any]]]:
    """Evaluate tasks in order: here, in local processes or on Dask.

    A Ctrl-C (or any error) while chunks are out cancels the rest at once:
    the local pool's queued chunks are dropped and its workers ended
    (:func:`_abandon`), a Dask cluster's futures cancelled. The main process
    waits on a lock, which a signal interrupts at once, so the interrupt acts
    within a second.
    """
    results: list[dict[str, NDArray[Any]] | None] = [None] * len(tasks)

    def done(i: int, r: dict[str, NDArray[Any]]) -> None:
        results[i] = r
        if progress is not None:
            progress.advance(sizes[i])

    if scheduler is not None:
        from dask.distributed import as_completed

        client = _dask_client(scheduler)
        own = isinstance(scheduler, str)
        futs: list[Any] = []
        try:
            futs = client.map(fn, tasks, pure=False)
            index = {f.key: i for i, f in enumerate(futs)}
            for f in as_completed(futs):
                done(index[f.key], f.result())
        except BaseException:
            with contextlib.suppress(Exception):
                client.cancel(futs)
            raise
        finally:
            if own:
                client.close()
    elif workers > 1 and len(tasks) > 1:
        pool = _local_pool(min(workers, len(tasks)))
        try:
            jobs = ((fn, i, t) for i, t in enumerate(tasks))
            # the wait for the next result is on a lock, which a signal interrupts at once
            for i, r in pool.imap_unordered(_indexed, jobs, chunksize=1):
                done(i, r)
        except BaseException:
            _abandon(pool)
            raise
        pool.close()
        pool.join()
    else:
        for i, t in enumerate(tasks):
            done(i, fn(t))
    return [r for r in results if r is not None]


# --------------------------------------------------------------------------- the public entry


def run_batch(
    variants: Sequence[Vehicle] | pl.DataFrame | Mapping[str, Any],
    trace: Trace,
    settings: RunSettings,
    *,
    vehicle: Vehicle | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    chunk_cells: int = CHUNK_CELLS,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
    label: str = "batch",
    stats: dict[str, Any] | None = None,
    bounds: Mapping[str, Any] | None = None,
) -> pl.DataFrame:
    """Evaluate many variants of a vehicle on one input; one summary row per variant.

    Parameters
    ----------
    variants : sequence of Vehicle, or a parameter table
        Either vehicles that differ only in numeric parameters (same motor
        description), or a table (polars DataFrame or ``{path: values}``)
        whose columns are parameter paths (``drivetrain.gear_ratio``,
        ``motor.loss_model.copper_w_per_nm2``, ...) and the loads
        ``road.slope_pct``, ``loads.payload_kg``, ``loads.auxiliary_w``;
        a column ``variant`` is carried through. Values are checked to be
        finite and, with ``bounds``, within them.
    trace : Trace
        The input (one lap), as for :func:`evsim.sim.engine.simulate`.
    settings : RunSettings
        Stop thresholds, repeat, loads (the defaults of the load columns).
        The engine draws ``settings.params.auxiliary_w``; a column
        ``auxiliary.power_w`` also sets it unless ``loads.auxiliary_w`` is given.
    vehicle : Vehicle
        The base vehicle of a parameter table.
    workers : int
        Local processes (default ``EVSIM_WORKERS`` or all cores, for batches of
        at least :data:`SMALL_BATCH_CELLS` cells; 1: this process). Workers
        run numpy only (no polars, no threads), so the platform's default
        start method (fork on Linux) is safe and costs no re-import.
    scheduler : str or dask.distributed.Client
        Run the chunks on a Dask cluster instead (``"tcp://host:8786"``).
    chunk_cells : int
        Kernel cells (variants x steps) per chunk: bounds the memory of each worker.
    progress : bool
        Draw a progress bar on stderr (default: when stderr is a terminal and
        the batch is large).
    log : callable
        Receives one-line notes (fallbacks, groups).
    stats : dict
        If given, receives ``cells`` (kernel cells evaluated), ``steps``
        (engine steps the runs stand for), ``seconds``, ``engine``.
    bounds : mapping
        Spec nodes by parameter path (``minimum``, ``maximum``, ``describe()``), the
        bounds every value is checked against; studies pass the scenario format's
        (:func:`evsim.inputs.parameters.all_parameter_paths`). Without them values
        are only checked to be finite.

    Returns
    -------
    polars.DataFrame
        One row per variant, in input order: ``variant``, the parameter
        columns, ``range_<label>_km`` / ``time_<label>_s`` / ``lap_<label>``
        per SOC threshold (``"80"`` is SOC 0.2), and at the stop:
        ``distance_km``, ``duration_s``, ``laps``, ``steps``,
        ``charge_drawn_c``, ``final_soc``, ``energy_wh_per_km`` (terminals),
        ``energy_cell_wh_per_km``, ``energy_terminal_wh``, ``energy_cell_wh``,
        ``recovered_wh``, ``traction_wh``, ``energy_<kind>_wh`` for each kind
        of the balance (:data:`evsim.sim.engine.ENERGY_KINDS`),
        ``<flag>_steps``, ``stop_reason`` and ``engine`` (``batch`` or
        ``simulate``). Unreached thresholds are null.
    """
    say = log or (lambda s: None)
    t_start = time.perf_counter()
    vs = variant_set(variants, vehicle, bounds)
    n = vs.n
    m = max(trace.time_s.size - 1, 1)
    nw, scheduler = _workers_and_scheduler(n * m, workers, scheduler)
    sl, pay, aux = _loads(vs, settings)
    why = needs_simulate(settings) or _state_dependent(vs.base, trace)
    prog = Progress(n, label, enabled=progress if progress is not None else None)
    if progress is None and n * m < 5_000_000:
        prog.enabled = False
    fn: Callable[[Any], dict[str, NDArray[Any]]]
    threads = 1
    if why is not None:
        say(
            f"  {label}: {why} is beyond the batch: {n} variant(s) run one by one with evsim.sim.engine.simulate"
        )
        tasks, sizes, order = _simulate_tasks(vs, trace, settings, nw)
        fn, engine = _eval_simulate, "simulate"
    else:
        groups = _groups(vs)
        if len(groups) > 1:
            say(
                f"  {label}: {len(groups)} groups of variants (the kernel takes "
                f"{', '.join(p for p in scalar_only_parameters() if p in vs.columns)} only as scalars)"
            )
        tasks, sizes, order = _chunk_tasks(vs, groups, trace, settings, (sl, pay, aux), chunk_cells)
        fn, engine = _eval_chunk, "batch"
    # the tasks run here, one after the other, without a pool or a cluster (_run_tasks' rule)
    here = scheduler is None and (nw <= 1 or len(tasks) <= 1)
    if engine == "batch" and here:
        # chunks run here: their compiled passes use numba's threads
        threads = kernel_threads()
        if threads > 1:
            tasks = [replace(t, threads=threads) for t in tasks]
    parts = _run_tasks(fn, tasks, sizes, workers=nw, scheduler=scheduler, progress=prog)
    prog.close()
    raw = _in_input_order(parts, order)
    if engine == "batch":
        _full_pack_at_start(vs, trace, settings, raw, say, label)
        _battery_limited(vs, trace, settings, raw, say, label)
    df = _frame(vs, raw, settings, engine)
    if stats is not None:
        el = time.perf_counter() - t_start
        stats.update(
            cells=int(np.sum(raw["cells"])) if raw else 0,
            steps=int(np.sum(np.maximum(raw["n_steps"], 0))) if raw else 0,
            seconds=el,
            engine=engine,
            variants=n,
            tasks=len(tasks),
            workers=1 if here else nw,
            scheduler=None if scheduler is None else str(scheduler),
            threads=threads,
        )
    return df


def _full_pack_at_start(
    vs: VariantSet,
    trace: Trace,
    settings: RunSettings,
    raw: dict[str, NDArray[Any]],
    say: Callable[[str], None],
    label: str,
) -> None:
    """Re-run with :func:`evsim.sim.engine.simulate` the variants whose first lap met a full pack.

    The batch evaluates one lap, from the run's start, and stands it for every
    lap. A pack that starts at its upper SOC limit refuses the first lap's
    early recuperation (flagged ``full_pack``) but not later laps', so only for
    such variants does a lap differ from the next: they are run step by step,
    and their rows replaced in ``raw``.
    """
    steps = raw.get("full_pack_steps")
    if steps is None:
        return
    idx = np.flatnonzero(np.asarray(steps) > 0)
    if idx.size == 0:
        return
    say(
        f"  {label}: {idx.size} variant(s) start with a full pack that refuses recuperation "
        "on the first lap only: run one by one with evsim.sim.engine.simulate"
    )
    _rerun(vs, trace, settings, raw, idx)


def _battery_limited(
    vs: VariantSet,
    trace: Trace,
    settings: RunSettings,
    raw: dict[str, NDArray[Any]],
    say: Callable[[str], None],
    label: str,
) -> None:
    """Re-run with :func:`evsim.sim.engine.simulate` the variants that met the pack's power limit.

    Energy the pack could not deliver is paid back by later recuperation
    before it charges the pack (:func:`evsim.sim.kernel.kernel`): a state the
    lap sums do not keep, so those variants (rare: their results are flagged
    as not those of the drive) are run step by step.
    """
    steps = raw.get("lap_over_battery_steps", raw.get("over_battery_steps"))
    if steps is None:
        return
    done = np.asarray(raw.get("full_pack_steps", np.zeros_like(steps))) > 0  # re-run already
    idx = np.flatnonzero((np.asarray(steps) > 0) & ~done)
    if idx.size == 0:
        return
    say(
        f"  {label}: {idx.size} variant(s) meet the battery's power limit: "
        "run one by one with evsim.sim.engine.simulate"
    )
    _rerun(vs, trace, settings, raw, idx)


def _rerun(
    vs: VariantSet,
    trace: Trace,
    settings: RunSettings,
    raw: dict[str, NDArray[Any]],
    idx: NDArray[np.intp],
) -> None:
    """Replace the rows ``idx`` of ``raw`` by :func:`evsim.sim.engine.simulate`'s results."""
    task = _SimTask(
        tuple(vs.vehicle(int(i)) for i in idx),
        tuple(vs.settings(int(i), settings) for i in idx),
        trace,
    )
    fixed = _eval_simulate(task)
    for key, col in fixed.items():
        if key in raw:
            dst = raw[key]
            if dst.dtype != col.dtype and dst.dtype.kind != "O":
                raw[key] = dst = dst.astype(np.result_type(dst, col))
            dst[idx] = col


def _state_dependent(veh: Vehicle, trace: Trace) -> str | None:
    """Why a vehicle or input makes every lap differ (the batch's lap solution then does not hold).

    A pack whose voltage, resistance or charge limit depends on its SOC or
    temperature, an upper SOC limit, an HVAC model, or per-sample inputs
    (measured loads, temperatures) change a lap's charge with the state: such
    variants are run one by one by :func:`evsim.sim.engine.simulate`, step by step.
    """
    ba = veh.battery
    if ba.ocv_table is not None or ba.resistance_table is not None:
        return "a battery whose voltage or resistance depends on its state"
    if ba.charge_limit is not None or ba.soc_max < 1.0:
        return "a battery charge limit"
    if veh.hvac_model is not None:
        return "an HVAC model"
    if trace.channels is not None:
        return "measured per-sample loads or temperatures"
    return None


def _workers_and_scheduler(cells: int, workers: int | None, scheduler: Any) -> tuple[int, Any]:
    """Local processes to run on, and the Dask scheduler (``EVSIM_DASK_SCHEDULER`` by default).

    Small batches (under :data:`SMALL_BATCH_CELLS` kernel cells) run in this
    process unless ``workers`` says otherwise: starting processes costs more
    than it saves.
    """
    if workers is None:
        nw = default_workers() if cells >= SMALL_BATCH_CELLS else 1
    else:
        nw = max(1, int(workers))
    nw = min(nw, max_local_workers())
    if scheduler is None:
        env = os.environ.get("EVSIM_DASK_SCHEDULER", "").strip()
        scheduler = env or None
    return nw, scheduler


_Tasks = tuple[list[Any], list[int], list[NDArray[np.intp]]]


def _simulate_tasks(vs: VariantSet, trace: Trace, settings: RunSettings, nw: int) -> _Tasks:
    """The fallback's tasks (variants run by :func:`evsim.sim.engine.simulate`): tasks, their sizes, their variants.

    At most 64 variants a task, about four tasks per worker.
    """
    n = vs.n
    tasks: list[Any] = []
    sizes: list[int] = []
    order: list[NDArray[np.intp]] = []
    per = max(1, min(64, math.ceil(n / max(nw * 4, 1))))
    for a in range(0, n, per):
        idx = np.arange(a, min(a + per, n))
        tasks.append(
            _SimTask(
                tuple(vs.vehicle(int(i)) for i in idx),
                tuple(vs.settings(int(i), settings) for i in idx),
                trace,
            )
        )
        sizes.append(idx.size)
        order.append(idx)
    return tasks, sizes, order


def _chunk_tasks(
    vs: VariantSet,
    groups: list[NDArray[np.intp]],
    trace: Trace,
    settings: RunSettings,
    loads: tuple[Array, Array, Array],
    chunk_cells: int,
) -> _Tasks:
    """The batch's chunks, group by group: tasks, their sizes, their variants.

    A chunk holds at most ``chunk_cells // steps`` variants (at least one):
    its boundaries depend on ``chunk_cells`` only, never on the workers.
    """
    sl, pay, aux = loads
    m = max(trace.time_s.size - 1, 1)
    tasks: list[Any] = []
    sizes: list[int] = []
    order: list[NDArray[np.intp]] = []
    nv_chunk = max(1, chunk_cells // m)
    for idx_g in groups:
        for a in range(0, idx_g.size, nv_chunk):
            idx = idx_g[a : a + nv_chunk]
            tasks.append(
                _Task(
                    _stack(vs, idx),
                    np.asarray(trace.time_s, dtype=float),
                    np.asarray(trace.speed_mps, dtype=float),
                    None if trace.grade_pct is None else np.asarray(trace.grade_pct, float),
                    settings,
                    sl[idx],
                    pay[idx],
                    aux[idx],
                    chunk_cells,
                )
            )
            sizes.append(idx.size)
            order.append(idx)
    return tasks, sizes, order


def _in_input_order(
    parts: list[dict[str, NDArray[Any]]], order: list[NDArray[np.intp]]
) -> dict[str, NDArray[Any]]:
    """The tasks' columns joined and put back in the variants' input order."""
    raw: dict[str, NDArray[Any]] = {}
    if parts:
        keys = list(parts[0])
        perm = np.concatenate(order)
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        for key in keys:
            raw[key] = np.concatenate([p[key] for p in parts])[inv]
    return raw


def _groups(vs: VariantSet) -> list[NDArray[np.intp]]:
    """Indices of variants that one stacked vehicle can carry."""
    keys = [p for p in scalar_only_parameters() if p in vs.columns]
    if not keys:
        return [np.arange(vs.n)]
    table = np.stack([np.asarray(vs.columns[p], dtype=float) for p in keys], axis=1)
    _, inverse = np.unique(table, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return [np.flatnonzero(inverse == g) for g in range(int(inverse.max()) + 1)]


def _stack(vs: VariantSet, idx: NDArray[np.intp]) -> Vehicle:
    """The base vehicle with the variants' parameters as ``(len(idx), 1)`` columns."""
    scal = set(scalar_only_parameters())
    vals: dict[str, Any] = {}
    for p, col in vs.columns.items():
        if p in LOAD_PATHS or p in _REPORT_ONLY:
            continue
        c = col[idx]
        if p in scal:
            vals[p] = _scalar(c[0])  # one value per group
        else:
            vals[p] = np.asarray(c, dtype=float).reshape(-1, 1)
    return with_values(vs.base, vals) if vals else vs.base


def _frame(
    vs: VariantSet, raw: dict[str, NDArray[Any]], settings: RunSettings, engine: str
) -> pl.DataFrame:
    n = vs.n
    cols: dict[str, Any] = {"variant": np.arange(n, dtype=np.int64)}
    for p, c in vs.columns.items():
        cols[p] = c
    if not raw:
        return pl.DataFrame(cols)

    def nul(x: NDArray[Any]) -> pl.Series:
        return pl.Series(values=np.asarray(x, dtype=float), nan_to_null=True)

    for thr in sorted(settings.soc_thresholds, reverse=True):
        lab = threshold_label(thr)
        cols[f"range_{lab}_km"] = nul(raw[f"range_{lab}_m"] / 1000.0)
        cols[f"time_{lab}_s"] = nul(raw[f"time_{lab}_s"])
        lp = raw[f"lap_{lab}"].astype(np.int64)
        cols[f"lap_{lab}"] = pl.Series(lp).scatter(np.flatnonzero(lp < 0), None)
    km = raw["distance_m"] / 1000.0
    e_cell: Array = np.sum([raw[f"e_{k}_j"] for k in ENERGY_KINDS], axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols["distance_km"] = nul(km)
        cols["duration_s"] = nul(raw["duration_s"])
        cols["laps"] = nul(raw["duration_s"] / raw["lap_duration_s"])
        cols["steps"] = raw["n_steps"].astype(np.int64)
        cols["charge_drawn_c"] = nul(raw["charge_c"])
        cols["final_soc"] = nul(raw["soc0"] - raw["charge_c"] / raw["capacity_c"])
        cols["energy_wh_per_km"] = nul(np.where(km > 0, raw["e_terminal_j"] / 3600.0 / km, np.nan))
        cols["energy_cell_wh_per_km"] = nul(np.where(km > 0, e_cell / 3600.0 / km, np.nan))
    cols["energy_terminal_wh"] = nul(raw["e_terminal_j"] / 3600.0)
    cols["energy_cell_wh"] = nul(e_cell / 3600.0)
    cols["recovered_wh"] = nul(raw["e_recovered_j"] / 3600.0)
    cols["traction_wh"] = nul(raw["e_traction_j"] / 3600.0)
    for k in ENERGY_KINDS:
        cols[f"energy_{k}_wh"] = nul(raw[f"e_{k}_j"] / 3600.0)
    for f in FLAG_KINDS:
        cols[f"{f}_steps"] = raw[f"{f}_steps"].astype(np.int64)
    cols["stop_reason"] = np.asarray(raw["stop_reason"], dtype=str)
    cols["engine"] = np.full(n, engine)
    return pl.DataFrame(cols)


def rows_equal(a: pl.DataFrame, b: pl.DataFrame) -> bool:
    """Whether two batch results are identical (bit for bit, nulls in the same places)."""
    return a.columns == b.columns and a.equals(b, null_equal=True)


def vehicles_from_table(base: Vehicle, table: pl.DataFrame) -> Iterable[Vehicle]:
    """The variants of a parameter table as ordinary vehicles (for per-variant runs)."""
    vs = variant_set(table, base)
    for i in range(vs.n):
        yield vs.vehicle(i)
