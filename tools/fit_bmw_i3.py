"""Fit the BMW i3 preset's drive unknowns to the measured trips, and cross-validate them.

    python tools/fit_bmw_i3.py                 # fit on all trips, leave-one-trip-out CV, print
    python tools/fit_bmw_i3.py --json FILE     # the same, with every figure as JSON
    python tools/fit_bmw_i3.py --no-cv         # the fit alone

The battery, auxiliary and HVAC sub-models come from the logged pack signals
(``tools/fit_i3_submodels.py``). What only a drive simulation can tell is fitted
here, with evsim's calibration (:func:`evsim.studies.calibration.calibrate`,
bounded least squares on the relative errors): the trips' measured pack energy
per km (``runs[].measured.energy_wh`` over the distance) against the simulated
one, each trip run as ``scenarios/bmw_i3_trips.toml`` runs it with measured HVAC.

Free parameters (:data:`FREE`): the rolling coefficient ``tyres.rolling_f0``
(lumping bearing drag), the drivetrain efficiency ``drivetrain.gearbox_efficiency``
(gearbox, and what the map's constant inverter efficiency leaves), and the
recuperation share ``regen.fraction``, the rolling coefficient's factor on a wet road
``tyres.rolling_wet_factor`` (it acts only on the runs whose trip's weather note says
rain, ``environment.road_wet``: A16 and B02), and the rolling coefficient's temperature
coefficient ``tyres.rolling_temperature_coefficient_per_k`` (winter trips drew
about 3 % more than a fixed ISO 28580 K_t of 0.008 predicts, summer trips about 3 %
less: fitted, it lumps the cold drivetrain's losses with the tyre's). The mass is not fitted: it trades
against the rolling coefficient on these mostly flat trips; it stays at TUM's
1443.3 kg for the car as tested plus each trip's noted extra load.

Cross-validation: for each trip, the parameters are fitted on the other 19 and
the trip is predicted with them, with measured HVAC and with the HVAC model. The
base auxiliary load and its growth in the cold (``auxiliary.power_w``,
``auxiliary.cold_w_per_k``: the standstill regression of ``tools/fit_i3_submodels.py``)
are refitted without the trip too, so its own standstill power never enters its
prediction.
The accuracy to claim is these held-out errors, not the errors of the fit on
all trips (which are printed apart, labelled as training errors).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from fit_i3_submodels import aux_rows, fit_base_load, load_trips  # noqa: E402

from evsim.inputs.scenario import Scenario, load_scenario  # noqa: E402
from evsim.runs.results import RunOutcome  # noqa: E402
from evsim.runs.runner import preflight, prepare_run, run_one  # noqa: E402
from evsim.sim.batch import with_values  # noqa: E402
from evsim.sim.engine import simulate  # noqa: E402
from evsim.studies.calibration import Case, FreeParameter, Target, calibrate  # noqa: E402

SCENARIO = ROOT / "scenarios" / "bmw_i3_trips.toml"
#: Robust least squares: a trip off by much more than LOSS_SCALE (a faulty heater or GPS
#: signal) counts less than its square, so it does not pull the parameters for every trip.
LOSS, LOSS_SCALE = "soft_l1", 0.03
#: (path, low, high, start): physically plausible bounds
FREE = (
    ("tyres.rolling_f0", 0.004, 0.020, 0.0065),
    ("drivetrain.gearbox_efficiency", 0.75, 0.99, 0.97),
    ("regen.fraction", 0.3, 1.0, 1.0),
    # ISO 28580's 0.008 is the tyre on a drum; the road fit lumps the other cold losses
    ("tyres.rolling_temperature_coefficient_per_k", 0.0, 0.02, 0.008),
    # only the runs whose trip notes say rain set environment.road_wet (A16, B02): 1 = none
    ("tyres.rolling_wet_factor", 0.8, 2.0, 1.0),
)


def _cases(sc: Scenario, hvac: str) -> tuple[list[Case], dict[str, dict[str, Any]]]:
    """One calibration case per trip run with the given HVAC mode, and the trips' measured figures."""
    vehicles = preflight(sc)
    cases: list[Case] = []
    info: dict[str, dict[str, Any]] = {}
    for spec in sc.runs:
        if spec.hvac != hvac:
            continue
        o: RunOutcome = run_one(sc, replace(spec, record=False), vehicles)
        s = o.summary()
        p = prepare_run(sc, spec, vehicles)  # what run_one ran, for the fit to run again
        trip = spec.id.removesuffix("_model")
        settings = replace(p.settings, keep_series=False)
        cases.append(Case(trip, p.veh, p.trace, settings, label=trip))
        info[trip] = {
            "measured_wh": s["measured"]["energy_wh"],
            "distance_km": s["measured"]["distance_km"],
            "soc_end_measured": s["measured"]["soc_end"],
            # where the log's SOC ends before the trip (TripB34: at 293 s of 733 s)
            "soc_end_time_s": s["measured"].get("soc_end_time_s"),
            "season": "winter" if trip.startswith("B") else "summer",
            "hvac_note": s["simulated"]["hvac_note"],
        }
    return cases, info


