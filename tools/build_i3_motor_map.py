"""Build evsim's BMW i3 drive map: the TUM 250 N m / 11,400 rpm PSM map with an inverter.

    python tools/build_i3_motor_map.py [--source ../shared/motor_maps/tumftm_psm_m250_n11400.csv]

Writes ``evsim/data/motors/bmw_i3_psm.csv`` (evsim's map format: a full
rectangular grid, DC input of the inverter to the shaft). Steps:

1. the calculated machine map of TU Munich (FTM) for a 250 N m, 11,400 rpm
   permanent-magnet machine, the one TUM's own i3 model selects (see
   ``../shared/motor_maps/SOURCES.md``): 160 x 160 points, motoring only, with
   the points outside the machine's envelope missing;
2. every second speed and torque point (80 x 80; the map is smooth, and the
   file stays small); missing points beyond the envelope take the value of the
   nearest point inside it at the same speed (evsim prices demands past the
   envelope under ``trace_miss = 'ignore'`` and flags them; a map must cover them);
3. times a constant inverter efficiency of 0.97. The machine map has no
   inverter, and the i3's own inverter is not published: 0.97 is a typical
   average for an IGBT traction inverter of this class (e.g. Burress et al.,
   ORNL 2011 benchmark of the 2010 Prius and 2011 Leaf inverters, 95-98 % over
   the drive cycle region); the fitted gearbox efficiency of the preset takes
   up what this constant leaves (see docs/bmw_i3.md).

The same map serves recuperation (the file has no generating half).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "evsim" / "data" / "motors" / "bmw_i3_psm.csv"
SOURCE = ROOT.parent / "shared" / "motor_maps" / "tumftm_psm_m250_n11400.csv"
INVERTER_EFFICIENCY = 0.97


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, default=SOURCE)
    args = ap.parse_args(argv)
    with args.source.open(encoding="utf-8") as fh:
        rows = [
            (float(r["speed_rpm"]), float(r["torque_nm"]), float(r["efficiency"]))
            for r in csv.DictReader(fh)
        ]
    speeds = np.array(sorted({r[0] for r in rows}))
    torques = np.array(sorted({r[1] for r in rows}))
    grid = np.full((speeds.size, torques.size), np.nan)
    si = {s: i for i, s in enumerate(speeds)}
    ti = {t: j for j, t in enumerate(torques)}
    for s, t, e in rows:
        grid[si[s], ti[t]] = e
    # beyond the envelope: the last value inside it at that speed
    for i in range(speeds.size):
        ok = np.flatnonzero(np.isfinite(grid[i]))
        if ok.size == 0:
            grid[i] = 0.0
            continue
        grid[i, ok[-1] + 1 :] = grid[i, ok[-1]]
        grid[i, : ok[0]] = grid[i, ok[0]]
    keep_s = np.r_[np.arange(0, speeds.size - 1, 2), speeds.size - 1]
    keep_t = np.r_[np.arange(0, torques.size - 1, 2), torques.size - 1]
    sp, tq = speeds[keep_s], torques[keep_t]
    eta = grid[np.ix_(keep_s, keep_t)] * INVERTER_EFFICIENCY
    eta[:, tq == 0.0] = 0.0  # no shaft power: efficiency undefined, 0 by evsim's convention
    eta[sp == 0.0, :] = 0.0
    header = [
        "# BMW i3 (60 Ah) drive map for evsim: DC input of the inverter -> motor shaft.",
        "# Made by tools/build_i3_motor_map.py from the calculated map of a 250 N m, 11,400 rpm PSM",
        "# (TU Munich FTM, TUMFTM/Modular-Quasi-Static-Longitudinal-Simulation-for-BEV, LGPL-3.0,",
        "# PSM_M250_n11400_0.4.mat at d8c75cff; Kalt, Erhard, Lienkamp, Machines 8(1):15, 2020),",
        f"# every second point (80 x 80), held beyond the envelope, times an inverter efficiency {INVERTER_EFFICIENCY}",
        "# (assumed typical; not published for the i3). Efficiency 0 where speed or torque is 0.",
        "# Same map in recuperation (the source has no generating half).",
    ]
    with OUT.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(header) + "\n")
        fh.write("speed_rpm,torque_nm,efficiency\n")
        for i, s in enumerate(sp):
            for j, t in enumerate(tq):
                fh.write(f"{s:.4f},{t:.4f},{eta[i, j]:.5f}\n")
    print(f"wrote {OUT.relative_to(ROOT)}: {sp.size} x {tq.size} points, peak {eta.max():.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
