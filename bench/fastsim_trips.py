#!/usr/bin/env python3
"""FASTSim 3.1 on the measured BMW i3 trips: per-trip pack energy against the measurement.

Benchmark only (issue 13, item 6); evsim never imports this.  Run it with the interpreter of
the FASTSim venv (fastsim 3.1.0 pins polars < 2, see bench/FASTSIM.md)::

    RUST_BACKTRACE=0 bench/.venv-fastsim/bin/python bench/fastsim_trips.py
    bench/.venv-fastsim/bin/python bench/fastsim_trips.py --trips DIR --json rows.json

For every ``<trip>.csv`` in ``--trips`` (default ``cycles/measured/tum_i3`` if it exists, else
``../shared/data/tum_i3/trips``; a dataset folder holding ``trips/`` is also accepted; the trip
table ``trips.csv`` is looked for in that folder, next to it, or in the shared data folder) it
builds a FASTSim cycle from ``time_s``, ``speed_kmh`` and a grade taken from ``elevation_m``,
runs FASTSim's BEV with the i3's published parameters (``I3`` below, one source per value)
and compares FASTSim's energy out of the pack terminals with ``energy_wh_measured``
(discharge positive).

Grade from GPS elevation (noisy, with 1 m steps and level jumps), over distance, not time.
``--grade evsim`` (default) gives FASTSim the very grade evsim simulates the trip with:
``evsim.inputs.trips.grade_from_gps_elevation`` (step removal, median 100 m, mean 200 m on a
5 m grid; its docstring has the details), loaded from its file alone because this venv has
FASTSim's dependencies, not evsim's; that module needs only numpy.  ``--grade own`` is this
script's simpler filter, for when that module is not at hand:

1. distance s_i = cumulative trapezoid of the speed [m];
2. a GPS level step, an increment |dz| > 2 m + 0.3 ds between consecutive samples (steeper
   than any road), is removed by shifting every later sample;
3. the elevation samples that share a distance (standstill) are averaged, and the profile is
   interpolated linearly onto a 10 m grid in s;
4. a running median over 11 grid points (100 m) removes spikes shorter than ~50 m;
5. a centred moving average over 15 grid points (150 m) smooths what is left (both filters
   pad the ends with the end value);
6. the slope dz/ds of the smoothed profile (central differences), at each step's mid
   distance, is the grade.

Either way the grade is dz/ds, given to FASTSim as is; FASTSim, like evsim, takes the angle
as atan(grade), so both see the same road.  evsim holds a sample's grade over the interval
that starts at it, FASTSim uses ``grade[i]`` for the step that ends at sample i, so the
evsim grade is shifted by one sample.

Auxiliary load: FASTSim 3.1.0 has only a constant ``pwr_aux_base_watts`` (its other auxiliary
loads come from its own cabin/HVAC thermal models, which are not given measured power), so
the aux is constant per trip: 500 W base (the README's standstill figure, median 0.51 kW)
plus the time mean of ``heating_power_w + aircon_power_w`` over the trip's steps.  FASTSim
integrates power by the rectangle rule, so the aux energy it books equals the step-weighted
sum of the measured columns exactly; only the timing differs (it would matter only where a
power limit binds).
"""

from __future__ import annotations

import os
import sys

# FASTSim 3.1.0 runs ~15x slower with RUST_BACKTRACE set (bench/FASTSIM.md, quirk 4); Rust
# reads it once, so it is forced before fastsim is imported.
for _k in ("RUST_BACKTRACE", "RUST_LIB_BACKTRACE"):
    os.environ[_k] = "0"

import argparse  # noqa: E402
import csv  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import fastsim  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FASTSIM_VERSION_TESTED = "3.1.0"

