"""Dask distributed (the optional extra): a LocalCluster on this machine gives the local results exactly.

Exactly means bit for bit: the chunks of a batch depend only on its chunk
size, each is evaluated by the same function wherever it runs, and results
are assembled in variant order.
"""

from __future__ import annotations

from pathlib import Path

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


def test_the_dask_extra_is_declared():
    text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    assert 'dask = ["dask[distributed]' in text
