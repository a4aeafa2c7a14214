#!/usr/bin/env python3
"""FASTSim 3 peer for the evsim benchmark (benchmark-only; never imported by evsim).

Runs a FASTSim 3 battery-electric vehicle configured as close as FASTSim 3.1.0 allows to
evsim's "FASTSim-alike" e2o configuration over one or more drive cycles, and reports
simulation speed and energy per km.  Run it with the interpreter of a separate venv that
has ``fastsim==3.1.0`` installed (see bench/FASTSIM.md)::

    /work/.venv-fastsim/bin/python bench/fastsim_peer.py \
        --cycle cycles/udds.csv --cycle cycles/nedc.csv --cycle cycles/hwfet.csv \
        --repeats 20 --json

Options: ``--batch N`` times a plain Python loop of N UDDS runs (FASTSim 3 has no
multi-vehicle/batch API in Python); ``--check-quirks`` re-measures the FASTSim 3.1.0 quirks
listed in bench/FASTSIM.md (air density, g, regen efficiency, braking limit, RUST_BACKTRACE).

Timing: each measured run is ``SimDrive.run()`` on a freshly built ``SimDrive`` (full time
series kept, ``save_interval = 1``); the first run is a discarded warm-up and the median of
``--repeats`` runs is reported.  Building the vehicle, the cycle and the ``SimDrive`` is
timed separately (``construction_s``), as is the conversion of results to a DataFrame.
"""

from __future__ import annotations

import os
import sys

# --- RUST_BACKTRACE guard -------------------------------------------------------------------
# With RUST_BACKTRACE (or RUST_LIB_BACKTRACE, which takes precedence in Rust's std) set to
# anything but "0", FASTSim 3.1.0 runs ~15x slower: errors that it creates and discards on
# its normal path then capture a backtrace each.  Rust reads the variable once, at the first
# capture, so it must be forced before fastsim is imported.  The values found on entry are
# reported in the output.  --allow-rust-backtrace skips this (used by --check-quirks).
_BACKTRACE_VARS = ("RUST_BACKTRACE", "RUST_LIB_BACKTRACE")
_BACKTRACE_ON_ENTRY = {k: os.environ.get(k) for k in _BACKTRACE_VARS}
if "--allow-rust-backtrace" not in sys.argv:
    for _k in _BACKTRACE_VARS:
        os.environ[_k] = "0"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import fastsim  # noqa: E402
import numpy as np  # noqa: E402

FASTSIM_VERSION_TESTED = "3.1.0"

# --- evsim parameters the peer reproduces (evsim "FASTSim-alike" e2o) --------------------------
EVSIM = {
    "mass_kg": 1000.0,  # total test mass, no extra cargo
    "drag_coef": 0.3,
    "frontal_area_m2": 2.36,
    "air_density_kg_m3": 1.2,
    "rolling_coef": 0.0098,  # constant f_r (evsim uses the same constant in this mode)
    "g_m_s2": 9.81,
    "rotational_inertia_factor": 1.0,  # evsim lambda = 1: no wheel/rotational inertia
    "motor_efficiency": 0.9,  # motor + inverter, constant, both directions (incl. regen)
    "transmission_efficiency": 1.0,  # no transmission loss
    "aux_power_w": 350.0,
    "battery_voltage_v": 53.6,
    "battery_capacity_ah": 200.0,
    "battery_efficiency": 1.0,
    "regen_fraction": 1.0,  # all braking power regenerated
}
EVSIM["battery_energy_kwh"] = EVSIM["battery_voltage_v"] * EVSIM["battery_capacity_ah"] / 1000.0

# --- constants hard-wired in FASTSim 3.1.0 (measured by --check-quirks) ------------------------
# Drag power uses the standard air density from FASTSim's Air model, whatever
# SimParams.f2_const_air_density and the cycle's temperature/elevation say
# (measured 1.17284769; quoted elsewhere as 1.17285).
FASTSIM_DRAG_AIR_DENSITY = 1.1728477
# Rolling resistance and grade use FASTSim's own gravitational acceleration.
FASTSIM_G = 9.8
# Motor and battery power limits set high enough never to bind: FASTSim 3.1.0 raises an
# error (instead of friction braking) when regen power exceeds what motor/battery absorb.
POWER_LIMIT_W = 200e3