# --- the i3 (60 Ah) as published: /work/shared/data/tum_i3/README.md, "The car" --------------
# README = that file's table of published data; TUM = TUM FTM's quasi-static i3 model
# (TUMFTM/Modular-Quasi-Static-Longitudinal-Simulation-for-BEV,
# initialize_inputparameters_i3.m), as quoted in the README.
I3 = {
    # TUM's consumption mass (car + driver + measurement equipment; the README's kerb mass
    # is 1195 kg DIN / 1270 kg EU with a 75 kg driver, and the test car carried equipment)
    "mass_kg": 1443.3,
    "drag_coefficient": 0.29,  # README (c_w) and TUM
    "frontal_area_m2": 2.38,  # README ("about 2.38 m^2")
    "rolling_coefficient": 0.0065,  # TUM (constant; the README publishes none)
    "tyre_radius_m": 0.35,  # README (155/70 R19 static radius) and TUM (350 mm)
    "motor_power_max_w": 125e3,  # README (peak)
    "motor_torque_max_nm": 250.0,  # README; FASTSim's machine has no torque limit (unused)
    "motor_speed_max_rpm": 11400.0,  # README; FASTSim has no speed limit (unused)
    "gear_ratio": 9.665,  # README (TUM: 9.66); FASTSim's BEV has no gear ratio (unused)
    "gearbox_efficiency": 0.97,  # TUM
    "battery_usable_kwh": 18.8,  # README ("about 18.8 kWh usable")
    "wheelbase_m": 2.570,  # README
    "aux_base_w": 500.0,  # README: standstill pack power beyond heater + A/C, median 0.51 kW
    # evsim's defaults (evsim/constants.py); FASTSim hard-wires 1.1728477 and 9.8, so drag
    # and rolling coefficients are rescaled to give evsim's forces (bench/FASTSIM.md quirks)
    "air_density_kgpm3": 1.2,
    "gravity_mps2": 9.81,
}
# --- FASTSim settings that are not published i3 data ------------------------------------------
FASTSIM_DRAG_AIR_DENSITY = 1.1728477  # measured by fastsim_peer.py --check-quirks
FASTSIM_G = 9.8  # idem
# Per-wheel inertia: FASTSim's own value in its bundled BEVs (2022 Renault Zoe, 2016 Leaf);
# with 4 wheels it acts as a rotating-mass factor 1 + 4 I / (m r^2) = 1.018 here.
WHEEL_INERTIA_KGM2 = 0.815
# Traction (tyre friction) limit that never binds: evsim has none, and the measured trace
# was driven by the real car (bench/FASTSIM.md, "Other things found along the way").
TRACTION = {"drive_type": "AWD", "drive_axle_weight_frac": 1.0, "wheel_fric_coef": 2.0}
CG_HEIGHT_M = 0.5  # only used by the traction limit's weight transfer
# Motor + inverter efficiency over output-power fraction: FASTSim's own BEV curve, read from
# its bundled 2022 Renault Zoe, mirrored to negative power so regen looks up its own
# efficiency (with a grid starting at 0, FASTSim would give all regen the zero-load 0.84;
# quirk 3).
EM_CURVE_RESOURCE = "2022_Renault_Zoe_ZE50_R135.yaml"
# The pack's own efficiency only moves energy between its terminals and its chemistry; the
# terminal energy reported here does not depend on it.
RES_EFFICIENCY = 1.0
RES_POWER_MAX_W = 1e6  # not published; large, so that only the motor limits power

# --grade own (module docstring)
GRID_M = 10.0
STEP_M = 2.0  # a level step is |dz| > STEP_M + STEP_GRADE * ds
STEP_GRADE = 0.3
MEDIAN_POINTS = 11  # 100 m
MEAN_POINTS = 15  # 150 m


