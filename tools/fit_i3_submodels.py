"""Fit the BMW i3 (60 Ah) battery, auxiliary and HVAC sub-models to the measured trips.

Data: the 20 bundled TUM trips in ``cycles/measured/tum_i3/`` (1 Hz, current and
power positive on discharge; see the README there). Every sub-model here needs
no drive simulation: it is fitted straight from logged signals, and each is
judged by leave-one-trip-out (LOO) cross-validation -- refit without the trip,
predict the trip -- because evsim's accuracy is later measured on other trips
of the same car. Nothing is tuned per trip.

Sub-models (the simulator's parameter forms; docs/bmw_i3.md has the detail):

1. ``battery.ocv_table`` and ``battery.resistance_table``: the Rint relation
   U = OCV(soc) - R(T) I  [V, A], OCV piecewise linear in soc, with
   R(T) = R_ref exp(E (1/T - 1/T_ref)) (Arrhenius, T in K), fitted jointly by
   least squares on quasi-steady samples (current changed < 10 A over the
   preceding 5 s); E by a 1-D bounded search, OCV knots and R_ref linear.
2. ``battery.charge_limit``: the envelope of the charge power seen vs
   battery temperature and SOC (the data's ceiling), min of the two.
3. ``auxiliary.power_w``: median over trips of the standstill pack power minus
   heater minus air conditioning.
4. ``auxiliary.hvac_model``: heating and cooling ramps in ambient temperature,
   fitted to trip-mean heater / air-conditioning power.
5. ``battery.capacity_ah``: Ah per 100 % BMS SOC from integrated current.

Run: ``python tools/fit_i3_submodels.py [--toml FILE]`` (numpy, scipy, polars).
Deterministic, a few seconds.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from scipy.optimize import minimize_scalar

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "cycles" / "measured" / "tum_i3"
KELVIN = 273.15
N_CELLS = 96  # README: 96 NMC cells in series
T_REF_C = 25.0  # Arrhenius reference temperature [°C]
STEADY_WINDOW_S = 5  # quasi-static filter: look-back window [s]
STEADY_DI_A = 10.0  # ... largest current change allowed over it [A]
STANDSTILL_MIN_S = 5  # standstill: speed 0 for at least this long [s]
OCV_KNOTS = np.array([0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])  # data span 0.336-0.885
OCV_SMOOTH = 2.0  # second-difference penalty on OCV knots [V per unit soc^2 step]
# Typical NMC per-cell OCV (not measured on this car): the shape used to
# extend the fitted table to soc 0 and 1, anchored at the fitted end knots.
# Values follow common NMC/graphite OCV curves (~3.5 V at 10 %, ~4.15 V at 100 %).
NMC_CELL_OCV = {0.0: 3.30, 0.1: 3.50, 0.2: 3.58, 0.3: 3.62, 0.9: 4.05, 1.0: 4.15}
SOC_R_REF = 0.6  # centre of the optional linear SOC term of R
SOC_R_MIN_GAIN_V = 0.05  # keep the SOC term only if it cuts LOO RMS by more than this [V]
R_TEMPS_C = [-10.0, 0.0, 10.0, 20.0, 30.0, 40.0]
RECUP_WARM_W = 50_000.0  # i3 60 Ah published peak recuperation ~50 kW (press); data max 51.2 kW
HEATER_TRUST_FRAC = 0.90  # summer trip's heater trusted if heater+aircon <= pack power ...
HEATER_TRUST_TOL_W = 200.0  # ... (+ this tolerance) on this fraction of standstill samples
AUX_MIN_STANDSTILL_S = 30  # a trip's standstill median needs this many samples [s]
AUX_LAD_ITERATIONS = 200  # reweighting steps of the base load's median regression
SOC_BAD = {"TripB02": "Ah/SOC inconsistent (~80 Ah per 100 %)", "TripB34": "SOC mostly missing"}


@dataclass(frozen=True)
class Trip:
    """One logged trip as float arrays (SI except where the column says)."""

    name: str
    season: str
    t: np.ndarray  # [s]
    v: np.ndarray  # speed [m/s]
    u: np.ndarray  # pack voltage [V]
    i: np.ndarray  # pack current [A], + discharge
    p: np.ndarray  # mean pack power [W], + discharge
    soc: np.ndarray  # BMS soc [-] (NaN where missing)
    soc_disp: np.ndarray  # displayed soc [-]
    tb: np.ndarray  # battery temperature [°C]
    ta: np.ndarray  # ambient temperature [°C]
    heat: np.ndarray  # heater power [W]
    ac: np.ndarray  # aircon power [W]
    energy_wh: float  # trips.csv energy_wh_measured
    heating_wh: float
    aircon_wh: float
    duration_s: float

    @property
    def standstill(self) -> np.ndarray:
        """Speed 0 for at least STANDSTILL_MIN_S consecutive samples (this one included)."""
        return _run_length(self.v == 0.0) >= STANDSTILL_MIN_S

    @property
    def steady(self) -> np.ndarray:
        """Current range over the last STEADY_WINDOW_S seconds below STEADY_DI_A, and data present."""
        w = STEADY_WINDOW_S + 1
        ok = np.zeros(len(self.i), dtype=bool)
        if len(self.i) >= w:
            win = np.lib.stride_tricks.sliding_window_view(self.i, w)
            ok[w - 1 :] = win.max(axis=1) - win.min(axis=1) < STEADY_DI_A
        return ok & np.isfinite(self.soc) & np.isfinite(self.u) & np.isfinite(self.tb)

    @property
    def heater_trusted(self) -> bool:
        if self.season != "summer":
            return True
        s = self.standstill
        if not s.any():
            return False
        consistent = self.heat[s] + self.ac[s] <= self.p[s] + HEATER_TRUST_TOL_W
        return float(consistent.mean()) >= HEATER_TRUST_FRAC


def _run_length(flag: np.ndarray) -> np.ndarray:
    """Length of the run of True ending at each sample (0 where False)."""
    idx = np.arange(len(flag))
    last_false = np.maximum.accumulate(np.where(flag, -1, idx))
    return np.where(flag, idx - last_false, 0)


def _col(d: pl.DataFrame, name: str) -> np.ndarray:
    return d[name].cast(pl.Float64).to_numpy().astype(float)


def load_trips(folder: Path = DATA) -> list[Trip]:
    """Read trips.csv and every trips/<trip>.csv (all columns as Float64)."""
    meta = pl.read_csv(folder / "trips.csv", infer_schema=False)
    trips = []
    for row in meta.iter_rows(named=True):
        d = pl.read_csv(folder / "trips" / f"{row['trip']}.csv", infer_schema=False)
        d = d.with_columns(pl.all().cast(pl.Float64))
        trips.append(
            Trip(
                name=row["trip"],
                season=row["season"],
                t=_col(d, "time_s"),
                v=_col(d, "speed_kmh") / 3.6,
                u=_col(d, "battery_voltage_v"),
                i=_col(d, "battery_current_a"),
                p=_col(d, "battery_power_mean_w"),
                soc=_col(d, "soc_pct") / 100.0,
                soc_disp=_col(d, "displayed_soc_pct") / 100.0,
                tb=_col(d, "battery_temperature_c"),
                ta=_col(d, "ambient_temperature_c"),
                heat=np.nan_to_num(_col(d, "heating_power_w")),
                ac=np.nan_to_num(_col(d, "aircon_power_w")),
                energy_wh=float(row["energy_wh_measured"]),
                heating_wh=float(row["heating_wh"]),
                aircon_wh=float(row["aircon_wh"]),
                duration_s=float(row["duration_s"]),
            )
        )
    return trips


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# ---------------------------------------------------------------- OCV + R(T)


def hat_basis(soc: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation matrix B (n x k): OCV(soc) = B @ ocv_knots, clamped."""
    s = np.clip(soc, knots[0], knots[-1])
    j = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
    w = (s - knots[j]) / (knots[j + 1] - knots[j])
    b = np.zeros((len(s), len(knots)))
    b[np.arange(len(s)), j] = 1.0 - w
    b[np.arange(len(s)), j + 1] = w
    return b


