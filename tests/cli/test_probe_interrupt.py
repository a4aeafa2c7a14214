"""Ctrl-C and SIGTERM while the engine walks a state-dependent pack lap by lap (probe round).

The BMW i3's pack (OCV over SOC, resistance over temperature) makes every lap
differ, so a range run calls the compiled kernel and ``accumulate`` once a lap.
A signal that lands while numba runs Python code inside such a call (it
unpickles constants there) raises the KeyboardInterrupt inside it, and numba
reports a ``SystemError: ... returned a result with an exception set`` caused
by it: every Ctrl-C of such a run exited 1 as an "internal error" (5 of 5
tries). It is the interrupt, and must end as one: 130 (143 for SIGTERM), the
one-line message, nothing left behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from evsim.output.artefacts import STAGING_PREFIX
from evsim.resources import data_dir

I3 = (data_dir("vehicles") / "bmw_i3_60ah.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("sig", "status", "message"),
    [
        (signal.SIGINT, 130, "evsim: interrupted; earlier outputs are untouched"),
        (signal.SIGTERM, 143, "evsim: terminated; earlier outputs are untouched"),
    ],
)
def test_a_signal_inside_a_compiled_call_is_the_interrupt(
    tmp_path: Path, sig: int, status: int, message: str
) -> None:
    # a 50,000 Ah i3: some 10,000 NEDC laps to SOC 0 (within the 20,000 laps a run may walk),
    # each walked with its own kernel calls
    (tmp_path / "car.toml").write_text(
        I3.replace("capacity_ah = 61.79", "capacity_ah = 50000"), encoding="utf-8"
    )
    (tmp_path / "s.toml").write_text(
        '[vehicle]\npreset = "car.toml"\n[[runs]]\nid = "a"\ncycle = "nedc"\nrecord = false\n',
        encoding="utf-8",
    )
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine", encoding="utf-8")
    proc = subprocess.Popen(
        [sys.executable, "-m", "evsim", "s.toml", "--out", "out", "-q", "--no-rrd", "--no-pdf"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"},
        # a child of a shell without job control inherits SIGINT ignored: restore it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    t0 = time.monotonic()
    while not list((tmp_path / "out").glob(STAGING_PREFIX + "*")):  # the run has begun
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 120
        time.sleep(0.01)
    time.sleep(2.0)  # well into the lap walk
    assert proc.poll() is None, "the run ended before the signal"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)

    assert proc.returncode == status, err
    assert err.splitlines()[-1] == message, err
    assert "internal error" not in err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["notes.txt"]