# --- input ---------------------------------------------------------------------------------------
def read_trip(path: Path) -> dict[str, np.ndarray]:
    """The trip CSV as float columns; empty cells become NaN."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        names = reader.fieldnames or []
    need = ("time_s", "speed_kmh", "elevation_m", "heating_power_w", "aircon_power_w")
    missing = [n for n in need if n not in names]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; need {', '.join(need)}")
    out = {n: np.full(len(rows), np.nan) for n in need}
    for i, r in enumerate(rows):
        for n in need:
            cell = (r[n] or "").strip()
            if not cell:
                continue
            try:
                out[n][i] = float(cell)
            except ValueError:
                raise ValueError(
                    f"{path}: row {i + 2}, column {n}: {cell!r} is not a number (or empty)"
                ) from None
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} data row(s); a trip needs at least 2")
    t = out["time_s"]
    bad = np.flatnonzero(np.isnan(t[1:]) | np.isnan(t[:-1]) | (np.diff(t) <= 0))
    if np.isnan(t[0]) or bad.size:
        i = 0 if np.isnan(t[0]) else int(bad[0]) + 1
        raise ValueError(
            f"{path}: row {i + 2}, column time_s: {t[i]!r}; time_s must be present in every "
            "row and strictly increasing"
        )
    return out


def fill_gaps(t: np.ndarray, x: np.ndarray, default: float = 0.0) -> np.ndarray:
    """Missing samples filled by linear interpolation in time (``default`` if none is valid)."""
    ok = ~np.isnan(x)
    if not ok.any():
        return np.full_like(t, default)
    return np.interp(t, t[ok], x[ok])


def read_trip_table(trips_dir: Path) -> tuple[Path, dict[str, dict[str, str]]]:
    """The first trips.csv found (in, next to, or the shared copy) and its rows by trip."""
    for cand in (
        trips_dir / "trips.csv",
        trips_dir.parent / "trips.csv",
        ROOT.parent / "shared" / "data" / "tum_i3" / "trips.csv",
    ):
        if cand.is_file():
            with cand.open(newline="") as fh:
                reader = csv.DictReader(fh)
                need = {"trip", "season", "energy_wh_measured"}
                if not need <= set(reader.fieldnames or []):
                    raise ValueError(f"{cand}: needs columns {', '.join(sorted(need))}")
                return cand, {r["trip"]: r for r in reader}
    raise FileNotFoundError(f"no trips.csv in or next to {trips_dir}")


def table_float(row: dict[str, str], key: str) -> float | None:
    """A number from a trips.csv row (None if empty); a bad value names trip, column, value."""
    cell = (row.get(key) or "").strip()
    if not cell:
        return None
    try:
        return float(cell)
    except ValueError:
        raise ValueError(
            f"trips.csv: trip {row.get('trip')!r}, column {key}: {cell!r} is not a number"
        ) from None


def extra_load_kg(note: str) -> float:
    """Extra load named in a trips.csv note ("+70 kg", "+ 160 kg"), else 0.

    The same reading as evsim's ``evsim.inputs.trip_notes.EXTRA_LOAD``, written here
    because this venv cannot import evsim (every development trip names one load at most).
    """
    m = re.search(r"\+\s*(\d+(?:\.\d+)?)\s*kg", note or "")
    return float(m.group(1)) if m else 0.0


# --- grade -----------------------------------------------------------------------------------------
def _running(x: np.ndarray, n: int, fn) -> np.ndarray:
    pad = n // 2
    xp = np.pad(x, pad, mode="edge")
    return fn(np.lib.stride_tricks.sliding_window_view(xp, n), axis=1)


def grade_own(t: np.ndarray, v_mps: np.ndarray, z_m: np.ndarray) -> dict:
    """``--grade own``: grade dz/ds per interval i -> i+1 (module docstring, steps 1-6).

    ``z_m`` must have no gaps.  Returns the grade per sample (the interval that starts at the
    sample; the last copies the one before), the smoothed elevation and the removed steps.
    """
    dt = np.diff(t)
    ds = 0.5 * (v_mps[1:] + v_mps[:-1]) * dt
    s = np.concatenate(([0.0], np.cumsum(ds)))
    dz = np.diff(z_m)
    is_step = np.abs(dz) > STEP_M + STEP_GRADE * ds
    z = z_m - np.concatenate(([0.0], np.cumsum(np.where(is_step, dz, 0.0))))
    s_u, inv = np.unique(s, return_inverse=True)
    z_u = np.bincount(inv, weights=z) / np.bincount(inv)
    grid = np.arange(0.0, s_u[-1] + GRID_M, GRID_M)
    z_grid = np.interp(grid, s_u, z_u)
    z_smooth = _running(_running(z_grid, MEDIAN_POINTS, np.median), MEAN_POINTS, np.mean)
    slope_grid = np.gradient(z_smooth, GRID_M) if len(grid) > 1 else np.zeros_like(grid)
    slope = np.interp(0.5 * (s[1:] + s[:-1]), grid, slope_grid)
    return {
        "grade": np.append(slope, slope[-1]),
        "elevation_m": np.interp(s, grid, z_smooth),
        "steps": [int(i) for i in np.flatnonzero(is_step)],
    }


def load_evsim_grade():
    """evsim's ``grade_from_gps_elevation``, from ``evsim/inputs/trips.py`` alone.

    The FASTSim venv cannot import the evsim package (other dependencies), but that module
    needs only numpy; it is executed on its own under a private name.
    """
    path = ROOT / "evsim" / "inputs" / "trips.py"
    name = "_evsim_trips_for_fastsim_bench"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ValueError(f"{path}: not found; use --grade own")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
        fn = mod.grade_from_gps_elevation
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"{path}: cannot be loaded on its own ({exc}); use --grade own") from None

    def grade(t: np.ndarray, v_mps: np.ndarray, z_m: np.ndarray) -> dict:
        g = fn(t, v_mps, z_m)
        return {
            "grade": np.asarray(g.grade_pct) / 100.0,
            "elevation_m": np.asarray(g.elevation_m),
            "steps": list(g.steps),
        }

    return grade


def fastsim_grade(grade_start: np.ndarray) -> np.ndarray:
    """Grade per sample for the interval that starts there -> FASTSim's, for the one that ends."""
    return np.concatenate(([grade_start[0]], grade_start[:-1]))