def arrhenius(temp_c: np.ndarray, activation_k: float) -> np.ndarray:
    """exp(E (1/T - 1/T_ref)) with T in kelvin, E in kelvin (E = Ea/R_gas)."""
    return np.exp(activation_k * (1.0 / (temp_c + KELVIN) - 1.0 / (T_REF_C + KELVIN)))


def fit_rint(
    soc: np.ndarray,
    temp_c: np.ndarray,
    current_a: np.ndarray,
    voltage_v: np.ndarray,
    knots: np.ndarray = OCV_KNOTS,
    smooth: float = OCV_SMOOTH,
    soc_slope: bool = False,
) -> tuple[np.ndarray, float, float, float]:
    """Least squares of U = B(soc) ocv - (R_ref + R_soc (soc - 0.6)) f(T; E) I.

    Returns (ocv_knots [V], R_ref [ohm], E [K], R_soc [ohm per unit soc];
    R_soc = 0 unless ``soc_slope``). For a given E the model is linear in the
    rest; E is found by a bounded scalar search on the residual. A
    second-difference penalty keeps knots with little data on a smooth curve.
    """
    b = hat_basis(soc, knots)
    k = len(knots)
    nx = k + 1 + int(soc_slope)
    d2 = np.zeros((k - 2, nx))
    for r in range(k - 2):
        d2[r, r : r + 3] = [smooth, -2.0 * smooth, smooth]
    scale = np.sqrt(len(soc))  # penalty comparable to a per-sample residual

    def solve(e: float) -> tuple[np.ndarray, float]:
        fi = (arrhenius(temp_c, e) * current_a)[:, None]
        cols = [b, -fi, -fi * (soc[:, None] - SOC_R_REF)] if soc_slope else [b, -fi]
        a = np.hstack(cols)
        pen = d2 * scale
        x = np.linalg.solve(a.T @ a + pen.T @ pen, a.T @ voltage_v)  # normal equations
        res = a @ x - voltage_v
        return x, float(np.sum(res**2))

    best = minimize_scalar(lambda e: solve(e)[1], bounds=(0.0, 8000.0), method="bounded")
    x, _ = solve(float(best.x))
    return x[:k], float(x[k]), float(best.x), float(x[k + 1]) if soc_slope else 0.0


def predict_voltage(soc, temp_c, current_a, ocv_knots, r_ref, e, r_soc=0.0, knots=OCV_KNOTS):
    """U = OCV(soc) - (R_ref + R_soc (soc - 0.6)) f(T; E) I  [V]."""
    r = r_ref + r_soc * (soc - SOC_R_REF)
    return hat_basis(soc, knots) @ ocv_knots - r * arrhenius(temp_c, e) * current_a


def extend_ocv(knots: np.ndarray, ocv_v: np.ndarray) -> tuple[list[float], list[float]]:
    """Add soc 0, 0.1, 0.2 and 1.0 with the typical NMC per-cell shape (x96), anchored at the end knots."""
    lo, hi = knots[0], knots[-1]
    soc = [0.0, 0.1, 0.2, *knots.tolist(), 1.0]
    low = [
        ocv_v[0] + N_CELLS * (NMC_CELL_OCV[s] - NMC_CELL_OCV[round(lo, 1)]) for s in (0.0, 0.1, 0.2)
    ]
    top = ocv_v[-1] + N_CELLS * (NMC_CELL_OCV[1.0] - NMC_CELL_OCV[round(hi, 1)])
    return soc, [*low, *ocv_v.tolist(), top]


