"""Work costed before it runs (:mod:`evsim.runs.cost`, issue 16 items 3 and 4).

Each costly input a hostile tester found (a 1e-9 range step, a 1e12 Ah pack,
a 1e15 s idle run, 10,000 runs, uncapped studies) is a real ``evsim`` process
with a few seconds and 3 GiB of address space: it must exit 2 at once with one
line naming the key, the estimate and the limit, and write nothing. The bundled
scenarios must pass the costing; the estimates are checked against hand counts
and a real run; study workers must not outlive their parent, and Ctrl-C must
end a study at once.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import evsim_process
import numpy as np
import pytest

from evsim import cli
from evsim.errors import InputError
from evsim.inputs.scenario import load_scenario
from evsim.inputs.study_spec import MAX_VARIANTS, range_count, variant_count
from evsim.inputs.vehicle import load_vehicle
from evsim.runs import cost
from evsim.runs.runner import _VehicleCache, preflight, prepare_run, run_one
from evsim.sim.engine import RunSettings, Trace, simulate

ROOT = Path(__file__).resolve().parents[2]
ADDRESS_SPACE = 3 << 30  # 3 GiB: the refusals must come long before memory does
TIMEOUT_S = 60.0  # generous for a shared 2-core machine; each refusal takes seconds

HEAD = """\
[scenario]
name = "c"

[vehicle]
preset = "e2o"
{vehicle}
[stop]
{stop}

