"""Two builds of the ahead-of-time kernel side by side in one process: which is faster per step.

    python bench/kernel_ab.py OLD.so NEW.so [--cycle udds] [--rounds 40]

Benchmark only; evsim never imports this. This VM runs each process in one of
two speed modes, 1.4-2x apart, and drifts within a process too, so two
processes (one per build) compare the draws as much as the code. Here both
extension modules (``evsim/_compiled*.so`` of two trees, each built with
``EVSIM_JIT=1 python -m evsim.sim.aot`` in its own checkout) are loaded into
this process and their ``kernel`` entry points are timed in alternating rounds
on the same inputs: the e2o (evenly spaced motor map, constant pack) and the
BMW i3 preset (searched map axes, battery tables). Before timing, the two
builds' results are checked equal (the float block compared in either layout,
rows or step-major, so a layout change can be measured). Prints the median
and the best round per build, in ns per step.

The inputs are packed by the evsim this script imports (the current tree's
``Packed``), so both builds must take the same arguments.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from pathlib import Path
from types import ModuleType

import numpy as np


def load_module(path: Path) -> ModuleType:
    """An ahead-of-time build loaded by its file: its init function is ``PyInit__compiled``."""
    spec = importlib.util.spec_from_file_location("_compiled", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"{path}: not an extension module")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _same(a: tuple, b: tuple, rtol: float = 0.0) -> bool:
    """Whether two builds' results agree: bit for bit, or within ``rtol`` of the floats
    (flags and modes always exactly)."""
    fa, fb = np.asarray(a[0]), np.asarray(b[0])
    if fa.shape != fb.shape:
        fb = fb.T
    if fa.shape != fb.shape:
        return False
    if rtol > 0.0:
        close = np.allclose(fa, fb, rtol=rtol, atol=0.0, equal_nan=True)
        diff = np.abs(fa - fb) / np.maximum(np.abs(fa), np.finfo(float).tiny)
        print(f"   largest relative difference of the floats: {np.nanmax(diff):.2e}")
    else:
        close = np.array_equal(fa, fb, equal_nan=True)
    return close and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:], strict=True))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("builds", nargs=2, type=Path, help="two evsim/_compiled*.so files")
    ap.add_argument("--cycle", default="udds", help="a bundled cycle (default udds)")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--calls", type=int, default=30, help="kernel calls per round")
    ap.add_argument(
        "--rtol",
        type=float,
        default=0.0,
        help="accept floats this close (a change that rounds differently); 0: bit for bit",
    )
    a = ap.parse_args()

    from evsim.inputs.cycles import load_bundled
    from evsim.inputs.vehicle import load_vehicle
    from evsim.sim import kernel as K

    mods = [load_module(p) for p in a.builds]
    c = load_bundled(a.cycle)
    v0, v1 = c.speed_mps[:-1].copy(), c.speed_mps[1:].copy()
    dt = np.diff(c.time_s)
    slope = np.zeros_like(v0)
    print(f"{a.cycle}, {v0.size} steps; {a.rounds} rounds of {a.calls} calls each, alternating")
    for name in ("e2o", "bmw_i3_60ah"):
        veh = load_vehicle(name)
        pk = K.Packed(veh)
        args = (
            pk.params,
            pk.speed_grid,
            pk.torque_grid,
            pk.table,
            pk.regen_table,
            pk.tables1,
            pk.tables2,
            v0,
            v1,
            dt,
            slope,
            K.NO_EXT,
            0.0,
            float(veh.auxiliary_w),
            0.0,
            False,
            -1.0,
        )
        if not _same(mods[0].kernel(*args), mods[1].kernel(*args), a.rtol):
            raise SystemExit(f"{name}: the two builds' results differ")
        ns: list[list[float]] = [[], []]
        for _ in range(a.rounds):
            for j, m in enumerate(mods):
                f = m.kernel
                t0 = time.perf_counter()
                for _ in range(a.calls):
                    f(*args)
                ns[j].append((time.perf_counter() - t0) / a.calls / v0.size * 1e9)
        for j, p in enumerate(a.builds):
            print(
                f"   {name:<12} {p}: median {statistics.median(ns[j]):6.1f} ns/step, "
                f"best {min(ns[j]):6.1f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
