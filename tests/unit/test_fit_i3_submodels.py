"""Tests of tools/fit_i3_submodels.py: each fitting function recovers known parameters
from synthetic data, and the bundled fragment has the simulator's table shapes."""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("fit_i3", ROOT / "tools" / "fit_i3_submodels.py")
fit = importlib.util.module_from_spec(_spec)
sys.modules["fit_i3"] = fit  # dataclasses look their module up there
_spec.loader.exec_module(fit)

FRAGMENT = ROOT / "evsim" / "data" / "vehicles" / "parts" / "bmw_i3_60ah_submodels.toml"


def test_run_length_by_hand():
    flag = np.array([0, 1, 1, 1, 0, 1, 1], dtype=bool)
    assert fit._run_length(flag).tolist() == [0, 1, 2, 3, 0, 1, 2]


def test_hat_basis_interpolates_and_clamps():
    knots = np.array([0.3, 0.5, 0.9])
    b = fit.hat_basis(np.array([0.1, 0.3, 0.4, 0.7, 0.95]), knots)
    values = np.array([360.0, 370.0, 390.0])
    # clamped below and above; 0.4 halfway 360-370; 0.7 halfway 370-390 (exact arithmetic)
    assert b @ values == pytest.approx([360.0, 360.0, 365.0, 380.0, 390.0], abs=1e-9)
    assert b.sum(axis=1) == pytest.approx(np.ones(5), abs=1e-12)


def test_fit_rint_recovers_ocv_resistance_and_activation():
    rng = np.random.default_rng(0)
    n = 6000
    soc = rng.uniform(0.3, 0.9, n)
    temp = rng.uniform(4.0, 28.0, n)
    cur = rng.uniform(-120.0, 250.0, n)
    knots = fit.OCV_KNOTS
    ocv_true = 340.0 + 60.0 * knots + 10.0 * (knots - 0.6) ** 2  # gently curved [V]
    r_ref, e_true = 0.09, 4500.0
    u = fit.hat_basis(soc, knots) @ ocv_true - r_ref * fit.arrhenius(temp, e_true) * cur
    u = u + rng.normal(0.0, 0.05, n)  # 50 mV noise
    ocv, r, e, r_soc = fit.fit_rint(soc, temp, cur, u, smooth=0.01)
    # tolerances: a few noise standard errors; the small penalty adds < 0.02 V bias
    assert ocv == pytest.approx(ocv_true, abs=0.05)
    assert r == pytest.approx(r_ref, rel=0.01)
    assert e == pytest.approx(e_true, rel=0.02)
    assert r_soc == 0.0


def test_fit_rint_soc_term_recovered():
    rng = np.random.default_rng(1)
    n = 6000
    soc = rng.uniform(0.3, 0.9, n)
    temp = rng.uniform(4.0, 28.0, n)
    cur = rng.uniform(-120.0, 250.0, n)
    ocv_true = 340.0 + 60.0 * fit.OCV_KNOTS
    r_true = 0.09 - 0.05 * (soc - fit.SOC_R_REF)
    u = fit.hat_basis(soc, fit.OCV_KNOTS) @ ocv_true - r_true * fit.arrhenius(temp, 4000.0) * cur
    _, r, e, r_soc = fit.fit_rint(soc, temp, cur, u, smooth=0.01, soc_slope=True)
    # noise-free: only the bounded search's tolerance remains
    assert r == pytest.approx(0.09, rel=1e-3)
    assert r_soc == pytest.approx(-0.05, rel=1e-2)
    assert e == pytest.approx(4000.0, rel=1e-3)


def test_extend_ocv_uses_nmc_shape_anchored_at_fitted_ends():
    knots = np.array([0.3, 0.9])
    soc, ocv = fit.extend_ocv(knots, np.array([360.0, 394.0]))
    assert soc == [0.0, 0.1, 0.2, 0.3, 0.9, 1.0]
    # 96 x (3.30 - 3.62) below 0.3, 96 x (4.15 - 4.05) above 0.9 (hand calculation)
    assert ocv[0] == pytest.approx(360.0 - 96 * 0.32, abs=1e-9)
    assert ocv[-1] == pytest.approx(394.0 + 96 * 0.10, abs=1e-9)
    assert np.all(np.diff(ocv) > 0)