# --- FASTSim vehicle and cycle -----------------------------------------------------------------
def em_curve() -> tuple[list[float], list[float]]:
    """FASTSim's bundled BEV efficiency curve over output-power fraction, mirrored to < 0."""
    veh = fastsim.Vehicle.from_resource(EM_CURVE_RESOURCE)
    data = veh.to_dict()["pt_type"]["BEV"]["em"]["eff_interp_achieved"]["data"]
    # to_dict() gives ndarray fields as {"v": 1, "dim": [...], "data": [...]}
    grid = [float(x) for x in data["grid"][0]["data"]]
    values = [float(x) for x in data["values"]["data"]]
    if grid[0] != 0.0:
        raise ValueError(f"{EM_CURVE_RESOURCE}: expected a curve starting at 0, got {grid[0]}")
    neg_grid = [-g for g in reversed(grid[1:])]
    neg_values = list(reversed(values[1:]))
    return neg_grid + grid, neg_values + values


def vehicle_dict(
    mass_kg: float, aux_w: float, soc_start: float, curve: tuple[list[float], list[float]]
) -> dict:
    """FASTSim 3.1.0 BEV as a plain dict (the schema of its bundled vehicles)."""
    p = I3
    cd = p["drag_coefficient"] * p["air_density_kgpm3"] / FASTSIM_DRAG_AIR_DENSITY
    fr = p["rolling_coefficient"] * p["gravity_mps2"] / FASTSIM_G
    return {
        "name": "BMW i3 60 Ah (published data, evsim benchmark)",
        "year": "2014",
        "pt_type": {
            "BEV": {
                "res": {
                    "thrml": "None",
                    "mass_kilograms": None,
                    "specific_energy_joules_per_kilogram": None,
                    "pwr_out_max_watts": RES_POWER_MAX_W,
                    "energy_capacity_joules": p["battery_usable_kwh"] * 3.6e6,
                    "eff_interp": {"Constant": RES_EFFICIENCY},
                    "min_soc": 0.0,
                    "max_soc": 1.0,
                    # run_once() keeps this; run() would reset a BEV to max_soc
                    "state": {"soc": soc_start},
                    "save_interval": 1,
                },
                "em": {
                    "eff_interp_achieved": {
                        "data": {"grid": [curve[0]], "values": curve[1]},
                        "strategy": "Linear",
                        "extrapolate": "Error",
                    },
                    "pwr_out_max_watts": p["motor_power_max_w"],
                    "specific_pwr_watts_per_kilogram": None,
                    "mass_kilograms": None,
                    "save_interval": 1,
                },
                "transmission": {
                    "mass_kilograms": None,
                    "eff_interp": p["gearbox_efficiency"],
                    "save_interval": 1,
                },
                "mass_kilograms": None,
            }
        },
        "chassis": {
            "drag_coef": cd,
            "frontal_area_square_meters": p["frontal_area_m2"],
            "wheel_rr_coef": fr,
            "wheel_inertia_kilogram_square_meters": WHEEL_INERTIA_KGM2,
            "num_wheels": 4,
            "wheel_radius_meters": p["tyre_radius_m"],
            "tire_code": None,
            "cg_height_meters": CG_HEIGHT_M,
            "wheel_base_meters": p["wheelbase_m"],
            "mass_kilograms": None,
            "glider_mass_kilograms": None,
            "cargo_mass_kilograms": None,
            **TRACTION,
        },
        "cabin": "None",
        "hvac": "None",
        "mass_kilograms": mass_kg,
        "pwr_aux_base_watts": aux_w,
        "save_interval": 1,
    }


