"""The ahead-of-time module (evsim.sim.aot) computes what numba computes, bit for bit, without numba.

A copy of the package gets the module built into it (what the wheel build does,
hatch_build.py); scenarios run from the copy on the module and from the
checkout on numba just in time (``EVSIM_JIT=1``) must give byte-equal
``results.json`` and equal Parquet files. The copy's processes must not import
numba at all (issue 15: a process starts simulating without numba's second of
start-up), the module must refuse arguments numba's signatures refuse, and an
edited source must make the copy fall back to numba (a stale module is never
used).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

import evsim

PKG = Path(evsim.__file__).resolve().parent
REPO = PKG.parent

pytestmark = pytest.mark.slow


def _env(root: Path | None, **extra: str) -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("NUMBA_DISABLE_JIT", "EVSIM_JIT", "PYTHONPATH", "EVSIM_DEBUG")
    }
    if root is not None:
        env["PYTHONPATH"] = str(root)
    return {**env, "MPLBACKEND": "Agg", **extra}


def _missing_build_tools() -> str | None:
    """What numba's pycc lacks here to build the module (a C compiler, Python's headers,
    setuptools), or None."""
    import importlib.util
    import sysconfig

    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc})"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        return "no Python.h (python3-dev)"
    if importlib.util.find_spec("setuptools") is None:
        return "no setuptools"
    return None


@pytest.fixture(scope="module")
def aot_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the package with the module built into it (the sources as checked out)."""
    missing = _missing_build_tools()
    if missing:  # the wheel build then ships numba's cache instead (hatch_build.py)
        if os.environ.get("EVSIM_REQUIRE_ALL_TESTS"):
            pytest.fail(
                f"{missing}: cannot build the ahead-of-time module; EVSIM_REQUIRE_ALL_TESTS is set"
            )
        pytest.skip(f"{missing}: cannot build the ahead-of-time module")
    root = tmp_path_factory.mktemp("aot") / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "_compiled*")
    shutil.copytree(PKG, root / "evsim", ignore=ignore)
    for extra in ("cycles", "scenarios"):  # the bundled data a source checkout keeps at the top
        if (REPO / extra).is_dir():
            shutil.copytree(REPO / extra, root / extra)
    r = subprocess.run(
        [sys.executable, "-m", "evsim.sim.aot", str(root / "evsim")],
        cwd=root,
        env=_env(root, EVSIM_JIT="1"),
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    assert len(list((root / "evsim").glob("_compiled*"))) == 2  # the module and its manifest
    return root


PROBE = """
import json, sys
from evsim.physics import equation
if equation.MODE == "aot":
    import evsim.sim.kernel  # all of it, numba still not imported
print(json.dumps({"mode": equation.MODE, "why": equation.COMPILED_CODE,
                  "numba": "numba" in sys.modules}))
"""


def _probe(root: Path, **extra: str) -> dict[str, object]:
    r = subprocess.run(
        [sys.executable, "-c", PROBE],
        cwd=root,
        env=_env(root, **extra),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(r.stdout)  # type: ignore[no-any-return]


def test_the_copy_runs_on_the_module_and_never_imports_numba(aot_copy: Path) -> None:
    p = _probe(aot_copy)
    assert p["mode"] == "aot", p
    assert p["numba"] is False
    assert str(p["why"]).startswith("ahead-of-time module built")
    # the switches that turn it off, each named where evsim says where its kernel comes from
    assert _probe(aot_copy, EVSIM_JIT="1")["mode"] == "jit"
    off = _probe(aot_copy, NUMBA_DISABLE_JIT="1")
    assert (off["mode"], off["why"]) == ("python", "NUMBA_DISABLE_JIT is set: plain Python")


#: a run through evsim's CLI that fails if numba was imported on the module
RUN = """
import sys
from evsim.cli import main
rc = main(sys.argv[2:])
assert sys.argv[1] == "jit" or "numba" not in sys.modules, "numba was imported"
sys.exit(rc)
"""


def _run(root: Path, scenario: str, out: Path, **extra: str) -> None:
    mode = "jit" if extra.get("EVSIM_JIT") else "aot"
    cmd = [sys.executable, "-c", RUN, mode, str(REPO / "scenarios" / f"{scenario}.toml")]
    cmd += ["--out", str(out), "--no-rrd", "--no-pdf", "--no-html", "-q"]
    r = subprocess.run(
        cmd, cwd=root, env=_env(root, **extra), capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]


@pytest.mark.parametrize(
    "scenario",
    [
        "paper_e2o",  # the paper: ranges, Table III, the analytic check, performance
        "bmw_i3_trips",  # the state-dependent battery, logged inputs, trips' notes
        "study_oat_e2o",  # the batch engine's passes, in threads (nogil)
    ],
)
def test_the_module_computes_what_numba_computes_bit_for_bit(
    aot_copy: Path, tmp_path: Path, scenario: str
) -> None:
    _run(aot_copy, scenario, tmp_path / "aot")
    _run(REPO, scenario, tmp_path / "jit", EVSIM_JIT="1")
    # the copy's bundled files are at the copy's paths: the only text that may differ
    aot_text = (tmp_path / "aot" / "results.json").read_text("utf-8")
    aot = json.loads(aot_text.replace(str(aot_copy), str(REPO)))
    jit = json.loads((tmp_path / "jit" / "results.json").read_text("utf-8"))
    assert aot == jit  # every number, to the last bit (json keeps float repr)
    series = sorted(p.relative_to(tmp_path / "jit") for p in (tmp_path / "jit").rglob("*.parquet"))
    assert series, "the scenario writes time series"
    assert series == sorted(
        p.relative_to(tmp_path / "aot") for p in (tmp_path / "aot").rglob("*.parquet")
    )
    for rel in series:
        a, b = pl.read_parquet(tmp_path / "aot" / rel), pl.read_parquet(tmp_path / "jit" / rel)
        assert a.equals(b), rel


GUARD = """
import numpy as np
from evsim.physics import equation
from evsim.sim import kernel
assert equation.MODE == "aot"
cum, off, target = np.zeros((3, 4)), np.zeros(3), np.ones(3)
k, hit = kernel.first_reaching(cum, off, target)  # the signature's types: runs
assert hit.tolist() == [False] * 3
bad = {
    "strided": (np.zeros((3, 8))[:, ::2], off, target),
    "read-only": (cum, np.zeros(3), np.frombuffer(np.ones(3).tobytes())),
    "int64": (cum, np.zeros(3, dtype=np.int64), target),
    "1-d for 2-d": (np.zeros(12), off, target),
    "too few": (cum, off),
}
for name, args in bad.items():
    try:
        kernel.first_reaching(*args)
    except TypeError as e:
        assert "first_reaching" in str(e), (name, e)
    else:
        raise AssertionError(name + " was accepted")
# the engine's own calls go to the module's entry points directly (equation.unchecked)
import evsim._compiled as native
assert kernel.kernel_unchecked is native.kernel and kernel.kernel is not native.kernel
print("ok")
"""


def test_the_module_refuses_what_numbas_signatures_refuse(aot_copy: Path) -> None:
    """A strided, read-only or wrongly typed array is a TypeError (the module itself would
    read a strided array as a contiguous one)."""
    r = subprocess.run(
        [sys.executable, "-c", GUARD],
        cwd=aot_copy,
        env=_env(aot_copy),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert (r.returncode, r.stdout.strip()) == (0, "ok"), r.stderr[-3000:]


def test_an_edited_source_is_never_run_on_the_old_module(aot_copy: Path, tmp_path: Path) -> None:
    """The module's manifest holds the digest of the sources it was built from and the
    features of the CPU it was built for: an edited equation, or a CPU lacking one of
    those features, makes evsim compile just in time (and say why) instead of using it."""
    edited = tmp_path / "src"
    shutil.copytree(aot_copy, edited)
    road = edited / "evsim" / "physics" / "road_load.py"
    road.write_text(road.read_text("utf-8") + "\n# an edit\n", encoding="utf-8")
    p = _probe(edited, NUMBA_DISABLE_JIT="0")
    assert p["mode"] == "jit", p
    assert "older than the sources" in str(p["why"])
    other_cpu = tmp_path / "other_cpu"
    shutil.copytree(aot_copy, other_cpu)
    manifest = other_cpu / "evsim" / "_compiled.json"
    m = json.loads(manifest.read_text("utf-8"))
    m["cpu_flags"] = [*m["cpu_flags"], "a_feature_no_cpu_has"]  # built on another CPU
    manifest.write_text(json.dumps(m), encoding="utf-8")
    p = _probe(other_cpu)
    assert p["mode"] == "jit", p
    assert "a CPU with features this one lacks (a_feature_no_cpu_has)" in str(p["why"])
    (edited / "evsim" / "_compiled.json").write_text("{not json", encoding="utf-8")
    p = _probe(edited)
    assert p["mode"] == "jit", p
    assert "_compiled.json is unreadable" in str(p["why"])