def test_fit_ramp_recovers_heating_and_cooling():
    rng = np.random.default_rng(2)
    ambients = [rng.uniform(lo, lo + 6.0, 500) for lo in (-5.0, 0.0, 4.0, 9.0, 14.0, 19.0, 24.0)]
    heat = np.array([np.mean(fit.ramp_w(a, 150.0, 18.0, 6000.0, True)) for a in ambients])
    cool = np.array([np.mean(fit.ramp_w(a, 60.0, 21.0, 2500.0, False)) for a in ambients])
    kh, th = fit.fit_ramp(ambients, heat, 6000.0, True)
    kc, tc = fit.fit_ramp(ambients, cool, 2500.0, False)
    # thresholds lie on the 0.25 K grid, so both are recovered to rounding
    assert th == pytest.approx(18.0, abs=1e-9)
    assert kh == pytest.approx(150.0, rel=1e-6)
    assert tc == pytest.approx(21.0, abs=1e-9)
    assert kc == pytest.approx(60.0, rel=1e-6)


def test_recup_ramp_is_lowest_above_every_maximum():
    temps = np.arange(4.0, 17.0)
    true = 50_000.0 * np.clip((temps - 5.0) / 5.0, 0.0, 1.0)
    observed = true.copy()
    observed[[3, 7]] *= 0.6  # two degrees where nobody braked hard: lower bounds only
    t0, t1 = fit.fit_recup_ramp(temps, observed)
    # the fully demanded degrees pin the ramp; grid step 0.05 K, tolerance 0.5 kW -> < 0.1 K
    assert t0 == pytest.approx(5.0, abs=0.1)
    assert t1 == pytest.approx(10.0, abs=0.1)
    fitted = 50_000.0 * np.clip((temps - t0) / (t1 - t0), 0.0, 1.0)
    assert np.all(fitted >= observed - fit.RECUP_TOL_W)


def test_bundled_fragment_has_the_simulator_shapes():
    doc = tomllib.loads(FRAGMENT.read_text(encoding="utf-8"))
    ba = doc["battery"]
    assert 55.0 < ba["capacity_ah"] < 65.0  # 60 Ah cells; trips give 60.7-62.5 Ah per 100 % SOC
    ocv = ba["ocv_table"]
    assert ocv["soc"][0] == 0.0
    assert ocv["soc"][-1] == 1.0
    assert np.all(np.diff(ocv["soc"]) > 0)
    assert np.all(np.diff(ocv["ocv_v"]) > 0)
    # typical NMC range per cell (96 in series)
    assert 3.2 < ocv["ocv_v"][0] / 96 < 3.6
    assert 4.1 < ocv["ocv_v"][-1] / 96 < 4.25
    for key, value in (
        ("resistance_table", "resistance_ohm"),
        ("charge_limit", "max_charge_power_w"),
    ):
        tab = ba[key]
        grid = np.array(tab[value])
        assert grid.shape == (len(tab["soc"]), len(tab["temperature_c"]))
        assert np.all(np.diff(tab["soc"]) > 0)
        assert np.all(np.diff(tab["temperature_c"]) > 0)
        assert np.all(grid >= 0.0)
    r = np.array(ba["resistance_table"]["resistance_ohm"])
    assert np.all(np.diff(r, axis=1) < 0)  # resistance falls as the pack warms
    hv = doc["auxiliary"]["hvac_model"]
    assert set(hv) == {
        "heating_w_per_k",
        "heating_threshold_c",
        "heating_max_w",
        "cooling_w_per_k",
        "cooling_threshold_c",
        "cooling_max_w",
    }
    assert 200.0 < doc["auxiliary"]["power_w"] < 800.0  # README: ~0.5 kW at standstill