def soc_start_of(row: dict[str, str]) -> float:
    """trips.csv soc_start as a fraction, 0.8 if empty.

    Only FASTSim's regen headroom depends on it (the SOC window is 0-1 and the pack
    efficiency is 1), so it is kept inside 0.05-0.95 to leave headroom both ways.
    """
    soc = table_float(row, "soc_start")
    return 0.8 if soc is None else min(max(soc, 0.05), 0.95)


def run_trip(path: Path, row: dict[str, str], args, curve, grade_fn) -> dict:
    d = read_trip(path)
    t = d["time_s"] - d["time_s"][0]
    v = np.maximum(fill_gaps(t, d["speed_kmh"]) / 3.6, 0.0)
    # evsim's filter takes the gaps (NaN) itself; the own one wants them filled in time
    z = d["elevation_m"] if args.grade == "evsim" else fill_gaps(t, d["elevation_m"])
    aux_meas = fill_gaps(t, d["heating_power_w"]) + fill_gaps(t, d["aircon_power_w"])
    if args.no_summer_heating and row.get("season") == "summer":
        aux_meas = fill_gaps(t, d["aircon_power_w"])
    # FASTSim books P_i * dt_i for the step ending at sample i (i >= 1)
    dt = np.diff(t)
    aux_mean_w = float(np.sum(aux_meas[1:] * dt) / np.sum(dt))
    aux_w = I3["aux_base_w"] + aux_mean_w
    extra = extra_load_kg(row.get("note", "")) if args.extra_load == "notes" else 0.0
    mass = I3["mass_kg"] + extra
    g = grade_fn(t, v, z)
    z_f = g["elevation_m"]

    cyc = fastsim.Cycle.from_dict(
        {
            "time_seconds": t.tolist(),
            "speed_meters_per_second": v.tolist(),
            "grade": fastsim_grade(g["grade"]).tolist(),
            "init_elev_meters": float(z_f[0]),
        }
    )
    veh = fastsim.Vehicle.from_dict(vehicle_dict(mass, aux_w, soc_start_of(row), curve))
    out = {
        "trip": path.stem,
        "season": row.get("season", ""),
        "distance_km": table_float(row, "distance_km"),
        "duration_s": float(t[-1]),
        "energy_wh_measured": table_float(row, "energy_wh_measured"),
        "mass_kg": mass,
        "extra_load_kg": extra,
        "aux_w": aux_w,
        "aux_measured_mean_w": aux_mean_w,
        "elevation_change_filtered_m": float(z_f[-1] - z_f[0]),
        "gps_steps_removed": len(g["steps"]),
        "note": row.get("note", ""),
    }
    sd = fastsim.SimDrive(veh, cyc)
    try:
        sd.run_once()
    except Exception as exc:  # fastsim raises RuntimeError with the Rust message
        out["error"] = str(exc).strip().splitlines()[0][:300]
        return out
    h = sd.to_dataframe()
    res = "veh.pt_type.BEV.res.history."
    em = "veh.pt_type.BEV.em.history."
    j2wh = 1.0 / 3600.0
    e_term = float(h[res + "energy_out_electrical_joules"].iloc[-1]) * j2wh
    p_mech = h[em + "pwr_mech_prop_out_watts"].to_numpy()[1:]
    out.update(
        {
            "fastsim_distance_km": float(h["veh.history.dist_meters"].iloc[-1]) / 1000.0,
            "fastsim_energy_wh": e_term,
            "fastsim_energy_is": "net energy out of the pack terminals "
            "(res.energy_out_electrical: motor electrical input - regen + aux)",
            "fastsim_aux_wh": float(h[res + "energy_aux_joules"].iloc[-1]) * j2wh,
            "fastsim_traction_mech_wh": float(np.sum(np.maximum(p_mech, 0.0) * dt)) * j2wh,
            "fastsim_regen_mech_wh": float(np.sum(np.maximum(-p_mech, 0.0) * dt)) * j2wh,
            "fastsim_friction_brake_wh": float(h["veh.history.energy_brake_joules"].iloc[-1])
            * j2wh,
            "fastsim_ascent_wh": float(h["veh.history.energy_ascent_joules"].iloc[-1]) * j2wh,
            "fastsim_max_trace_miss_mps": float(
                np.max(v - h["veh.history.speed_ach_meters_per_second"].to_numpy())
            ),
        }
    )
    if out["energy_wh_measured"]:
        out["deviation_pct"] = 100.0 * (e_term / out["energy_wh_measured"] - 1.0)
    return out