def peer_config() -> dict:
    """Every setting given to FASTSim, with the rescaling applied to match evsim's forces."""
    cd_eff = EVSIM["drag_coef"] * EVSIM["air_density_kg_m3"] / FASTSIM_DRAG_AIR_DENSITY
    fr_eff = EVSIM["rolling_coef"] * EVSIM["g_m_s2"] / FASTSIM_G
    return {
        "evsim": dict(EVSIM),
        "fastsim": {
            "powertrain": "BEV (ReversibleEnergyStorage + ElectricMachine + Transmission)",
            "mass_kilograms": EVSIM["mass_kg"],
            "glider_mass_kilograms": None,
            "cargo_mass_kilograms": None,
            "drag_coef": cd_eff,
            "drag_coef_rescaling": "0.3 * 1.2 / 1.1728477 (FASTSim drag always uses rho = 1.1728477)",
            "frontal_area_square_meters": EVSIM["frontal_area_m2"],
            "wheel_rr_coef": fr_eff,
            "wheel_rr_coef_rescaling": "0.0098 * 9.81 / 9.8 (FASTSim uses g = 9.8)",
            "wheel_inertia_kilogram_square_meters": 0.0,
            "num_wheels": 4,
            "wheel_radius_meters": 0.3,  # only used by the wheel-inertia term, which is zero
            # FASTSim 3.1.0 caps the achievable speed by tyre friction (mu * normal load on the
            # driven axle, with weight transfer); evsim has no such limit here, so: all wheels
            # driven, mu = 2.  It only ever matters if it binds (then the trace is missed and,
            # with trace_miss_opts = Error, the run fails loudly).
            "drive_type": "AWD",
            "drive_axle_weight_frac": 1.0,
            "wheel_fric_coef": 2.0,
            "cg_height_meters": 0.5,
            "wheel_base_meters": 2.5,
            "em_eff_interp_achieved": {
                "grid_pwr_out_frac": [-1.0, 0.0, 1.0],
                "values": [EVSIM["motor_efficiency"]] * 3,
                "note": "table extends to negative power so regen looks up its own "
                "efficiency (a grid starting at 0 gives regen the zero-load value)",
            },
            "em_pwr_out_max_watts": POWER_LIMIT_W,
            "transmission_eff_interp": EVSIM["transmission_efficiency"],
            "res_energy_capacity_joules": EVSIM["battery_energy_kwh"] * 3.6e6,
            "res_eff_interp": {"Constant": EVSIM["battery_efficiency"]},
            "res_pwr_out_max_watts": POWER_LIMIT_W,
            "res_min_soc": 0.0,
            "res_max_soc": 1.0,
            "res_initial_soc": "max_soc (SimDrive.run sets it for a BEV)",
            "pwr_aux_base_watts": EVSIM["aux_power_w"],
            "cabin": None,
            "hvac": None,
            "save_interval": 1,
            "sim_params": "SimParams.default() (trace_miss_opts = Error)",
            "grade": 0.0,
        },
    }


