"""Build the bundled e2o motor + inverter map (evsim/data/motors/e2o_asm.csv).

How it is made (also written into the file's header):

1. Shape: the Aachen 59 kW AC induction motor + controller map (ADVISOR
   MC_AC59, measured at RWTH Aachen, EVS-15 1998; see
   ../shared/motor_maps/SOURCES.md), scaled to the e2o the way ADVISOR scales
   machines: torque by 53/190 (rated torques), speed by the ratio of base
   speeds 3426/2947 rpm, loss power by the product of both.
2. Structure: the physical loss model of
   :func:`evsim.physics.motor.induction_drive_loss_w` (copper with field
   weakening, iron + friction, windage, constant inverter/magnetising loss).
3. Fit: least squares of the model's loss against the scaled AC59 losses
   inside the e2o envelope, with the paper's two efficiency points as targets
   weighted 1000x: 0.854 at (7.39 N m, 4164.5 rpm) -- the paper's published
   point (it prints (7.4, 4166)); Table II's 50 km/h range implies 0.856,
   which the 0.854 reproduces within 0.25 % -- and 0.880 at (12.0 N m,
   6746 rpm), implied by the 81 km/h range (PAPER.md).

Run: python tools/build_e2o_motor_map.py  (needs only numpy and scipy).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evsim.constants import RPM_TO_RADPS  # noqa: E402
from evsim.inputs.motor_maps import read_map_csv, write_map_csv  # noqa: E402
from evsim.model.components import LossModel  # noqa: E402
from evsim.physics.equation import elementwise  # noqa: E402
from evsim.physics.motor import max_torque_nm  # noqa: E402

SHARED = ROOT.parent / "shared" / "motor_maps"
TORQUE_MAX_NM = 53.0
POWER_MAX_W = 19_015.0  # 25.5 bhp (Autocar India, 2013) x 745.7 W/hp
SPEED_MAX_RPM = 6746.0  # 81 km/h at i = 8.59, D = 0.5472 m
BASE_RPM = POWER_MAX_W / (TORQUE_MAX_NM * RPM_TO_RADPS)
TARGETS = [  # (torque N m, speed rpm, efficiency, why)
    (
        7.39,
        4164.5,
        0.854,
        "paper Sec. II: 0.854 read at (7.4, 4166), i.e. the model's (7.39, 4164.5); Table II's 50 km/h rows imply 0.856",
    ),
    (12.0, 6746.0, 0.880, "implied by Table II 81 km/h ranges (PAPER.md)"),
]
GRID_SPEED_MAX = 10_000.0  # past the speed limit, for the 'ignore' policy's demands (flagged)
GRID_TORQUE_MAX = 80.0  # past the 53 N m envelope, likewise


def scaled_ac59():
    src = read_map_csv(SHARED / "aachen_ac59.csv")
    env = np.loadtxt(SHARED / "aachen_ac59_max_torque.csv", delimiter=",", skiprows=1)
    p_max = float(np.max(env[:, 0] * env[:, 1] * RPM_TO_RADPS))
    base_src = p_max / (190.0 * RPM_TO_RADPS)
    s_t, s_n = TORQUE_MAX_NM / 190.0, BASE_RPM / base_src
    n = np.linspace(300.0, SPEED_MAX_RPM, 40)
    t = np.linspace(2.0, TORQUE_MAX_NM, 40)
    N, T = np.meshgrid(n, t, indexing="ij")
    inside = elementwise(max_torque_nm, N, TORQUE_MAX_NM, POWER_MAX_W, SPEED_MAX_RPM) >= T
    eta, _ = src.lookup(N / s_n, T / s_t)
    p_mech = T * N * RPM_TO_RADPS
    loss = p_mech * (1 / eta - 1)
    return N[inside], T[inside], loss[inside], s_t, s_n, base_src


def fit():
    n, t, loss_ref, s_t, s_n, base_src = scaled_ac59()
    scale = np.array([1e-1, 1e-1, 1e-6, 1e2])

    def model(x):
        k = x * scale
        return LossModel(k[0], k[1], k[2], k[3], BASE_RPM)

    def residuals(x):
        lm = model(x)
        shape = (lm.loss_w(t, n) - loss_ref) / 1000.0  # kW
        tg = [1000.0 * (lm.efficiency(tt, nn) - e) for tt, nn, e, _ in TARGETS]
        return np.concatenate([shape, np.array(tg, dtype=float).ravel()])

    sol = least_squares(residuals, x0=np.ones(4), bounds=(0, np.inf))
    lm = model(sol.x)
    shape_rms = float(
        np.sqrt(
            np.mean(
                (lm.efficiency(t, n) - (t * n * RPM_TO_RADPS) / (t * n * RPM_TO_RADPS + loss_ref))
                ** 2
            )
        )
    )
    return lm, shape_rms, s_t, s_n, base_src


def main() -> None:
    lm, shape_rms, s_t, s_n, base_src = fit()
    emap = lm.to_map(GRID_SPEED_MAX, GRID_TORQUE_MAX)
    emap_eta = emap.efficiency
    # peak inside the envelope
    N, T = np.meshgrid(emap.speed_rpm, emap.torque_nm, indexing="ij")
    t_env = elementwise(max_torque_nm, N, TORQUE_MAX_NM, POWER_MAX_W, SPEED_MAX_RPM)
    inside = (t_env >= T) & (N > 0) & (T > 0)
    k = np.argmax(np.where(inside, emap_eta, 0))
    peak = (float(emap_eta.flat[k]), float(T.flat[k]), float(N.flat[k]))
    pts = "; ".join(
        f"eta({tt} N m, {nn:.0f} rpm) = {float(lm.efficiency(tt, nn)):.4f} (target {e}: {why})"
        for tt, nn, e, why in TARGETS
    )
    comment = f"""e2o motor + inverter efficiency map for evsim (DC input of the inverter -> motor shaft).