# --- output ----------------------------------------------------------------------------------------
def summary(rows: list[dict]) -> dict:
    def stats(sel: list[dict]) -> dict:
        dev = [r["deviation_pct"] for r in sel if "deviation_pct" in r]
        if not dev:
            return {"n": 0}
        absdev = [abs(x) for x in dev]
        worst = max(sel, key=lambda r: abs(r.get("deviation_pct", 0.0)))
        return {
            "n": len(dev),
            "mean_abs_pct": statistics.fmean(absdev),
            "median_abs_pct": statistics.median(absdev),
            "mean_pct": statistics.fmean(dev),
            "median_pct": statistics.median(dev),
            "worst_pct": worst["deviation_pct"],
            "worst_trip": worst["trip"],
        }

    return {
        "all": stats(rows),
        "summer": stats([r for r in rows if r["season"] == "summer"]),
        "winter": stats([r for r in rows if r["season"] == "winter"]),
        "failed": [r["trip"] for r in rows if "error" in r],
    }


def print_table(rows: list[dict], summ: dict) -> None:
    print(
        f"FASTSim {fastsim.__version__} BEV on the BMW i3 trips (RUST_BACKTRACE="
        f"{os.environ.get('RUST_BACKTRACE')!r}); energy = net out of the pack terminals, "
        "discharge positive"
    )
    hdr = (
        f"{'trip':<8}{'season':<8}{'km':>7}{'aux W':>7}{'+kg':>5}{'dz m':>6}"
        f"{'meas Wh':>9}{'FASTSim Wh':>11}{'dev %':>8}  note"
    )
    print(hdr)
    print("-" * (len(hdr) + 20))
    for r in rows:
        lead = (
            f"{r['trip']:<8}{r['season']:<8}{r['distance_km'] or float('nan'):>7.2f}"
            f"{r['aux_w']:>7.0f}{r['extra_load_kg']:>5.0f}{r['elevation_change_filtered_m']:>6.0f}"
            f"{r['energy_wh_measured'] or float('nan'):>9.0f}"
        )
        if "error" in r:
            print(f"{lead}{'failed':>11}{'':>8}  {r['error']}")
            continue
        print(f"{lead}{r['fastsim_energy_wh']:>11.0f}{r['deviation_pct']:>+8.1f}  {r['note']}")
    print()
    for key in ("all", "summer", "winter"):
        s = summ[key]
        if not s["n"]:
            continue
        print(
            f"{key:<7} n={s['n']:<3} mean |dev| {s['mean_abs_pct']:5.1f} %   median |dev| "
            f"{s['median_abs_pct']:5.1f} %   mean dev {s['mean_pct']:+5.1f} %   "
            f"worst {s['worst_pct']:+6.1f} % ({s['worst_trip']})"
        )
    if summ["failed"]:
        print(f"failed: {', '.join(summ['failed'])}")


