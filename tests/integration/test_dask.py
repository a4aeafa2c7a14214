"""Dask distributed (the optional extra): a LocalCluster on this machine gives the local results exactly.

Exactly means bit for bit: the chunks of a batch depend only on its chunk
size, each is evaluated by the same function wherever it runs, and results
are assembled in variant order.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

from evsim.inputs.cycles import load_bundled
from evsim.inputs.scenario import load_scenario
from evsim.inputs.vehicle import load_vehicle
from evsim.pipeline import run_scenario
from evsim.sim.batch import rows_equal, run_batch
from evsim.sim.engine import RunSettings, StepParams, Trace

distributed = pytest.importorskip("dask.distributed")

STUDY = """
[scenario]
name = "d"
[vehicle]
preset = "e2o"
[stop]
soc = [0.2, 0.0]
[[runs]]
id = "idc"
cycle = "idc"
record = false
[[studies]]
name = "r"
kind = "random"
runs = ["idc"]
samples = 40
seed = 11
chunk_cells = 20000
[[studies.parameters]]
path = "drivetrain.gear_ratio"
distribution = "uniform"
low = 7.0
high = 11.0
[[studies.parameters]]
path = "regen.fade_speed_kmh"
distribution = "uniform"
low = 0.0
high = 10.0
"""


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        yield c


def test_a_batch_on_a_local_cluster_equals_the_local_run(cluster):
    veh = load_vehicle("e2o")
    cyc = load_bundled("idc")
    tr = Trace(cyc.time_s, cyc.speed_mps, None, "idc")
    rng = np.random.default_rng(0)
    table = pl.DataFrame(
        {
            "drivetrain.gear_ratio": rng.uniform(7, 11, 200),
            "vehicle.mass_kg": rng.uniform(900, 1200, 200),
        }
    )
    s = RunSettings(params=StepParams(0.0, 0.0, 350.0))
    local = run_batch(table, tr, s, vehicle=veh, workers=1, chunk_cells=20000)
    stats: dict = {}
    remote = run_batch(
        table,
        tr,
        s,
        vehicle=veh,
        scheduler=cluster.scheduler_address,
        chunk_cells=20000,
        stats=stats,
    )
    assert stats["tasks"] > 1
    assert stats["scheduler"] == cluster.scheduler_address
    assert rows_equal(local, remote)


def test_a_study_on_the_cluster_equals_the_local_study(cluster, tmp_path, monkeypatch):
    p = tmp_path / "d.toml"
    p.write_text(STUDY, encoding="utf-8")
    monkeypatch.setenv("EVSIM_WORKERS", "1")
    local = run_scenario(load_scenario(p)).studies[0]
    monkeypatch.setenv(
        "EVSIM_DASK_SCHEDULER", cluster.scheduler_address
    )  # as evsim --scheduler does
    remote = run_scenario(load_scenario(p)).studies[0]
    assert remote.throughput["scheduler"] == cluster.scheduler_address
    assert rows_equal(local.table, remote.table)
    assert local.summary() == remote.summary() | {"notes": local.summary()["notes"]}


def test_an_unreachable_scheduler_is_an_input_error(monkeypatch):
    import evsim.sim.batch
    from evsim.errors import InputError

    monkeypatch.setattr(evsim.sim.batch, "DASK_CONNECT_TIMEOUT_S", 1.0)
    veh = load_vehicle("e2o")
    cyc = load_bundled("idc")
    tr = Trace(cyc.time_s, cyc.speed_mps, None, "idc")
    with pytest.raises(InputError, match="Dask scheduler"):
        run_batch(
            {"vehicle.mass_kg": [1000.0, 1100.0]},
            tr,
            RunSettings(),
            vehicle=veh,
            scheduler="tcp://127.0.0.1:1",
            chunk_cells=1000,
        )


def _server(reply: bytes | None) -> tuple[str, Any]:
    """A TCP server on loopback that accepts and sends ``reply`` (None: stays silent)."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    conns = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                c, _ = srv.accept()
                conns.append(c)
                if reply is not None:
                    c.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return f"tcp://127.0.0.1:{srv.getsockname()[1]}", srv


@pytest.mark.parametrize(
    ("reply", "fragment"),
    [
        # it accepted and said nothing: Client() waited for good past its own timeout
        (None, "no Dask handshake within 1.5 s"),
        # an HTTP server: Dask read a frame length of 3 EiB and raised MemoryError
        (b"HTTP/1.1 200 OK\r\n\r\nhello" * 100, "its reply is not a Dask scheduler's"),
    ],
    ids=["silent", "not_dask"],
)
def test_a_server_that_is_no_scheduler_is_an_input_error(monkeypatch, reply, fragment):
    import time

    import evsim.sim.batch
    from evsim.errors import InputError

    monkeypatch.setattr(evsim.sim.batch, "DASK_CONNECT_TIMEOUT_S", 1.0)
    monkeypatch.setattr(evsim.sim.batch, "DASK_HANDSHAKE_GRACE_S", 0.5)
    address, srv = _server(reply)
    t0 = time.monotonic()
    try:
        with pytest.raises(InputError, match=fragment) as err:
            evsim.sim.batch._dask_client(address)
    finally:
        srv.close()
    assert time.monotonic() - t0 < 10.0
    assert "\n" not in str(err.value)
    assert address in str(err.value)


@pytest.mark.parametrize(
    "address", ["foo://127.0.0.1:1", "notanaddress", "tcp://[::1", "tcp://host:port", " "]
)
def test_a_malformed_scheduler_address_is_refused_before_anything_runs(tmp_path, address):
    """On the command line, in the environment and in a study, before any run."""
    import os
    import subprocess
    import sys

    scen = Path(__file__).resolve().parents[2] / "scenarios" / "study_oat_e2o.toml"
    env = {k: v for k, v in os.environ.items() if k != "EVSIM_DASK_SCHEDULER"}
    cmd = [sys.executable, "-m", "evsim", str(scen), "--out", str(tmp_path / "o")]
    if address.strip():
        r = subprocess.run(
            [*cmd, "--scheduler", address], capture_output=True, text=True, env=env, timeout=60
        )
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith("evsim: error: --scheduler: not a Dask scheduler address")
        assert "[SCHEME://]HOST:PORT" in r.stderr
        r = subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            env={**env, "EVSIM_DASK_SCHEDULER": address},
            timeout=60,
        )
        assert r.returncode == 2, r.stderr
        assert "EVSIM_DASK_SCHEDULER (environment variable): not a Dask" in r.stderr
        assert not (tmp_path / "o").exists()
    text = scen.read_text().replace("[[studies]]\n", f"[[studies]]\nscheduler = {address!r}\n", 1)
    p = tmp_path / "s.toml"
    p.write_text(text)
    from evsim.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"studies\[0\]\.scheduler: got") as err:
        load_scenario(p)
    assert "[SCHEME://]HOST:PORT" in str(err.value)


def test_the_dask_extra_is_declared():
    text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    assert 'dask = ["dask[distributed]' in text