def rint_loo(use: list[Trip], sel: dict, soc_slope: bool) -> list[tuple]:
    """Leave one trip out: refit on the others, score the held-out trip."""

    def stack(ts):
        return [
            np.concatenate([getattr(t, f)[sel[t.name]] for t in ts])
            for f in ("soc", "tb", "i", "u")
        ]

    rows = []
    for t in use:
        o, r, ee, rs = fit_rint(*stack([x for x in use if x is not t]), soc_slope=soc_slope)
        m = np.isfinite(t.soc) & np.isfinite(t.u)
        u_pred = predict_voltage(t.soc[m], t.tb[m], t.i[m], o, r, ee, rs)
        err_all = t.u[m] - u_pred
        s = sel[t.name]
        err_st = t.u[s] - predict_voltage(t.soc[s], t.tb[s], t.i[s], o, r, ee, rs)
        # energy check: pack energy from measured current x predicted voltage vs measured U*I
        e_err = float(np.sum(err_all * -t.i[m]) / 3600.0)
        rows.append(
            (t.name, rms(err_st), rms(err_all), float(np.mean(err_all)), e_err, t.energy_wh, r, ee)
        )
    return rows


def rint_section(trips: list[Trip]) -> dict:
    use = [t for t in trips if t.name not in SOC_BAD]
    sel = {t.name: t.steady for t in use}
    soc, tb, cur, u = (
        np.concatenate([getattr(t, f)[sel[t.name]] for t in use]) for f in ("soc", "tb", "i", "u")
    )
    ocv, r_ref, e, _ = fit_rint(soc, tb, cur, u)
    train = u - predict_voltage(soc, tb, cur, ocv, r_ref, e)
    cv_rows = rint_loo(use, sel, soc_slope=False)
    # does a linear SOC term in R generalise? compare LOO RMS on steady samples
    _, r2, e2, rs2 = fit_rint(soc, tb, cur, u, soc_slope=True)
    cv_soc = rint_loo(use, sel, soc_slope=True)
    soc_gain = rms(np.array([c[1] for c in cv_rows])) - rms(np.array([c[1] for c in cv_soc]))
    soc_tab, ocv_tab = extend_ocv(OCV_KNOTS, ocv)
    r_tab = [float(r_ref * arrhenius(np.array([tc]), e)[0]) for tc in R_TEMPS_C]
    return {
        "ocv_knots": ocv,
        "r_ref": r_ref,
        "e": e,
        "n": len(u),
        "train_rms_steady": rms(train),
        "cv": cv_rows,
        "soc_model": (r2, e2, rs2, soc_gain, rms(np.array([c[1] for c in cv_soc]))),
        "ocv_table": {"soc": soc_tab, "ocv_v": ocv_tab},
        "resistance_table": {
            "soc": [0.0, 1.0],
            "temperature_c": R_TEMPS_C,
            "resistance_ohm": [r_tab, r_tab],
        },
    }


# ---------------------------------------------------------------- recuperation limit

RECUP_T_KNOTS = np.arange(4.0, 17.0)  # integer battery temperatures fitted for the cold ramp [°C]
RECUP_SOC_BINS = [(0.70, 0.75), (0.75, 0.80), (0.80, 0.85), (0.85, 0.90)]
RECUP_TOL_W = (
    500.0  # a sample may exceed the fitted ceiling by this much (1 Hz mean power noise) [W]
)
RECUP_WARM_C = 12.0  # SOC ceiling taken from samples at and above this battery temperature [°C]


def fit_recup_ramp(temp_c: np.ndarray, max_w: np.ndarray, cap_w: float = RECUP_WARM_W):
    """(T0, T1) of the lowest ramp P = cap clip((T - T0)/(T1 - T0), 0, 1) above every maximum.

    A 2-parameter, physically shaped ceiling (BMS charge limits rise with cell
    temperature). The per-degree maxima are lower bounds of the true limit
    (a driver need not brake hard at every temperature), so the ramp is the
    smallest one (least summed ceiling over the data's degrees) that no
    observed sample exceeds (tolerance RECUP_TOL_W). Grid search in 0.05 K steps.
    """
    t0 = np.arange(-5.0, 12.0, 0.05)[:, None, None]
    t1 = np.arange(0.0, 20.0, 0.05)[None, :, None]
    span = np.where(t1 > t0, t1 - t0, np.nan)
    pred = cap_w * np.clip((temp_c[None, None, :] - t0) / span, 0.0, 1.0)
    feasible = np.all(pred >= np.minimum(max_w, cap_w) - RECUP_TOL_W, axis=2) & np.isfinite(
        span[..., 0]
    )
    cost = np.where(feasible, np.nansum(pred, axis=2), np.inf)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return float(t0[i, 0, 0]), float(t1[0, j, 0])


def recup_envelope(trips: list[Trip]) -> tuple[np.ndarray, tuple[float, float], list[float]]:
    """Charge-power ceilings seen in the data: per integer battery temperature, the ramp, per SOC bin.

    Temperature: the largest charge power (-P) at each integer battery
    temperature, and the ramp fitted to those maxima. SOC: the largest charge
    power in each SOC bin on samples at or above RECUP_WARM_C (so the cold
    ceiling does not mask it), made non-increasing in soc and capped.
    """
    chg = np.concatenate([-t.p for t in trips])
    tb = np.concatenate([t.tb for t in trips])
    soc = np.concatenate([t.soc for t in trips])
    by_t = []
    for tk in RECUP_T_KNOTS:
        m = np.round(tb) == tk
        by_t.append(float(max(chg[m].max(), 0.0)) if m.any() else np.nan)
    by_t = np.array(by_t)
    ok = np.isfinite(by_t)
    ramp = fit_recup_ramp(RECUP_T_KNOTS[ok], by_t[ok])
    warm = tb >= RECUP_WARM_C
    by_s = []
    for lo, hi in RECUP_SOC_BINS:
        m = warm & (soc >= lo) & (soc < hi)
        by_s.append(float(chg[m].max()) if m.any() else RECUP_WARM_W)
    env_s = np.minimum.accumulate(np.fmin(by_s, RECUP_WARM_W))
    return by_t, ramp, env_s.tolist()