def _targets(info: dict[str, dict[str, Any]], keys: list[str]) -> list[Target]:
    return [
        Target(k, "energy_wh_per_km", info[k]["measured_wh"] / info[k]["distance_km"], label=k)
        for k in keys
    ]


def _free() -> list[FreeParameter]:
    return [FreeParameter(p, lo, hi, x0) for p, lo, hi, x0 in FREE]


def _fit(cases: list[Case], info: dict[str, dict[str, Any]], keys: list[str]) -> dict[str, float]:
    by = {c.key: c for c in cases}
    res = calibrate(
        [by[k] for k in keys],
        _free(),
        _targets(info, keys),
        workers=1,
        max_evaluations=60,
        loss=LOSS,
        loss_scale=LOSS_SCALE,
    )
    return dict(res.values)


def _base_load_fits(threshold_c: float) -> dict[str, tuple[float, float]]:
    """Held-out trip -> (auxiliary.power_w, auxiliary.cold_w_per_k) fitted without it (the
    standstill regression of tools/fit_i3_submodels.py; a trip without a usable standstill
    is not in that fit, so the fit on all trips stands for it)."""
    rows = aux_rows(load_trips())
    base = np.array([r[1] for r in rows])
    amb = np.array([r[2] for r in rows])
    names = [r[0].removeprefix("Trip") for r in rows]
    out = {"": fit_base_load(base, amb, threshold_c)}
    for k, name in enumerate(names):
        keep = np.arange(len(rows)) != k
        out[name] = fit_base_load(base[keep], amb[keep], threshold_c)
    return out


def _with_base_load(cases: list[Case], power_w: float, cold_w_per_k: float) -> list[Case]:
    """The cases with another base load (the engine takes it from the settings) and cold term."""
    out = []
    for c in cases:
        veh = with_values(c.vehicle, {"auxiliary.cold_w_per_k": cold_w_per_k})
        params = replace(c.settings.params, auxiliary_w=power_w)
        out.append(replace(c, vehicle=veh, settings=replace(c.settings, params=params)))
    return out


def _predict(
    case: Case, values: dict[str, float], soc_time_s: float | None = None
) -> tuple[float, float]:
    """(pack energy [Wh], SOC at ``soc_time_s``, the log's last SOC sample, or at the end)
    of a case with the fitted values."""
    veh = with_values(case.vehicle, values)
    r = simulate(veh, case.trace, replace(case.settings, keep_series=False))
    soc = r.final_soc
    if soc_time_s is not None and soc_time_s < r.duration_s:
        until = replace(case.settings, keep_series=False, max_time_s=soc_time_s)
        soc = simulate(veh, case.trace, until).final_soc
    return r.terminal_energy_j / 3600.0, soc