[[runs]]
id = "base"
cycle = "{cycle}"
{run}
"""


def scenario(tmp: Path, *, stop="distance_km = 1.0", cycle="nedc", vehicle="", run="", tail=""):
    (tmp / "idle.csv").write_text("time_s,speed_kmh\n0,0\n600,0\n")
    (tmp / "blip.csv").write_text("time_s,speed_kmh\n0,0\n1,1\n2,0\n")
    p = tmp / "c.toml"
    p.write_text(HEAD.format(stop=stop, cycle=cycle, vehicle=vehicle, run=run) + tail)
    return p


def study(kind: str, *params: str, extra: str = "") -> str:
    body = f'\n[[studies]]\nname = "s"\nkind = "{kind}"\nruns = ["base"]\n{extra}'
    for p in params:
        body += f"\n[[studies.parameters]]\n{p}\n"
    return body


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def evsim(cwd: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("EVSIM_DEBUG", cost.BUDGET_ENV)}
    e.update(env or {})
    # forked from a warm process (tests/evsim_process.py), its address space capped as before
    return evsim_process.run_evsim(cwd, *args, env=e, timeout=TIMEOUT_S, rlimit_as=ADDRESS_SPACE)


MASS_TINY_STEP = 'path = "vehicle.mass_kg"\nrange = { start = 900, stop = 1100, step = 1e-9 }'
MASS_1000 = 'path = "vehicle.mass_kg"\nrange = { start = 900, stop = 1100, num = 1000 }'
GEAR_1000 = 'path = "drivetrain.gear_ratio"\nrange = { start = 7, stop = 11, num = 1000 }'
MASS_1M = 'path = "vehicle.mass_kg"\nrange = { start = 900, stop = 1100, num = 1000000 }'
GEAR_1M = 'path = "drivetrain.gear_ratio"\nrange = { start = 7, stop = 11, num = 1000000 }'

CASES = {
    # one line, a 1e-9 step: 2e11 values (it filled 8 GB in 30 s, even under validate)
    "range_tiny_step": (
        {"tail": study("oat", MASS_TINY_STEP)},
        {},
        ("studies[0].parameters[0].range.step", "2e+11 values", "at most 1000000 values"),
    ),
    # a 1e12 Ah pack, no series kept: the SOC stop lies ~1e12 laps away
    "battery_huge_capacity": (
        {
            "stop": "soc = [0.2]",
            "vehicle": 'overrides = { "battery.capacity_ah" = 1e12 }',
            "run": "record = false",
        },
        {},
        ("runs[0] (base).stop.soc", "the first lap's draw", "the engine's limit is 5e+07 steps"),
    ),
    # a 2 s lap (to 1 km/h and back) repeated to an empty pack: ~49,000 laps of 2 steps,
    # within the step limit, but the walk costs per lap (a probe's own car on such a lap:
    # 90,000 laps, 85 s and 1.8 GB, where the estimate said 0.19 GB)
    "short_lap_to_empty": (
        {"stop": "soc = [0.2, 0.0]", "cycle": "blip.csv"},
        {},
        ("runs[0] (base).stop.soc", "laps of 2 step(s)", "the engine walks at most 20000 laps"),
    ),
    # an idle run to 1e15 s: 1e15 steps at 1 s
    "idle_huge_time": (
        {"stop": "time_s = 1e15", "cycle": "idle.csv"},
        {},
        ("runs[0] (base).stop.time_s", "about 1.67e+12 steps", "got 1000000000000000.0"),
    ),
    # an oat study had no cap
    "oat_over_cap": (
        {"tail": study("oat", MASS_1M, GEAR_1M)},
        {},
        ("studies[0].parameters", "2000000 variants per run", f"at most {MAX_VARIANTS}"),
    ),
    # a random study over the same cap (the format's maximum)
    "random_over_cap": (
        {
            "tail": study(
                "random",
                'path = "loads.payload_kg"\ndistribution = "uniform"\nlow = 0.0\nhigh = 300.0',
                extra="samples = 2000000\n",
            )
        },
        {},
        ("studies[0].samples", "got 2000000", "<= 1e+06"),
    ),
    # a grid of 10^6 under a budget of 1 GB from the environment: 8.19 GB of summaries
    # (8192 bytes a variant) and the base run (4 MB with its recording, and its series)
    "grid_over_budget_env": (
        {"tail": study("grid", MASS_1000, GEAR_1000)},
        {cost.BUDGET_ENV: "1"},
        (
            "studies[0]",
            "needs about 8.2 GB (the most, 8.19 GB, for 1e+06 variants",
            "the budget is 1 GB (EVSIM_MEMORY_BUDGET_GB=1",
        ),
    ),
    # the budget variable must be a number
    "budget_not_a_number": (
        {},
        {cost.BUDGET_ENV: "lots"},
        ("EVSIM_MEMORY_BUDGET_GB", "got 'lots'", "positive number of gigabytes"),
    ),
}


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("name", list(CASES))
def test_costly_input_is_refused_at_once(tmp_path, name, command):
    parts, env, fragments = CASES[name]
    p = scenario(tmp_path, **parts)
    args = ["validate", p.name] if command == "validate" else [p.name, "--out", "out"]
    t0 = time.perf_counter()
    r = evsim(tmp_path, *args, env=env)
    elapsed = time.perf_counter() - t0
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("evsim: error: "), r.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert r.stdout == ""
    assert not (tmp_path / "out").exists()
    assert elapsed < TIMEOUT_S


def test_ten_thousand_small_runs_are_refused_over_the_budget(tmp_path):
    """10,000 runs needed 15 GB: at 4 MB a run (1.5 MB, 2.5 MB more for the recording)
    they are refused at once under 8 GB; without the recording at 1.5 MB a run."""
    runs = "".join(f'\n[[runs]]\nid = "r{i}"\ncycle = "nedc"\n' for i in range(9999))
    p = scenario(tmp_path, tail=runs)
    r = evsim(tmp_path, "validate", p.name, env={cost.BUDGET_ENV: "8"})
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    # 10,000 runs x 4 MB and 48 tabs x 5 MB = 40.2 GB (measured: 15 GB; 1,000 runs of 20
    # steps 2.7 GB), over 8 GB
    assert "runs: this scenario needs about 40.2 GB" in line
    assert "the budget is 8 GB (EVSIM_MEMORY_BUDGET_GB=8" in line
    p.write_text(p.read_text() + '\n[outputs]\nartefacts = ["results", "html"]\n')
    r = evsim(tmp_path, "validate", p.name, env={cost.BUDGET_ENV: "8"})
    assert r.returncode == 2, r.stderr
    assert "runs: this scenario needs about 15 GB" in r.stderr  # 10,000 x 1.5 MB


def test_a_run_whose_events_keep_it_going_stops_within_the_memory_budget(tmp_path):
    """ECE 15 to SOC 0.2, with a scheduled 8 % downhill from 10 s and an event that never
    comes (at 1e12 s): the costing sees the first lap's draw (85 laps), the engine no lap
    it can project from (an event is still to come), and the downhill makes the pack last
    past the 20,000-lap limit; recorded, the run took 2 GB of a 0.5 GB budget before that
    refusal (a probe). Now it stops once its series holds what the budget leaves it:
    (0.5 GB less the estimate) / 3072 bytes a step, about 160,000 steps."""
    p = scenario(
        tmp_path,
        stop="soc = [0.2]",
        cycle="ece15",
        run="[[runs.events]]\nat_time_s = 10\nset = { slope_pct = -8.0 }\n"
        "[[runs.events]]\nat_time_s = 1e12\nset = { auxiliary_w = 0.0 }\n",
    )
    r = evsim(tmp_path, p.name, "--out", "out", env={cost.BUDGET_ENV: "0.5"})
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line
    assert "runs[0] (base): stop: stopped after" in line
    assert "what the memory budget leaves it" in line
    assert "record = false" in line
    assert not (tmp_path / "out").exists()
    # the limit is the estimate plus what the budget leaves over the scenario's estimate
    sc = load_scenario(p)
    os.environ[cost.BUDGET_ENV] = "0.5"
    try:
        cache = preflight(sc)
        c = _costs(p)["base"]
        total = cost.check_costs(sc, {"base": c}, lambda rid: RunSettings())
        limit = cache.series_steps["base"]
        assert limit == pytest.approx(c.steps + (0.5e9 - total) / (1024 + 2048), rel=1e-12)
        assert prepare_run(sc, sc.runs[0], cache).settings.max_series_steps == limit
    finally:
        del os.environ[cost.BUDGET_ENV]
    steps = int(line.split("stopped after ")[1].split(" steps")[0])
    assert limit < steps <= limit + 65_536  # checked once a block of at most 65,536 steps


@pytest.mark.parametrize(
    ("events", "fragment"),
    [
        # 200 s at 50 km/h, 10 % downhill from the second lap: the pack charges on every
        # lap after it (a probe: 20,000 laps walked, 9 s and 2.1 GB, before the lap limit)
        (
            "[[runs.events]]\nat_lap = 2\nset = { slope_pct = -10.0 }\n",
            "stop.soc: the stop can never be reached: SOC 0 (the lap charges the pack: it "
            "recovers more than it draws)",
        ),
        # a downhill slight enough that the lap still draws: the stop lies past the lap limit
        (
            "[[runs.events]]\nat_lap = 2\nset = { slope_pct = -2.78 }\n",
            "laps of 200 s (200 steps each, projected from lap 2, the first with no event "
            "still to come); the limit is 20000 laps",
        ),
    ],
    ids=["charges", "past_the_lap_limit"],
)
def test_a_run_is_projected_from_its_first_lap_after_its_events(tmp_path, events, fragment):
    p = tmp_path / "e.toml"
    p.write_text(
        '[scenario]\nname = "e"\n[vehicle]\npreset = "e2o"\n[[runs]]\nid = "a"\n'
        "constant = { speed_kmh = 50.0, duration_s = 200 }\n" + events
    )
    t0 = time.perf_counter()
    r = evsim(tmp_path, p.name, "--out", "out")
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr, r.stderr
    assert time.perf_counter() - t0 < TIMEOUT_S
    assert not (tmp_path / "out").exists()


def test_a_follow_studys_steps_count_ten_times(tmp_path):
    """A 1000-variant follow grid on NEDC took 67 s for 1.1e7 engine steps (0.17 M steps/s,
    a tenth of the batch's rate), so its steps count 10 times against the study limit."""
    grid = study(
        "grid",
        'path = "vehicle.mass_kg"\nrange = { start = 900, stop = 1100, num = 100 }',
        'path = "loads.payload_kg"\nrange = { start = 0, stop = 100, num = 10 }',
    )
    assert cost.FOLLOW_STEP_WEIGHT == 10.0
    for policy, refused in (("follow", True), ("ignore", False)):
        p = scenario(tmp_path, stop="soc = [0.2, 0.0]", run=f'trace_miss = "{policy}"', tail=grid)
        r = evsim(tmp_path, "validate", p.name, env={cost.STUDY_STEPS_ENV: "5e7"})
        if not refused:
            assert r.returncode == 0, r.stderr
            continue
        assert r.returncode == 2, r.stderr
        assert "steps x 10 (trace_miss = follow)" in r.stderr
        assert "the limit is 5e+07 steps a study" in r.stderr


def test_the_series_limit_binds_only_a_kept_series():
    """The engine stops a run past ``max_series_steps`` only when it keeps its series."""
    veh = load_vehicle("e2o")
    t = np.arange(0.0, 2001.0)
    trace = Trace(t, np.full(t.size, 10.0), None, "flat")
    kept = RunSettings(max_series_steps=500, repeat=False, soc_thresholds=())
    with pytest.raises(InputError, match="stopped after 2000 steps"):
        simulate(veh, trace, kept)
    res = simulate(veh, trace, dataclasses.replace(kept, keep_series=False))
    assert res.n_steps == 2000


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_bundled_scenarios_pass_the_costing(path, capsys):
    """No false refusal: every bundled scenario, the paper's first, validates (and is costed)."""
    assert cli.main(["validate", str(path)]) == 0
    assert "valid scenario" in capsys.readouterr().out


# --------------------------------------------------------------------------- the estimates


def test_range_and_variant_counts_are_arithmetic():
    r = {"start": 900.0, "stop": 1100.0, "num": None, "step": 1e-9}
    assert range_count(r) == pytest.approx(2e11 + 1, rel=1e-12)  # (1100 - 900) / 1e-9 + 1
    assert range_count({"start": 7.0, "stop": 11.0, "num": None, "step": 0.5}) == 9
    assert range_count({"start": 11.0, "stop": 7.0, "num": None, "step": 0.5}) == 9
    p1 = {"values": [1.0, 2.0, 3.0], "range": None}
    p2 = {"values": None, "range": {"start": 0.0, "stop": 1.0, "num": 5, "step": None}}
    assert variant_count({"kind": "oat", "parameters": [p1, p2]}) == 3 + 5
    assert variant_count({"kind": "grid", "parameters": [p1, p2]}) == 3 * 5
    assert variant_count({"kind": "random", "parameters": [p1], "samples": 77}) == 77


def _costs(p: Path) -> dict[str, cost.RunCost]:
    sc = load_scenario(p)
    cache = _VehicleCache(sc)
    out = {}
    for r in sc.runs:
        pr = prepare_run(sc, r, cache)
        out[r.id] = cost.run_cost(
            "runs[0]", r, pr.cyc, pr.veh, pr.trace, pr.settings, 1e12, rrd=cost.writes_rrd(sc)
        )
    return out


def test_a_time_stop_is_costed_by_hand(tmp_path):
    """3600 s of 50 km/h at 1 s: 3600 steps a lap; a 36,000 s stop is 10 laps, 36,000 steps."""
    p = tmp_path / "t.toml"
    p.write_text(
        '[scenario]\nname = "t"\n[stop]\ntime_s = 36000.0\n'
        '[[runs]]\nid = "c"\nconstant = { speed_kmh = 50.0, duration_s = 3600.0 }\n'
    )
    c = _costs(p)["c"]
    assert (c.steps_per_lap, c.laps, c.steps) == (3600, 10, 36000)
    assert c.stop_key == "stop.time_s"
    # recorded, every output: 1024 + 2048 bytes a step and 10 kB a lap on top of the
    # run's 1.5 + 2.5 MB (the Rerun recording is the costliest output in memory)
    assert c.bytes == 1_500_000 + 2_500_000 + 10 * 10_000 + 36000 * (1024 + 2048)
    # without the recording, 1024 bytes a step and 1.5 MB a run
    p.write_text(p.read_text() + '[outputs]\nartefacts = ["results", "parquet", "html"]\n')
    c = _costs(p)["c"]
    assert c.bytes == 1_500_000 + 10 * 10_000 + 36000 * 1024
    # not recorded: the run and its laps only
    p.write_text(p.read_text().replace('id = "c"\n', 'id = "c"\nrecord = false\n'))
    assert _costs(p)["c"].bytes == 1_500_000 + 10 * 10_000


def test_the_soc_estimate_from_the_first_lap_matches_the_run(tmp_path):
    """NEDC to SOC 0.2 on the e2o: the laps estimated from one lap's draw are the run's laps.

    Under ``ignore`` every lap draws nearly the same charge (the OCV and
    resistance change with SOC only slightly), so the estimate is within one
    lap of the run (and its ceiling is never short by more than that).
    """
    p = scenario(tmp_path, stop="soc = [0.2]")
    # the one-lap estimate preflight makes for a run with only a SOC stop
    sc = load_scenario(p)
    cache = _VehicleCache(sc)
    pr = prepare_run(sc, sc.runs[0], cache)
    laps, key, src = cost._soc_laps(pr.veh, pr.trace, pr.settings)
    actual = run_one(sc, sc.runs[0], cache).result.laps
    assert key == "stop.soc"
    assert "first lap" in src
    assert abs(laps - actual) <= 1.0, (laps, actual)


def test_the_budget_comes_from_the_environment_then_the_scenario_then_the_machine(
    tmp_path, monkeypatch
):
    p = scenario(tmp_path, tail="\n[simulation]\nmemory_budget_gb = 3.5\n")
    sc = load_scenario(p)
    monkeypatch.delenv(cost.BUDGET_ENV, raising=False)
    assert cost.memory_budget(sc)[0] == 3.5e9
    monkeypatch.setenv(cost.BUDGET_ENV, "2")
    assert cost.memory_budget(sc)[0] == 2e9
    monkeypatch.delenv(cost.BUDGET_ENV)
    sc2 = load_scenario(scenario(tmp_path))
    phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert cost.memory_budget(sc2)[0] == 0.5 * phys


def test_preflight_refuses_before_any_step(tmp_path, monkeypatch):
    monkeypatch.delenv(cost.BUDGET_ENV, raising=False)
    p = scenario(tmp_path, stop="time_s = 1e15", cycle="idle.csv")
    with pytest.raises(InputError, match=r"stop\.time_s: this run needs about 1\.67e\+12 steps"):
        preflight(load_scenario(p))


def test_the_engine_guard_trips_after_the_first_lap():
    """simulate itself refuses a stop past max_steps after one lap, with the projection.

    An idle 600 s input at 1 s to 1e9 s: 600 steps a lap, 1e9 / 600 laps, so
    about 1e9 steps, over the 5e7 limit, found after 600 steps, not 5e7.
    """
    veh = load_vehicle("e2o")
    t = np.arange(601.0)
    trace = Trace(t, np.zeros_like(t), None, "idle")
    s = RunSettings(soc_thresholds=(), max_time_s=1e9, keep_series=False)
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"about 1e\+09 steps .* the limit is 50000000"):
        simulate(veh, trace, s)
    assert time.perf_counter() - t0 < 10.0  # one lap, not 5e7 steps