def recup_table(by_t: np.ndarray, ramp: tuple[float, float], env_s: list[float]) -> dict:
    """Tabulate min(temperature ramp, SOC ceiling) on soc x temperature knots."""
    t0, t1 = ramp
    socs = [0.0] + [0.5 * (lo + hi) for lo, hi in RECUP_SOC_BINS] + [1.0]
    p_s = [RECUP_WARM_W, *env_s, 0.0]  # full pack accepts no charge (assumed, not measured)
    # knots where the ramp meets each SOC ceiling, so min() is exact under linear interpolation
    cross = [t0 + (t1 - t0) * ps / RECUP_WARM_W for ps in p_s if 0.0 < ps < RECUP_WARM_W]
    temps = sorted({-10.0, round(t0, 2), round(t1, 2), 40.0, *(round(c, 2) for c in cross)})
    tt = np.array(temps)
    p_t = RECUP_WARM_W * np.clip((tt - t0) / (t1 - t0), 0.0, 1.0)  # below 4 °C not measured
    grid = [[float(min(ps, pt)) for pt in p_t] for ps in p_s]
    return {"soc": socs, "temperature_c": temps, "max_charge_power_w": grid}


def recup_limit_w(table: dict, soc: np.ndarray, temp_c: np.ndarray) -> np.ndarray:
    """Bilinear, clamped lookup of the recuperation table."""
    from scipy.interpolate import RegularGridInterpolator

    s = np.asarray(table["soc"])
    tt = np.asarray(table["temperature_c"])
    f = RegularGridInterpolator((s, tt), np.asarray(table["max_charge_power_w"]))
    return f(np.c_[np.clip(soc, s[0], s[-1]), np.clip(temp_c, tt[0], tt[-1])])


def recup_section(trips: list[Trip]) -> dict:
    use = [t for t in trips if np.isfinite(t.soc).mean() > 0.5]
    by_t, ramp, env_s = recup_envelope(use)
    table = recup_table(by_t, ramp, env_s)
    cv = []
    ramps = []
    for t in use:
        env = recup_envelope([x for x in use if x is not t])
        tab = recup_table(*env)
        ramps.append(env[1])
        m = np.isfinite(t.soc)
        lim = recup_limit_w(tab, t.soc[m], t.tb[m])
        chg = np.maximum(-t.p[m], 0.0)
        excess_wh = float(np.maximum(chg - lim, 0.0).sum() / 3600.0)
        regen_wh = float(chg.sum() / 3600.0)
        cv.append((t.name, float(np.mean(chg > lim + 1.0)), excess_wh, regen_wh))
    return {
        "by_t": by_t,
        "ramp": ramp,
        "env_s": env_s,
        "table": table,
        "cv": cv,
        "ramps": np.array(ramps),
    }


# ---------------------------------------------------------------- auxiliary base load


def aux_rows(trips: list[Trip]) -> list[tuple[str, float, float, int]]:
    """(trip, median standstill pack power - heater - aircon [W], median standstill ambient [°C],
    standstill samples) of the trips with >= AUX_MIN_STANDSTILL_S standstill and a trusted heater."""
    rows = []
    for t in trips:
        s = t.standstill
        if s.sum() < AUX_MIN_STANDSTILL_S or not t.heater_trusted:
            continue
        base = float(np.median(t.p[s] - t.heat[s] - t.ac[s]))
        rows.append((t.name, base, float(np.median(t.ta[s])), int(s.sum())))
    return rows


def fit_base_load(
    base_w: np.ndarray, ambient_c: np.ndarray, threshold_c: float
) -> tuple[float, float]:
    """(b0 [W], b1 [W/K]) of base = b0 + b1 max(0, threshold_c - T_amb), by least absolute
    deviations (a median regression: one trip with an overstated heater signal, such as
    TripA18's 84 W, does not pull it), iteratively reweighted least squares; b1 >= 0."""
    x = np.column_stack([np.ones_like(ambient_c), np.maximum(0.0, threshold_c - ambient_c)])
    w = np.ones_like(base_w)
    c = np.array([float(np.median(base_w)), 0.0])
    for _ in range(AUX_LAD_ITERATIONS):
        c, *_ = np.linalg.lstsq(x * w[:, None], base_w * w, rcond=None)
        w = 1.0 / np.sqrt(np.maximum(np.abs(base_w - x @ c), 1.0))  # |r|^-1/2 weights: L1
    if c[1] < 0.0:  # a base load that falls in the cold: no cold term, the median
        return float(np.median(base_w)), 0.0
    return float(c[0]), float(c[1])


def aux_section(trips: list[Trip], threshold_c: float) -> dict:
    """Base load and its growth below ``threshold_c`` (the HVAC model's heating threshold)."""
    rows = aux_rows(trips)
    base_w = np.array([r[1] for r in rows])
    amb = np.array([r[2] for r in rows])
    b0, b1 = fit_base_load(base_w, amb, threshold_c)
    cv, cv_const = [], []
    for k, (name, own, ta, n) in enumerate(rows):
        keep = np.arange(len(rows)) != k
        c0, c1 = fit_base_load(base_w[keep], amb[keep], threshold_c)
        t = next(x for x in trips if x.name == name)
        s = t.standstill
        hvac, pack = np.median(t.heat[s] + t.ac[s]), np.median(t.p[s])
        pred = c0 + c1 * max(0.0, threshold_c - ta)
        cv.append((name, n, own, pred, float(pred + hvac - pack)))
        # the constant base load (the median over the other trips), for comparison
        cv_const.append(float(np.median(base_w[keep]) + hvac - pack))
    return {
        "base": b0,
        "cold_w_per_k": b1,
        "cold_threshold_c": threshold_c,
        "median": float(np.median(base_w)),
        "rows": [(r[0], r[1], r[3], r[2]) for r in rows],
        "cv": cv,
        "cv_const": cv_const,
    }


# ---------------------------------------------------------------- HVAC from ambient