def _vehicle_dict(cfg: dict, *, em_grid=None, em_values=None, em_pwr_max_w=None) -> dict:
    """FASTSim 3 Vehicle as a plain dict (schema of 3.1.0); the keyword overrides are only
    used by --check-quirks."""
    f = cfg["fastsim"]
    grid = em_grid if em_grid is not None else f["em_eff_interp_achieved"]["grid_pwr_out_frac"]
    values = em_values if em_values is not None else f["em_eff_interp_achieved"]["values"]
    return {
        "name": "evsim FASTSim-alike e2o",
        "year": "2024",
        "pt_type": {
            "BEV": {
                "res": {
                    "thrml": "None",
                    "mass_kilograms": None,
                    "specific_energy_joules_per_kilogram": None,
                    "pwr_out_max_watts": f["res_pwr_out_max_watts"],
                    "energy_capacity_joules": f["res_energy_capacity_joules"],
                    "eff_interp": f["res_eff_interp"],
                    "min_soc": f["res_min_soc"],
                    "max_soc": f["res_max_soc"],
                    "save_interval": f["save_interval"],
                },
                "em": {
                    "eff_interp_achieved": {
                        "data": {"grid": [list(grid)], "values": list(values)},
                        "strategy": "Linear",
                        "extrapolate": "Error",
                    },
                    "pwr_out_max_watts": em_pwr_max_w or f["em_pwr_out_max_watts"],
                    "specific_pwr_watts_per_kilogram": None,
                    "mass_kilograms": None,
                    "save_interval": f["save_interval"],
                },
                "transmission": {
                    "mass_kilograms": None,
                    "eff_interp": f["transmission_eff_interp"],
                    "save_interval": f["save_interval"],
                },
                "mass_kilograms": None,
            }
        },
        "chassis": {
            "drag_coef": f["drag_coef"],
            "frontal_area_square_meters": f["frontal_area_square_meters"],
            "wheel_rr_coef": f["wheel_rr_coef"],
            "wheel_inertia_kilogram_square_meters": f["wheel_inertia_kilogram_square_meters"],
            "num_wheels": f["num_wheels"],
            "wheel_radius_meters": f["wheel_radius_meters"],
            "tire_code": None,
            "cg_height_meters": f["cg_height_meters"],
            "wheel_fric_coef": f["wheel_fric_coef"],
            "drive_type": f["drive_type"],
            "drive_axle_weight_frac": f["drive_axle_weight_frac"],
            "wheel_base_meters": f["wheel_base_meters"],
            "mass_kilograms": None,
            "glider_mass_kilograms": f["glider_mass_kilograms"],
            "cargo_mass_kilograms": f["cargo_mass_kilograms"],
        },
        "cabin": "None",
        "hvac": "None",
        "mass_kilograms": f["mass_kilograms"],
        "pwr_aux_base_watts": f["pwr_aux_base_watts"],
        "save_interval": f["save_interval"],
    }


def build_vehicle(cfg: dict, **overrides) -> fastsim.Vehicle:
    return fastsim.Vehicle.from_dict(_vehicle_dict(cfg, **overrides))


# --- cycles -------------------------------------------------------------------------------------
def read_cycle_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """evsim cycle CSV: '#' comment line(s), header 'time_s,speed_kmh', 1 Hz rows.
    Returns time [s] and speed [m/s]."""
    rows = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    header = [h.strip() for h in rows[0].split(",")]
    if header[:2] != ["time_s", "speed_kmh"]:
        raise ValueError(f"{path}: expected header time_s,speed_kmh, got {rows[0]!r}")
    data = np.array([[float(x) for x in ln.split(",")[:2]] for ln in rows[1:]])
    return data[:, 0], data[:, 1] / 3.6


def build_cycle(t: np.ndarray, v: np.ndarray) -> fastsim.Cycle:
    # Flat road (grade defaults to 0); FASTSim fills in distance, elevation, temperature.
    return fastsim.Cycle.from_dict(
        {"time_seconds": t.tolist(), "speed_meters_per_second": v.tolist()}
    )