Made by tools/build_e2o_motor_map.py from a physical loss model (evsim.physics.motor.induction_drive_loss_w):
  P_loss = k_cu (T max(1, w/w_b))^2 + k_fe w + k_w w^3 + P_0, w in rad/s, base speed n_b = {BASE_RPM:.1f} rpm
  k_cu = {lm.copper_w_per_nm2:.6g} W/(N m)^2, k_fe = {lm.iron_w_per_radps:.6g} W/(rad/s), k_w = {lm.windage_w_per_radps3:.6g} W/(rad/s)^3, P_0 = {lm.constant_w:.6g} W
fitted by least squares to the shape of the Aachen 59 kW ASM + controller map (ADVISOR MC_AC59, measured, EVS-15 1998,
scaled: torque x {s_t:.4f}, speed x {s_n:.4f} (base speeds 3426/{base_src:.0f} rpm), loss x torque scale x speed scale),
inside the e2o envelope (53 N m to {BASE_RPM:.0f} rpm, 19.0 kW to {SPEED_MAX_RPM:.0f} rpm); RMS efficiency deviation from that shape {shape_rms:.4f};
and calibrated to the paper's points (weight 1000): {pts}.
Peak inside the envelope: {peak[0]:.4f} at {peak[1]:g} N m, {peak[2]:g} rpm. Grid: 0-{GRID_SPEED_MAX:g} rpm x 0-{GRID_TORQUE_MAX:g} N m
(past the speed limit and the 53 N m envelope so the 'ignore' policy can price the demands it flags).
Efficiency is 0 where speed or torque is 0 (no mechanical power). Same map in recuperation (the paper's choice)."""
    out = ROOT / "evsim" / "data" / "motors" / "e2o_asm.csv"
    write_map_csv(out, emap, comment)
    print(comment)
    print("written", out, out.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