def ramp_w(ta: np.ndarray, w_per_k: float, threshold_c: float, max_w: float, heating: bool):
    dt = threshold_c - ta if heating else ta - threshold_c
    return np.minimum(max_w, w_per_k * np.maximum(0.0, dt))


def fit_ramp(
    ambients: list[np.ndarray], means_w: np.ndarray, max_w: float, heating: bool
) -> tuple[float, float]:
    """(w_per_k, threshold_c) minimising the squared trip-mean error.

    Grid over the threshold (0.25 K steps, -5..35 °C); for each, the slope is
    the linear least-squares one ignoring the cap, then the capped model is
    scored. Trip means by np.add.reduceat over the concatenated samples.
    """
    amb = np.concatenate(ambients)
    starts = np.cumsum([0] + [len(a) for a in ambients[:-1]])
    n = np.array([len(a) for a in ambients], dtype=float)
    th = np.arange(-5.0, 35.01, 0.25)[:, None]
    d = np.maximum(0.0, (th - amb) if heating else (amb - th))  # (thresholds, samples)
    x = np.add.reduceat(d, starts, axis=1) / n  # trip-mean driving difference [K]
    xx = np.einsum("ij,ij->i", x, x)
    k = np.maximum(np.where(xx > 0, x @ means_w / np.where(xx > 0, xx, 1.0), 0.0), 0.0)
    pred = np.add.reduceat(np.minimum(max_w, k[:, None] * d), starts, axis=1) / n
    sse = np.sum((pred - means_w) ** 2, axis=1)
    j = int(np.argmin(sse))
    return float(k[j]), float(th[j, 0])


def hvac_section(trips: list[Trip]) -> dict:
    heat_trips = [t for t in trips if t.heater_trusted]
    # heater ceiling: median over winter trips of each trip's largest heater sample
    # (robust to TripB02's 40 kW spike; the other winter trips peak at 6.9-7.0 kW)
    heat_max = float(np.median([t.heat.max() for t in trips if t.season == "winter"]))
    ac_all = np.concatenate([t.ac for t in trips])
    ac_max = float(np.percentile(ac_all[ac_all > 0], 99.5))

    def fit(h_trips, c_trips):
        kh, th = fit_ramp(
            [t.ta for t in h_trips], np.array([t.heat.mean() for t in h_trips]), heat_max, True
        )
        kc, tc = fit_ramp(
            [t.ta for t in c_trips], np.array([t.ac.mean() for t in c_trips]), ac_max, False
        )
        return kh, th, kc, tc

    def predict(t, p):
        kh, th, kc, tc = p
        return ramp_w(t.ta, kh, th, heat_max, True) + ramp_w(t.ta, kc, tc, ac_max, False)

    params = fit(heat_trips, trips)
    train = [float(predict(t, params).mean() - (t.heat + t.ac).mean()) for t in heat_trips]
    cv = []
    for t in heat_trips:
        p = fit([x for x in heat_trips if x is not t], [x for x in trips if x is not t])
        pred_mean = float(predict(t, p).mean())
        meas_mean = float((t.heat + t.ac).mean())
        pred_wh = float(predict(t, p).sum() / 3600.0)
        meas_wh = float((t.heat + t.ac).sum() / 3600.0)
        cv.append(
            (t.name, float(t.ta.mean()), meas_mean, pred_mean, pred_wh - meas_wh, t.energy_wh)
        )
    return {
        "heating_w_per_k": params[0],
        "heating_threshold_c": params[1],
        "heating_max_w": heat_max,
        "cooling_w_per_k": params[2],
        "cooling_threshold_c": params[3],
        "cooling_max_w": ac_max,
        "train": train,
        "cv": cv,
        "untrusted": [t.name for t in trips if not t.heater_trusted],
    }


# ---------------------------------------------------------------- capacity


def capacity_section(trips: list[Trip]) -> dict:
    rows = []
    for t in trips:
        m = np.isfinite(t.soc)
        if m.mean() < 0.5:
            rows.append((t.name, np.nan, "SOC mostly missing"))
            continue
        k0, k1 = np.flatnonzero(m)[[0, -1]]
        ah = float(np.sum(t.i[k0:k1]) / 3600.0)  # 1 Hz rectangle sum [Ah]
        rows.append((t.name, ah / (t.soc[k0] - t.soc[k1]), SOC_BAD.get(t.name, "")))
    good = [r[1] for r in rows if r[0] not in SOC_BAD and np.isfinite(r[1])]
    cap = float(np.median(good))
    cv = [abs(v - float(np.median(good[:k] + good[k + 1 :]))) / v for k, v in enumerate(good)]
    soc = np.concatenate([t.soc for t in trips])
    disp = np.concatenate([t.soc_disp for t in trips])
    m = np.isfinite(soc) & np.isfinite(disp)
    slope, icpt = np.polyfit(soc[m], disp[m], 1)
    return {"rows": rows, "capacity_ah": cap, "cv_rel": cv, "disp": (float(slope), float(icpt))}


# ---------------------------------------------------------------- output


def fmt_list(x, nd=1) -> str:
    return "[" + ", ".join(f"{v:.{nd}f}" for v in x) + "]"