def trip_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*.csv") if p.name != "trips.csv")


def default_trips_dir() -> Path:
    local = ROOT / "cycles" / "measured" / "tum_i3"
    return local if local.is_dir() else ROOT.parent / "shared" / "data" / "tum_i3" / "trips"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=Path, default=None, help="folder of <trip>.csv files")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE", help="write rows here")
    ap.add_argument(
        "--extra-load",
        choices=("notes", "none"),
        default="notes",
        help="add the extra load named in trips.csv notes (+70 kg, +160 kg) to the mass",
    )
    ap.add_argument(
        "--no-summer-heating",
        action="store_true",
        help="leave heating_power_w out of the summer trips' aux (the README distrusts it)",
    )
    ap.add_argument(
        "--grade",
        choices=("evsim", "own"),
        default="evsim",
        help="GPS grade filter: evsim's own (the same road evsim sees) or this script's",
    )
    args = ap.parse_args(argv)
    trips_dir = args.trips or default_trips_dir()
    files = trip_files(trips_dir)
    if not files and (trips_dir / "trips").is_dir():  # the dataset folder itself was given
        trips_dir = trips_dir / "trips"
        files = trip_files(trips_dir)
    if not files:
        print(f"error: no trip CSVs in {trips_dir}", file=sys.stderr)
        return 2
    if fastsim.__version__ != FASTSIM_VERSION_TESTED:
        print(
            f"warning: configured for fastsim {FASTSIM_VERSION_TESTED}, found {fastsim.__version__}",
            file=sys.stderr,
        )
    warnings.simplefilter("ignore", DeprecationWarning)
    try:
        table_path, table = read_trip_table(trips_dir)
        curve = em_curve()
        grade_fn = load_evsim_grade() if args.grade == "evsim" else grade_own
        rows = []
        for path in files:
            if path.stem not in table:
                raise ValueError(f"{path}: trip {path.stem!r} is not in {table_path}")
            rows.append(run_trip(path, table[path.stem], args, curve, grade_fn))
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summ = summary(rows)
    print_table(rows, summ)
    print(f"trips: {trips_dir}   table: {table_path}   grade filter: {args.grade}")
    if args.json:
        report = {
            "fastsim_version": fastsim.__version__,
            "rust_backtrace": os.environ.get("RUST_BACKTRACE"),
            "trips_dir": str(trips_dir),
            "trips_table": str(table_path),
            "options": {
                "extra_load": args.extra_load,
                "no_summer_heating": args.no_summer_heating,
                "grade": args.grade,
            },
            "config": {
                "i3": I3,
                "wheel_inertia_kgm2": WHEEL_INERTIA_KGM2,
                "traction": TRACTION,
                "em_curve": {"source": EM_CURVE_RESOURCE, "grid": curve[0], "values": curve[1]},
                "res_efficiency": RES_EFFICIENCY,
                "grade_filter": "evsim.inputs.trips.grade_from_gps_elevation"
                if args.grade == "evsim"
                else {
                    "grid_m": GRID_M,
                    "median_points": MEDIAN_POINTS,
                    "mean_points": MEAN_POINTS,
                    "step_m": STEP_M,
                    "step_grade": STEP_GRADE,
                },
                "aux": "constant per trip: aux_base_w + time mean of heating + aircon",
            },
            "rows": rows,
            "summary": summ,
        }
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
