"""Each equation lives once: editing it in evsim/physics/ changes what evsim computes.

A copy of the package runs NEDC in a fresh process, with the numba cache this
checkout has already compiled copied beside its sources (warm, as a user's
cache is); then one equation is edited in its source (the drag of eq. (1)
doubled) and a second process runs it with the same cache. numba keys a cached function
on its own file only; evsim's kernel cache also keys on the equations it
inlines (evsim.sim._cache), so the edit must recompile the kernel. The compiled kernel, the only implementation of the model, must
pick the edit up: the drag energy doubles exactly (the speeds are given), and
nothing else in the road load moves.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import evsim

CODE = """
import json
from evsim.inputs.cycles import load_bundled
from evsim.inputs.vehicle import load_vehicle
from evsim.sim.engine import RunSettings, StepParams, Trace, simulate
c = load_bundled("nedc")
r = simulate(load_vehicle("e2o"), Trace(c.time_s, c.speed_mps, None, "nedc"),
             RunSettings(params=StepParams(auxiliary_w=300.0), soc_thresholds=(), repeat=False))
print(json.dumps({k: r.totals_j[k] for k in ("aero", "rolling", "bearing", "kinetic")}
                 | {"cell": r.cell_energy_j}))
"""


def _run(root: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    env.pop("NUMBA_DISABLE_JIT", None)
    env.pop("NUMBA_CACHE_DIR", None)  # the cache beside the copy's sources
    out = subprocess.run(
        [sys.executable, "-c", CODE],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=root,
        timeout=600,
    )
    return json.loads(out.stdout)


def _in_process() -> str:
    """CODE's output from this process: the unedited package, already compiled."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(CODE, {})
    return buf.getvalue()


@pytest.mark.slow
def test_editing_an_equation_changes_the_compiled_run(tmp_path: Path) -> None:
    pkg = Path(evsim.__file__).resolve().parent
    copy = tmp_path / "src"
    # the compiled cache comes along (its index keys on the sources' content, not their path)
    shutil.copytree(pkg, copy / "evsim", ignore=shutil.ignore_patterns("*.pyc"))
    for extra in ("cycles", "scenarios"):  # the bundled data a source checkout keeps at the top
        if (pkg.parent / extra).is_dir() and not (copy / "evsim" / "_bundled" / extra).exists():
            shutil.copytree(pkg.parent / extra, copy / extra)
    road = copy / "evsim" / "physics" / "road_load.py"
    text = road.read_text(encoding="utf-8")
    old = "return 0.5 * air_density_kgpm3 * frontal_area_m2 * drag_coefficient * v_air * abs(v_air)"
    assert text.count(old) == 1, "the drag equation is written once, in road_load.py"
    base = _run(copy)  # one cache for both: the edit must invalidate the compiled kernel
    assert base == pytest.approx(json.loads(_in_process()), rel=1e-12)  # the copy is evsim
    road.write_text(text.replace(old, "return 2.0 * (" + old.removeprefix("return ") + ")"))
    edited = _run(copy)
    assert edited["aero"] == pytest.approx(2.0 * base["aero"], rel=1e-12)
    for kind in ("rolling", "bearing", "kinetic"):
        assert edited[kind] == pytest.approx(base[kind], rel=1e-12), kind
    assert edited["cell"] > base["cell"] + 0.9 * base["aero"]  # the pack pays for the extra drag