def report(trips: list[Trip]) -> dict:
    out = {}
    r = rint_section(trips)
    out["rint"] = r
    print("== 1-2. OCV(soc) and R(T): U = OCV(soc) - R_ref exp(E(1/T - 1/T_ref)) I")
    print(
        f"  quasi-steady samples: {r['n']} (|dI| < {STEADY_DI_A} A over {STEADY_WINDOW_S} s; B02, B34 excluded)"
    )
    print(f"  OCV knots soc {fmt_list(OCV_KNOTS, 2)}: {fmt_list(r['ocv_knots'], 2)} V")
    print(f"  per cell: {fmt_list(r['ocv_knots'] / N_CELLS, 3)} V")
    print(f"  R_ref({T_REF_C:.0f} °C) = {r['r_ref'] * 1e3:.1f} mOhm, E = {r['e']:.0f} K")
    print(
        f"  R at {R_TEMPS_C} °C: {fmt_list(np.array(r['resistance_table']['resistance_ohm'][0]) * 1e3)} mOhm"
    )
    print(f"  training RMS voltage error (steady samples): {r['train_rms_steady']:.2f} V")
    print(
        "  LOO: trip, RMS err steady [V], RMS err all [V], mean err [V], energy err [Wh] (% of trip), R_ref [mOhm], E [K]"
    )
    for name, a, b, c, d, et, rr, ee in r["cv"]:
        print(
            f"    {name}: {a:.2f} {b:.2f} {c:+.2f} {d:+.1f} ({100 * d / et:+.2f} %) {rr * 1e3:.1f} {ee:.0f}"
        )
    cva = np.array([row[1:6] for row in r["cv"]])
    print(
        f"  LOO pooled: RMS steady {rms(cva[:, 0]):.2f} V, RMS all {rms(cva[:, 1]):.2f} V, "
        f"|mean| max {np.abs(cva[:, 2]).max():.2f} V, energy RMS {rms(100 * cva[:, 3] / cva[:, 4]):.2f} % of trip"
    )
    r2, e2, rs2, gain, cv2 = r["soc_model"]
    print(
        f"  with R linear in soc: R_ref {r2 * 1e3:.1f} mOhm, E {e2:.0f} K, dR/dsoc {rs2 * 1e3:+.1f} mOhm; "
        f"LOO RMS steady {cv2:.3f} V (gain {gain * 1e3:+.0f} mV) -> "
        + ("kept" if gain > SOC_R_MIN_GAIN_V else "not kept: same R on both soc knots")
    )
    print(f"  ocv_table soc {fmt_list(r['ocv_table']['soc'], 2)}")
    print(f"  ocv_table ocv_v {fmt_list(r['ocv_table']['ocv_v'], 1)}")

    rc = recup_section(trips)
    out["recup"] = rc
    print("\n== 3. Recuperation limit (envelope of charge power)")
    print(
        f"  max charge power by battery temperature {RECUP_T_KNOTS.tolist()} °C: {fmt_list(rc['by_t'] / 1e3)} kW"
    )
    print(
        f"  lowest ramp above them: 0 kW at T0 = {rc['ramp'][0]:.2f} °C rising to {RECUP_WARM_W / 1e3:.0f} kW "
        f"at T1 = {rc['ramp'][1]:.2f} °C"
    )
    print(
        f"  warm (>= {RECUP_WARM_C} °C) by soc bins {RECUP_SOC_BINS}: {fmt_list(np.array(rc['env_s']) / 1e3)} kW"
    )
    rr = rc["ramps"]
    print(
        f"  LOO folds: T0 {rr[:, 0].min():.2f}-{rr[:, 0].max():.2f} °C, T1 {rr[:, 1].min():.2f}-{rr[:, 1].max():.2f} °C"
    )
    print(
        "  LOO: trip, fraction of samples above limit, energy above limit [Wh], regen energy [Wh]"
    )
    for name, f, ex, rg in rc["cv"]:
        print(f"    {name}: {f:.4f} {ex:.1f} {rg:.0f}")
    tot_ex = sum(x[2] for x in rc["cv"])
    tot_rg = sum(x[3] for x in rc["cv"])
    print(
        f"  LOO pooled: {tot_ex:.1f} Wh above limit of {tot_rg:.0f} Wh regen ({100 * tot_ex / tot_rg:.2f} %)"
    )

    h = hvac_section(trips)
    out["hvac"] = h
    print("\n== 5. HVAC from ambient")
    print(
        f"  heater untrusted (summer, heater+aircon > pack power at standstill): {h['untrusted']}"
    )
    for k in (
        "heating_w_per_k",
        "heating_threshold_c",
        "heating_max_w",
        "cooling_w_per_k",
        "cooling_threshold_c",
        "cooling_max_w",
    ):
        print(f"  {k} = {h[k]:.1f}")
    print(f"  training RMS trip-mean error: {rms(np.array(h['train'])):.0f} W")
    print(
        "  LOO: trip, ambient mean [°C], measured mean [W], predicted [W], energy err [Wh], trip energy [Wh]"
    )
    for name, ta, mm, pm, ew, et in h["cv"]:
        print(f"    {name}: {ta:.1f} {mm:.0f} {pm:.0f} {ew:+.0f} ({100 * ew / et:+.1f} % of trip)")
    cv = np.array([c[2:] for c in h["cv"]])
    print(
        f"  LOO pooled: RMS trip-mean {rms(cv[:, 1] - cv[:, 0]):.0f} W, RMS energy {rms(cv[:, 2]):.0f} Wh, "
        f"RMS {rms(100 * cv[:, 2] / cv[:, 3]):.1f} % of trip energy"
    )

    a = aux_section(trips, h["heating_threshold_c"])
    out["aux"] = a
    print(
        "\n== 4. Base auxiliary load: median standstill (P - heater - aircon) = "
        "b0 + b1 max(0, T_th - T_amb), T_th = the heating threshold (section 5)"
    )
    for name, v, n, ta in a["rows"]:
        print(f"    {name}: {v:.0f} W ({n} s, ambient {ta:.1f} °C)")
    print(
        f"  median regression: b0 = {a['base']:.1f} W, b1 = {a['cold_w_per_k']:.2f} W/K below "
        f"{a['cold_threshold_c']:.2f} °C (constant: the median {a['median']:.0f} W)"
    )
    errs = np.array([c[4] for c in a["cv"]])
    const = np.array(a["cv_const"])
    print(
        f"  LOO standstill-power error: RMS {rms(errs):.0f} W, median |err| {np.median(np.abs(errs)):.0f} W "
        f"(constant median base load: RMS {rms(const):.0f} W, median |err| {np.median(np.abs(const)):.0f} W)"
    )

    c = capacity_section(trips)
    out["cap"] = c
    print("\n== 6. Capacity: Ah per 100 % BMS soc")
    for name, v, note in c["rows"]:
        print(f"    {name}: {v:.2f} Ah {note}")
    print(
        f"  pooled median (B02, B34 excluded): {c['capacity_ah']:.2f} Ah; LOO relative error RMS {100 * rms(np.array(c['cv_rel'])):.2f} %"
    )
    print(
        f"  displayed soc = {c['disp'][0]:.3f} soc + {c['disp'][1]:.3f} (linear fit, clipped 0..1)"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--toml", type=Path, help="write the vehicle-file fragment here")
    ap.add_argument("--plots", type=Path, help="write PNG figures of the fits into this folder")
    args = ap.parse_args(argv)
    trips = load_trips()
    out = report(trips)
    if args.toml:
        args.toml.write_text(toml_fragment(out), encoding="utf-8")
        print(f"\nwrote {args.toml}")
    if args.plots:
        for path in plot_fits(trips, out, args.plots):
            print(f"wrote {path}")
    return 0


def plot_fits(trips: list[Trip], out: dict, folder: Path) -> list[Path]:
    """Three figures: OCV table over steady samples, recuperation ceiling, HVAC trip means."""
    import matplotlib  # plotting only here (lazy: the fits need no matplotlib)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    r, rc, h = out["rint"], out["recup"], out["hvac"]
    paths = []

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for t in trips:
        if t.name in SOC_BAD:
            continue
        s = t.steady
        u0 = t.u[s] + r["r_ref"] * arrhenius(t.tb[s], r["e"]) * t.i[s]  # U + R I: OCV estimate
        ax.plot(t.soc[s], u0, ".", ms=1.5, alpha=0.4, color="C0" if t.season == "summer" else "C1")
    ax.plot(r["ocv_table"]["soc"], r["ocv_table"]["ocv_v"], "k-o", ms=3, label="ocv_table")
    ax.axvspan(0.0, 0.3, color="0.9", label="extension (not measured)")
    ax.axvspan(0.9, 1.0, color="0.9")
    ax.set(
        xlabel="BMS soc [-]",
        ylabel="U + R(T) I [V]",
        title="OCV: steady samples (blue summer, orange winter)",
    )
    ax.legend(loc="lower right")
    paths.append(folder / "i3_ocv.png")

    fig2, ax2 = plt.subplots(figsize=(6.4, 4.0))
    chg = np.concatenate([-t.p for t in trips])
    tb = np.concatenate([t.tb for t in trips]) + 0.3 * (np.arange(len(chg)) % 7 - 3) / 3.0  # jitter
    ax2.plot(tb, chg / 1e3, ".", ms=1.0, alpha=0.3, color="C0")
    tt = np.linspace(-2.0, 30.0, 200)
    t0, t1 = rc["ramp"]
    ax2.plot(
        tt,
        RECUP_WARM_W / 1e3 * np.clip((tt - t0) / (t1 - t0), 0, 1),
        "k-",
        label="temperature ramp",
    )
    ax2.plot(RECUP_T_KNOTS, rc["by_t"] / 1e3, "rs", ms=4, label="max per degree")
    ax2.set(xlabel="battery temperature [°C] (jittered)", ylabel="charge power [kW]", ylim=(0, 55))
    ax2.legend(loc="lower right")
    paths.append(folder / "i3_recuperation.png")

    fig3, ax3 = plt.subplots(figsize=(6.4, 4.0))
    p = (
        h["heating_w_per_k"],
        h["heating_threshold_c"],
        h["cooling_w_per_k"],
        h["cooling_threshold_c"],
    )
    ta = np.linspace(-5.0, 32.0, 200)
    model = ramp_w(ta, p[0], p[1], h["heating_max_w"], True) + ramp_w(
        ta, p[2], p[3], h["cooling_max_w"], False
    )
    ax3.plot(ta, model / 1e3, "k-", label="hvac_model")
    for t in trips:
        style = "o" if t.heater_trusted else "x"
        ax3.plot(
            t.ta.mean(),
            (t.heat + t.ac).mean() / 1e3,
            style,
            color="C1" if t.season == "winter" else "C0",
        )
    ax3.set(
        xlabel="ambient temperature (trip mean) [°C]",
        ylabel="heater + aircon, trip mean [kW]",
        title="o trusted, x untrusted summer heater (not fitted)",
    )
    ax3.legend()
    paths.append(folder / "i3_hvac.png")

    for f, path in zip((fig, fig2, fig3), paths, strict=True):
        f.tight_layout()
        f.savefig(path, dpi=110, metadata={"Software": None})
        plt.close(f)
    return paths


def _row(x, nd: int) -> str:
    return "[" + ", ".join(f"{v:.{nd}f}" for v in x) + "]"


def toml_fragment(out: dict) -> str:
    """The vehicle-file fragment: [battery], [auxiliary], [auxiliary.hvac_model], [sources]."""
    r, rc, a, h, c = out["rint"], out["recup"], out["aux"], out["hvac"], out["cap"]
    cva = np.array([row[1:6] for row in r["cv"]])
    cv_v = f"LOO RMS {rms(cva[:, 0]):.2f} V on held-out trips' steady samples, {rms(cva[:, 1]):.2f} V on all samples"
    cv_e = f"held-out trip pack-energy error RMS {rms(100 * cva[:, 3] / cva[:, 4]):.2f} %"
    rt, ot = r["resistance_table"], r["ocv_table"]
    recup = rc["table"]
    ex = sum(x[2] for x in rc["cv"])
    rg = sum(x[3] for x in rc["cv"])
    aux_err = np.array([x[4] for x in a["cv"]])
    hcv = np.array([x[2:] for x in h["cv"]])
    h_mean = rms(hcv[:, 1] - hcv[:, 0])
    h_wh = rms(hcv[:, 2])
    h_pct = rms(100 * hcv[:, 2] / hcv[:, 3])
    lines = [
        "# BMW i3 (60 Ah): battery, auxiliary and HVAC sub-models fitted to the 20 TUM trips",
        "# (cycles/measured/tum_i3, Steinstraeter et al. 2021) by tools/fit_i3_submodels.py;",
        "# docs/bmw_i3.md explains each fit. CV = leave-one-trip-out cross-validation",
        "# (refit without the trip, predict it). Fragment to merge into the i3 preset.",
        "# Generated file: rerun the tool rather than editing by hand.",
        "",
        "[battery]",
        f"capacity_ah = {c['capacity_ah']:.2f}  # median Ah per 100 % BMS soc over 18 trips "
        f"(integrated current / soc_pct change; B02, B34 excluded); LOO rel. error RMS {100 * rms(np.array(c['cv_rel'])):.2f} %",
        "",
        "[battery.ocv_table]  # U = OCV(soc) - R(soc, T) I, fitted jointly with resistance_table on quasi-steady samples",
        f"soc = {_row(ot['soc'], 2)}  # BMS soc fraction; knots 0.3-0.9 fitted, 0-0.2 and 1.0 extended (not measured)",
        f"ocv_v = {_row(ot['ocv_v'], 2)}  # pack [V] (96 cells); 0-0.2, 1.0: typical NMC cell shape x96 anchored at the fitted ends; {cv_v}",
        "",
        "[battery.resistance_table]  # R = R_ref exp(E (1/T - 1/T_ref)), tabulated; no SOC term (it did not lower the CV error)",
        f"soc = {_row(rt['soc'], 2)}  # same R on both knots",
        f"temperature_c = {_row(rt['temperature_c'], 1)}  # data spans 4-28 °C battery temperature; -10, 0, 30, 40 °C are Arrhenius extrapolation",
        "resistance_ohm = [",
        *[f"    {_row(row, 4)}," for row in rt["resistance_ohm"]],
        f"]  # R_ref = {r['r_ref'] * 1e3:.1f} mOhm at {T_REF_C:.0f} °C, E = {r['e']:.0f} K; {cv_v}; {cv_e}",
        "",
        "[battery.charge_limit]  # largest charge power the BMS allows: envelope of -battery_power_mean_w",
        f"soc = {_row(recup['soc'], 3)}  # warm-trip SOC bins 0.70-0.90 measured; 0 and 1.0 assumed",
        f"temperature_c = {_row(recup['temperature_c'], 2)}  # ramp 0 at T0 to 50 kW at T1, the lowest above every sample (4-28 °C data); below 4 °C not measured",
        "max_charge_power_w = [",
        *[f"    {_row(row, 1)}," for row in recup["max_charge_power_w"]],
        f"]  # min(temperature ramp, SOC ceiling); warm, mid-SOC 50 kW = published i3 value (data max 51.2 kW; not identified as a limit); "
        f"CV: {ex:.0f} Wh of {rg:.0f} Wh held-out regen above the limit ({100 * ex / rg:.2f} %)",
        "",
        "[auxiliary]",
        f"power_w = {a['base']:.1f}  # b0 of the median regression over {len(a['rows'])} trips (>= 30 s standstill, trusted heater) of the median standstill pack power - heater - aircon "
        f"= b0 + b1 max(0, T_th - T_amb); LOO error of a trip's standstill power: median |err| {np.median(np.abs(aux_err)):.0f} W, RMS {rms(aux_err):.0f} W",
        f"cold_w_per_k = {a['cold_w_per_k']:.2f}  # b1 of the same regression (unlogged seat, window, mirror heating, blower, lights)",
        f"cold_threshold_c = {a['cold_threshold_c']:.2f}  # T_th: the HVAC model's heating threshold (not fitted apart)",
        "",
        "[auxiliary.hvac_model]  # P = min(hmax, hk max(0, Th - T_amb)) + min(cmax, ck max(0, T_amb - Tc))",
        f"heating_w_per_k = {h['heating_w_per_k']:.1f}  # trip-mean heater power of 9 winter + {len(h['cv']) - 9} trusted summer trips",
        f"heating_threshold_c = {h['heating_threshold_c']:.2f}  # idem (grid 0.25 K)",
        f"heating_max_w = {h['heating_max_w']:.1f}  # median of the winter trips' peak heater power (hardware ceiling)",
        f"cooling_w_per_k = {h['cooling_w_per_k']:.1f}  # trip-mean aircon power of all 20 trips",
        f"cooling_threshold_c = {h['cooling_threshold_c']:.2f}  # idem (grid 0.25 K)",
        f"cooling_max_w = {h['cooling_max_w']:.1f}  # 99.5th percentile of aircon samples > 0 (compressor ceiling)",
        f"# HVAC CV (trusted-heater trips): trip-mean error RMS {h_mean:.0f} W; trip HVAC energy error RMS {h_wh:.0f} Wh = {h_pct:.1f} % of trip energy",
        "",
        "[sources]",
        '"battery.capacity_ah" = "TUM i3 trips: integrated current per BMS soc (tools/fit_i3_submodels.py)"',
        '"battery.ocv_table" = "TUM i3 trips, Rint fit 0.3-0.9; extension: typical NMC cell OCV (not measured)"',
        '"battery.resistance_table" = "TUM i3 trips, Arrhenius Rint fit at 4-28 °C (tools/fit_i3_submodels.py)"',
        '"battery.charge_limit" = "TUM i3 trips, charge-power envelope; warm 50 kW published i3 figure"',
        '"auxiliary.power_w" = "TUM i3 trips, standstill power minus HVAC, median regression on the ambient (tools/fit_i3_submodels.py)"',
        '"auxiliary.cold_w_per_k" = "TUM i3 trips, standstill power minus HVAC, median regression on the ambient (tools/fit_i3_submodels.py)"',
        '"auxiliary.cold_threshold_c" = "the HVAC model\'s heating threshold (TUM i3 trips, tools/fit_i3_submodels.py)"',
        '"auxiliary.hvac_model" = "TUM i3 trips, trip-mean heater/aircon vs ambient (tools/fit_i3_submodels.py)"',
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