# --------------------------------------------------------------------------- workers


BIG_STUDY = """\
[scenario]
name = "big"

[vehicle]
preset = "e2o"

[stop]
soc = [0.2]

[[runs]]
id = "nedc"
cycle = "nedc"

[[studies]]
name = "big"
kind = "random"
runs = ["nedc"]
samples = 400000
workers = 2

[[studies.parameters]]
path = "loads.payload_kg"
distribution = "uniform"
low = 0.0
high = 300.0
"""


def _start_study(tmp: Path) -> tuple[subprocess.Popen, list[int]]:
    (tmp / "big.toml").write_text(BIG_STUDY)
    env = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"}
    p = subprocess.Popen(
        [sys.executable, "-m", "evsim", "big.toml", "--out", "out", "--no-rrd", "--no-pdf"],
        cwd=tmp,
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    kids: list[int] = []
    while time.monotonic() - t0 < 120 and p.poll() is None:
        ps = subprocess.run(
            ["ps", "-o", "pid=", "--ppid", str(p.pid)], capture_output=True, text=True
        )
        kids = [int(x) for x in ps.stdout.split()]
        if len(kids) >= 2:
            break
        time.sleep(0.1)
    if len(kids) < 2:
        p.kill()
        pytest.skip("the study did not start its workers")
    time.sleep(1.0)  # mid-study
    return p, kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_study_workers_do_not_outlive_a_killed_parent(tmp_path):
    p, kids = _start_study(tmp_path)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    t0 = time.monotonic()
    while any(_alive(k) for k in kids) and time.monotonic() - t0 < 5.0:
        time.sleep(0.05)
    left = [k for k in kids if _alive(k)]
    for k in left:
        os.kill(k, signal.SIGKILL)
    assert left == [], "workers outlived their parent"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_ends_a_study_at_once(tmp_path):
    """Ctrl-C (SIGINT to the process group) mid-study: exit 130, workers gone, in seconds.

    The interrupt is acted on within about 0.1 s (measured); the process then
    takes under a second to shut the interpreter down. 5 s allows for a busy machine.
    """
    p, kids = _start_study(tmp_path)
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    try:
        p.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        pytest.fail("Ctrl-C did not end the study within 5 s")
    elapsed = time.monotonic() - t0
    assert p.returncode == 130, p.stderr.read()
    assert "interrupted" in p.stderr.read()
    assert not any(_alive(k) for k in kids)
    assert elapsed < 5.0


_NO_POLARS_UNTIL_OUTPUTS = """
import sys
from evsim import cli
from evsim.pipeline import run_scenario
seen = {}
real = cli._warm_up_polars
def warm_up():  # the first polars of the process: after the runs, before the Parquet files
    seen["at warm-up"] = "polars" in sys.modules
    real()
cli._warm_up_polars = warm_up
rc = cli.main(sys.argv[1:])
print(rc, seen)
"""


@pytest.mark.parametrize(
    ("scenario", "before_runs"), [("paper_e2o", False), ("study_oat_e2o", True)]
)
def test_polars_is_imported_after_the_runs_unless_a_study_needs_it(tmp_path, scenario, before_runs):
    """Issue 15: polars' import (0.3 s) is not on the path to the first result of a scenario
    without studies (the costing of studies, the pipeline's import of them); with studies
    it is warmed up before the runs, which make its tables."""
    cmd = [
        sys.executable,
        "-c",
        _NO_POLARS_UNTIL_OUTPUTS,
        str(ROOT / "scenarios" / f"{scenario}.toml"),
    ]
    cmd += ["--out", str(tmp_path / "out"), "--no-rrd", "--no-pdf", "--no-html", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == f"0 {{'at warm-up': {before_runs}}}", r.stdout[-2000:]