def _stats(errs: dict[str, float], info: dict[str, dict[str, Any]]) -> dict[str, Any]:
    def one(keys: list[str]) -> dict[str, float] | None:
        if not keys:
            return None
        a = [abs(errs[k]) for k in keys]
        worst = max(keys, key=lambda k: abs(errs[k]))
        return {
            "trips": len(keys),
            "mean_abs_pct": statistics.mean(a),
            "median_abs_pct": statistics.median(a),
            "mean_pct": statistics.mean(errs[k] for k in keys),
            "worst_pct": errs[worst],
            "worst_trip": worst,
        }

    keys = sorted(errs)
    return {
        "all": one(keys),
        "summer": one([k for k in keys if info[k]["season"] == "summer"]),
        "winter": one([k for k in keys if info[k]["season"] == "winter"]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write every figure here")
    ap.add_argument("--no-cv", action="store_true", help="fit on all trips only")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sc = load_scenario(SCENARIO)
    cases, info = _cases(sc, "measured")
    cases_model, _ = _cases(sc, "model")
    keys = sorted(info)
    full = _fit(cases, info, keys)
    print("fit on all 20 trips (measured HVAC):")
    for p, v in full.items():
        print(f"  {p} = {v:.6g}")
    out: dict[str, Any] = {"fitted_on_all": full, "free": FREE}
    train = {}
    for c in cases:
        wh, _ = _predict(c, full)
        train[c.key] = (wh / info[c.key]["measured_wh"] - 1) * 100
    out["training"] = _stats(train, info)
    print(f"  training error (not the accuracy): {out['training']['all']}")
    if not args.no_cv:
        base_fits = _base_load_fits(cases[0].vehicle.auxiliary_cold_threshold_c)
        rows = []
        for k in keys:
            power_w, cold_w_per_k = base_fits.get(k, base_fits[""])
            fold = _with_base_load(cases, power_w, cold_w_per_k)
            fold_m = {c.key: c for c in _with_base_load(cases_model, power_w, cold_w_per_k)}
            vals = _fit(fold, info, [x for x in keys if x != k])
            case = next(c for c in fold if c.key == k)
            wh, soc = _predict(case, vals, info[k]["soc_end_time_s"])
            wh_m, _ = _predict(fold_m[k], vals)
            # as a scenario that does not flag rain predicts it (the factor acts on nothing)
            wh_dry, _ = _predict(case, {**vals, "tyres.rolling_wet_factor": 1.0})
            m = info[k]
            rows.append(
                {
                    "trip": k,
                    "season": m["season"],
                    "measured_wh": m["measured_wh"],
                    "cv_wh_measured_hvac": wh,
                    "cv_err_pct_measured_hvac": (wh / m["measured_wh"] - 1) * 100,
                    "cv_err_pct_measured_hvac_rain_unflagged": (wh_dry / m["measured_wh"] - 1)
                    * 100,
                    "cv_wh_model_hvac": wh_m,
                    "cv_err_pct_model_hvac": (wh_m / m["measured_wh"] - 1) * 100,
                    "soc_end_measured": m["soc_end_measured"],
                    "cv_soc_end": soc,
                    "cv_soc_points": None
                    if m["soc_end_measured"] is None
                    else (soc - m["soc_end_measured"]) * 100,
                    "fitted": vals,
                    "base_load_fitted": {
                        "auxiliary.power_w": power_w,
                        "auxiliary.cold_w_per_k": cold_w_per_k,
                    },
                    "hvac_note": m["hvac_note"],
                }
            )
            print(
                f"  {k}: {rows[-1]['cv_err_pct_measured_hvac']:+6.1f} % (measured HVAC), "
                f"{rows[-1]['cv_err_pct_model_hvac']:+6.1f} % (model), "
                f"SOC {rows[-1]['cv_soc_points'] if rows[-1]['cv_soc_points'] is None else round(rows[-1]['cv_soc_points'], 2)} pt"
            )
        out["cv_rows"] = rows
        out["cv_measured_hvac"] = _stats(
            {r["trip"]: r["cv_err_pct_measured_hvac"] for r in rows}, info
        )
        out["cv_model_hvac"] = _stats({r["trip"]: r["cv_err_pct_model_hvac"] for r in rows}, info)
        out["cv_measured_hvac_rain_unflagged"] = _stats(
            {r["trip"]: r["cv_err_pct_measured_hvac_rain_unflagged"] for r in rows}, info
        )
        soc_pts = [abs(r["cv_soc_points"]) for r in rows if r["cv_soc_points"] is not None]
        out["cv_soc_points_median_abs"] = statistics.median(soc_pts)
        print("leave-one-trip-out, measured HVAC:", json.dumps(out["cv_measured_hvac"], indent=1))
        print("leave-one-trip-out, HVAC model:", json.dumps(out["cv_model_hvac"], indent=1))
        print(
            "leave-one-trip-out, measured HVAC, rain not flagged on the held-out trip:",
            json.dumps(out["cv_measured_hvac_rain_unflagged"], indent=1),
        )
        print(f"end SOC, median |error|: {out['cv_soc_points_median_abs']:.2f} SOC points")
    out["seconds"] = time.perf_counter() - t0
    print(f"({out['seconds']:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