# --- reference: simple backward model with evsim's exact (unrescaled) settings -----------------
def hand_model(t: np.ndarray, v: np.ndarray, p: dict = EVSIM) -> dict:
    """Per interval: v_mid = (v0+v1)/2, F = drag(v_mid) + m g f_r + m dv/dt, P = F v_mid,
    battery P/eta (P>0) or P*eta (P<=0), plus aux; integrate over time and distance."""
    dt = np.diff(t)
    vm = 0.5 * (v[1:] + v[:-1])
    force = (
        0.5 * p["air_density_kg_m3"] * p["drag_coef"] * p["frontal_area_m2"] * vm**2
        + p["mass_kg"] * p["g_m_s2"] * p["rolling_coef"]
        + p["mass_kg"] * np.diff(v) / dt
    )
    pwr = force * vm
    eta = p["motor_efficiency"] * p["transmission_efficiency"]
    pwr_batt = np.where(pwr > 0, pwr / eta, pwr * eta) + p["aux_power_w"]
    dist_km = float(np.sum(vm * dt)) / 1000.0
    return {
        "distance_km": dist_km,
        "battery_wh_per_km": float(np.sum(pwr_batt * dt)) / 3600.0 / dist_km,
        "traction_wh_per_km": float(np.sum(np.clip(pwr, 0, None) * dt)) / 3600.0 / dist_km,
        "regen_wh_per_km": float(np.sum(np.clip(-pwr, 0, None) * dt)) / 3600.0 / dist_km,
    }


# --- one FASTSim run and its results --------------------------------------------------------------
def _hist(df, key: str) -> np.ndarray:
    return df[key].to_numpy(dtype=float)


def results_from(sd: fastsim.SimDrive) -> tuple[dict, float]:
    """Energy results from the kept time series; also returns the to_dataframe() time."""
    t0 = time.perf_counter()
    df = sd.to_dataframe()
    df_s = time.perf_counter() - t0
    res = "veh.pt_type.BEV.res.history."
    em = "veh.pt_type.BEV.em.history."
    veh = "veh.history."
    time_s = _hist(df, veh + "time_seconds")
    dt = np.diff(time_s, prepend=time_s[0])  # FASTSim integrates P_i * dt_i (dt_0 = 0)
    dist_km = _hist(df, veh + "dist_meters")[-1] / 1000.0
    p_trac = _hist(df, veh + "pwr_tractive_watts")
    p_mech = _hist(df, em + "pwr_mech_prop_out_watts")
    p_elec = _hist(df, em + "pwr_elec_prop_in_watts")

    def per_km(joules: float) -> float:
        return joules / 3600.0 / dist_km

    out = {
        "steps": len(time_s) - 1,
        "distance_km": dist_km,
        # net DC energy out of the battery terminals: traction - regen + aux
        "battery_wh_per_km": per_km(_hist(df, res + "energy_out_electrical_joules")[-1]),
        "battery_chemical_wh_per_km": per_km(_hist(df, res + "energy_out_chemical_joules")[-1]),
        "traction_wh_per_km": per_km(float(np.sum(np.clip(p_trac, 0, None) * dt))),
        # braking energy at the wheels taken by the motor (mechanical side)
        "regen_wh_per_km": per_km(float(np.sum(np.clip(-p_mech, 0, None) * dt))),
        # the same energy as it reaches the DC bus (after the motor efficiency)
        "regen_dc_wh_per_km": per_km(float(np.sum(np.clip(-p_elec, 0, None) * dt))),
        # braking power the motor could not take (FASTSim 3.1.0 errors before this is > 0)
        "friction_brake_wh_per_km": per_km(abs(_hist(df, em + "energy_mech_dyn_brake_joules")[-1])),
        "aux_wh_per_km": per_km(_hist(df, res + "energy_aux_joules")[-1]),
        "drag_wh_per_km": per_km(_hist(df, veh + "energy_drag_joules")[-1]),
        "rolling_wh_per_km": per_km(_hist(df, veh + "energy_rr_joules")[-1]),
        "max_trace_miss_mps": float(
            np.max(
                _hist(df, "cyc.speed_meters_per_second")
                - _hist(df, veh + "speed_ach_meters_per_second")
            )
        ),
        "trace_met": bool(df[veh + "cyc_met_overall"].all()),
    }
    return out, df_s


def bench_long(path: Path, cfg: dict) -> dict:
    """One run of a long input (history kept) with a pack 100x the e2o's, so it lasts; its time
    and this process's peak RSS (run it in a process of its own for a meaningful figure)."""
    import copy
    import resource

    t, v = read_cycle_csv(path)
    big = copy.deepcopy(cfg)
    big["fastsim"]["res_energy_capacity_joules"] *= 100.0
    cyc = build_cycle(t, v)
    sd = fastsim.SimDrive(build_vehicle(big), cyc)
    t0 = time.perf_counter()
    sd.run()
    el = time.perf_counter() - t0
    steps = len(t) - 1
    return {
        "steps": steps,
        "time_s": el,
        "steps_per_s": steps / el,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def bench_cycle(path: Path, cfg: dict, repeats: int) -> dict:
    t, v = read_cycle_csv(path)

    # construction, timed once (not part of the simulation time)
    t0 = time.perf_counter()
    veh = build_vehicle(cfg)
    t1 = time.perf_counter()
    cyc = build_cycle(t, v)
    t2 = time.perf_counter()
    sd = fastsim.SimDrive(veh, cyc)
    t3 = time.perf_counter()

    # warm-up run, also the run whose results are reported
    sd.run()
    results, df_s = results_from(sd)

    times = []
    for _ in range(repeats):
        sd = fastsim.SimDrive(veh, cyc)  # fresh state and history (copies veh and cyc)
        t_start = time.perf_counter()
        sd.run()
        times.append(time.perf_counter() - t_start)
    med = statistics.median(times)

    hand = hand_model(t, v)
    return {
        "steps": results["steps"],
        "samples": len(t),
        "time_per_run_s": med,
        "time_per_run_min_s": min(times),
        "steps_per_s": results["steps"] / med,
        "construction_s": t3 - t0,
        "construction_breakdown_s": {"vehicle": t1 - t0, "cycle": t2 - t1, "simdrive": t3 - t2},
        "to_dataframe_s": df_s,
        **{k: v for k, v in results.items() if k != "steps"},
        "hand_model": hand,
        "battery_vs_hand_pct": 100.0
        * (results["battery_wh_per_km"] / hand["battery_wh_per_km"] - 1.0),
    }


def bench_batch(path: Path, cfg: dict, n: int) -> dict:
    """FASTSim 3's Python API has no multi-vehicle/batch call (and SimDrive.run holds the
    GIL, so threads do not help), so a batch is a Python loop: build a SimDrive, run it,
    read its result.  The three parts are timed separately; the loop is serial."""
    t, v = read_cycle_csv(path)
    veh = build_vehicle(cfg)
    cyc = build_cycle(t, v)
    steps = len(t) - 1
    out = {"cycle": path.stem, "n": n, "steps_per_run": steps, "api": "python loop (no batch API)"}
    for label, save_interval in (("history_kept", 1), ("no_history", None)):
        veh_b = veh.copy()
        veh_b.set_save_interval(save_interval)
        fastsim.SimDrive(veh_b, cyc).run()  # warm-up
        t_build = t_run = t_read = 0.0
        wh = []
        t_loop = time.perf_counter()
        for _ in range(n):
            t0 = time.perf_counter()
            sd = fastsim.SimDrive(veh_b, cyc)
            t1 = time.perf_counter()
            sd.run()
            t2 = time.perf_counter()
            # the cheapest way to a result from Python: the whole object goes through
            # msgpack (history included when kept); read the final net battery energy
            state = sd.to_dict()["veh"]["pt_type"]["BEV"]["res"]["state"]
            wh.append(state["energy_out_electrical_joules"] / 3600.0)
            t3 = time.perf_counter()
            t_build += t1 - t0
            t_run += t2 - t1
            t_read += t3 - t2
        wall = time.perf_counter() - t_loop
        out[label] = {
            "save_interval": save_interval,
            "wall_s": wall,
            "runs_per_s": n / wall,
            "steps_per_s": n * steps / wall,
            "simdrive_build_s": t_build,
            "run_s": t_run,
            "run_only_steps_per_s": n * steps / t_run,
            "read_result_s": t_read,
            "battery_wh": wh[0],
        }
        if max(wh) - min(wh) > 1e-6:
            out[label]["warning"] = "runs disagree"
    return out


# --- quirk checks ------------------------------------------------------------------------------------
def _run_udds(cfg_mod: dict, t, v, **veh_overrides):
    sd = fastsim.SimDrive(build_vehicle(cfg_mod, **veh_overrides), build_cycle(t, v))
    sd.run()
    return sd.to_dataframe()


def check_quirks(udds: Path, cfg: dict) -> dict:
    """Measure the FASTSim 3.1.0 constants and behaviours the configuration relies on."""
    t, v = read_cycle_csv(udds)
    dt = np.diff(t)
    vm = 0.5 * (v[1:] + v[:-1])
    m = EVSIM["mass_kg"]
    q: dict = {}

    # 1) air density in the drag term and g in the rolling term: run UNRESCALED values
    raw = json.loads(json.dumps(cfg))
    raw["fastsim"]["drag_coef"] = EVSIM["drag_coef"]
    raw["fastsim"]["wheel_rr_coef"] = EVSIM["rolling_coef"]
    df = _run_udds(raw, t, v)
    e_raw = df["veh.pt_type.BEV.res.history.energy_out_electrical_joules"].iloc[-1] / 3600.0
    wh_raw = e_raw / (df["veh.history.dist_meters"].iloc[-1] / 1000.0)
    hand = hand_model(t, v)["battery_wh_per_km"]
    q["unrescaled_cd_fr"] = {
        "battery_wh_per_km": float(wh_raw),
        "vs_hand_pct": float(100.0 * (wh_raw / hand - 1.0)),
    }
    p_drag = df["veh.history.pwr_drag_watts"].to_numpy()[1:]
    p_rr = df["veh.history.pwr_rr_watts"].to_numpy()[1:]
    moving = vm > 0.5
    rho = p_drag[moving] / (0.5 * EVSIM["drag_coef"] * EVSIM["frontal_area_m2"] * vm[moving] ** 3)
    g = p_rr[moving] / (m * EVSIM["rolling_coef"] * vm[moving])
    q["drag_air_density_kg_m3"] = {
        "measured": float(np.median(rho)),
        "spread": float(np.ptp(rho)),
        "reported_in_state": float(
            df["veh.history.air_density_kilograms_per_cubic_meter"].iloc[-1]
        ),
        "drag_uses_mid_step_speed_cubed": bool(
            np.allclose(
                p_drag,
                0.5 * np.median(rho) * EVSIM["drag_coef"] * EVSIM["frontal_area_m2"] * vm**3,
                rtol=1e-9,
                atol=1e-9,
            )
        ),
    }
    # ... and whether f2_const_air_density=False or the cycle temperature changes it
    sp = fastsim.SimParams.default().to_dict()
    sp["f2_const_air_density"] = False
    cyc_hot = fastsim.Cycle.from_dict(
        {
            "time_seconds": t.tolist(),
            "speed_meters_per_second": v.tolist(),
            "temp_amb_air_kelvin": [313.15] * len(t),
            "init_elev_meters": 1500.0,
        }
    )
    sd = fastsim.SimDrive(build_vehicle(raw), cyc_hot, fastsim.SimParams.from_dict(sp))
    sd.run()
    df_hot = sd.to_dataframe()
    q["drag_air_density_kg_m3"]["with_f2_const_air_density_false_40C_1500m"] = {
        "drag_energy_ratio": float(
            df_hot["veh.history.energy_drag_joules"].iloc[-1]
            / df["veh.history.energy_drag_joules"].iloc[-1]
        ),
        "reported_in_state": float(
            df_hot["veh.history.air_density_kilograms_per_cubic_meter"].iloc[-1]
        ),
    }
    q["rolling_g_m_s2"] = {"measured": float(np.median(g)), "spread": float(np.ptp(g))}
    p_acc = df["veh.history.pwr_accel_watts"].to_numpy()[1:]
    q["inertia"] = {
        "accel_power_is_m_dv_dt_vmid": bool(
            np.allclose(p_acc, m * np.diff(v) / dt * vm, atol=1e-6)
        ),
        "wheel_inertia_energy_j": float(df["veh.history.energy_whl_inertia_joules"].iloc[-1]),
    }

    # 2) regen efficiency lookup, with a non-constant table
    def regen_eff(grid, values):
        d = _run_udds(cfg, t, v, em_grid=grid, em_values=values)
        pm = d["veh.pt_type.BEV.em.history.pwr_mech_prop_out_watts"].to_numpy()
        eff = d["veh.pt_type.BEV.em.history.eff"].to_numpy()
        return float(np.median(eff[pm < -1000])), float(np.median(eff[pm > 1000]))

    # efficiency 0.5 at zero load, 0.9 from 1 % of rated power (2 kW) up
    r_pos, t_pos = regen_eff([0.0, 0.01, 1.0], [0.5, 0.9, 0.9])
    r_sym, t_sym = regen_eff([-1.0, -0.01, 0.0, 0.01, 1.0], [0.9, 0.9, 0.5, 0.9, 0.9])
    q["regen_efficiency"] = {
        "table_0_to_1 (0.5 at 0, 0.9 from 0.01)": {
            "median_regen_eff": r_pos,
            "median_traction_eff": t_pos,
        },
        "table_-1_to_1 (mirrored)": {"median_regen_eff": r_sym, "median_traction_eff": t_sym},
        "note": "with a grid starting at 0 FASTSim clamps negative power to 0: regen gets the "
        "zero-load efficiency; with the constant 0.9 table both grids give 0.9",
    }

    # 3) braking power above the motor limit: error or friction brake?
    try:
        _run_udds(cfg, t, v, em_pwr_max_w=15e3)
        q["regen_above_motor_limit"] = "no error (friction brake took the excess)"
    except Exception as exc:  # fastsim raises a RuntimeError carrying the Rust message
        msg = str(exc)
        key = "exceeds current max charge power"
        q["regen_above_motor_limit"] = "error: " + (
            key if key in msg else msg.splitlines()[0][:200]
        )

    # 4) tyre-friction traction limit: low mu on one driven axle makes the trace unreachable
    low_mu = json.loads(json.dumps(cfg))
    low_mu["fastsim"].update(wheel_fric_coef=0.1, drive_type="FWD", drive_axle_weight_frac=0.6)
    try:
        _run_udds(low_mu, t, v)
        q["traction_limit_mu_0.1_fwd"] = "no effect"
    except Exception as exc:
        q["traction_limit_mu_0.1_fwd"] = "error: " + (
            "trace miss" if "set_ach_speed" in str(exc) else str(exc).splitlines()[0][:200]
        )

    # 5) RUST_BACKTRACE: time the same UDDS run in child processes
    timings = {}
    for val in ("0", "1"):
        env = dict(os.environ, RUST_BACKTRACE=val, RUST_LIB_BACKTRACE=val)
        proc = subprocess.run(
            [
                sys.executable,
                __file__,
                "--cycle",
                str(udds),
                "--repeats",
                "10",
                "--json",
                "--allow-rust-backtrace",
            ],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        timings[val] = json.loads(proc.stdout)["cycles"][udds.stem]["time_per_run_s"]
    q["rust_backtrace_udds_time_per_run_s"] = {
        "0": timings["0"],
        "1": timings["1"],
        "slowdown": timings["1"] / timings["0"],
    }
    return q


# --- output ----------------------------------------------------------------------------------------------
def print_table(report: dict) -> None:
    print(
        f"FASTSim {report['fastsim_version']}   RUST_BACKTRACE={report['rust_backtrace']!r}"
        f" (on entry: {report['rust_backtrace_on_entry']})"
    )
    hdr = (
        f"{'cycle':<22}{'steps':>6}{'ms/run':>9}{'steps/s':>10}{'build ms':>9}{'km':>8}"
        f"{'Wh/km':>8}{'trac':>7}{'regen':>7}{'hand':>8}{'diff %':>9}{'miss':>7}"
    )
    print(hdr)
    print("-" * len(hdr))
    for name, c in report["cycles"].items():
        print(
            f"{name:<22}{c['steps']:>6}{c['time_per_run_s'] * 1e3:>9.2f}{c['steps_per_s']:>10.0f}"
            f"{c['construction_s'] * 1e3:>9.2f}{c['distance_km']:>8.3f}{c['battery_wh_per_km']:>8.2f}"
            f"{c['traction_wh_per_km']:>7.1f}{c['regen_wh_per_km']:>7.1f}"
            f"{c['hand_model']['battery_wh_per_km']:>8.2f}{c['battery_vs_hand_pct']:>9.1e}"
            f"{c['max_trace_miss_mps']:>7.3f}"
        )
    if "batch" in report:
        b = report["batch"]
        for label in ("history_kept", "no_history"):
            r = b[label]
            print(
                f"batch loop {b['n']} x {b['cycle']} ({label}): {r['wall_s']:.3f} s, "
                f"{r['runs_per_s']:.0f} runs/s, {r['steps_per_s']:.0f} steps/s "
                f"(build {r['simdrive_build_s']:.3f} s, run {r['run_s']:.3f} s = "
                f"{r['run_only_steps_per_s']:.0f} steps/s, read {r['read_result_s']:.3f} s)"
            )
    if "quirks" in report:
        print("quirks:")
        print(json.dumps(report["quirks"], indent=2))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cycle", action="append", type=Path, default=[], help="evsim cycle CSV (repeatable)"
    )
    ap.add_argument(
        "--long", type=Path, help="time one run of this (long) cycle CSV, with a pack that lasts"
    )
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per cycle (median)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument(
        "--batch",
        type=int,
        default=0,
        metavar="N",
        help="also time a loop of N runs of the first cycle",
    )
    ap.add_argument(
        "--check-quirks",
        action="store_true",
        help="re-measure the FASTSim 3.1.0 quirks (uses the first cycle, meant for UDDS)",
    )
    ap.add_argument(
        "--allow-rust-backtrace",
        action="store_true",
        help="keep RUST_BACKTRACE as found (for measuring its cost)",
    )
    args = ap.parse_args(argv)

    if fastsim.__version__ != FASTSIM_VERSION_TESTED:
        print(
            f"warning: configured for fastsim {FASTSIM_VERSION_TESTED}, found {fastsim.__version__}",
            file=sys.stderr,
        )
    # SimDrive.walk() is a deprecated alias of run() in 3.1.0 (we call run()); keep any
    # deprecation warning from fastsim off the output.
    warnings.simplefilter("ignore", DeprecationWarning)

    cfg = peer_config()
    report = {
        "fastsim_version": fastsim.__version__,
        "rust_backtrace": os.environ.get("RUST_BACKTRACE"),
        "rust_lib_backtrace": os.environ.get("RUST_LIB_BACKTRACE"),
        "rust_backtrace_on_entry": _BACKTRACE_ON_ENTRY,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "repeats": args.repeats,
        "cycles": {},
        "config": {**cfg, "fastsim_vehicle_input": _vehicle_dict(cfg)},
    }
    if not args.cycle and not args.long:
        ap.error("give --cycle or --long")
    if args.long:
        report["long"] = bench_long(args.long, cfg)
    for path in args.cycle:
        report["cycles"][path.stem] = bench_cycle(path, cfg, args.repeats)
    if args.batch:
        report["batch"] = bench_batch(args.cycle[0], cfg, args.batch)
    if args.check_quirks:
        report["quirks"] = check_quirks(args.cycle[0], cfg)

    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print_table(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
