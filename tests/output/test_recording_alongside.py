"""The recording written by a forked child while the report is made (recording_alongside).

The forking cases run in a fresh interpreter: the child is only forked where
Rerun has not been loaded yet (as in ``evsim``), and this test process has.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")

SCENARIO = """
[scenario]
name = "alongside"
[vehicle]
preset = "e2o"
[[runs]]
id = "a"
cycle = "nedc"
repeat = false
"""

SCRIPT = r"""
import errno, json, os, sys
from pathlib import Path
from evsim.inputs.scenario import load_scenario
from evsim.pipeline import run_scenario
from evsim.output import recording as R

out = Path(sys.argv[1])
sr = run_scenario(load_scenario(out / "s.toml"))
got = {}
forks = []
real_fork = os.fork
def fork():
    pid = real_fork()
    if pid:
        forks.append(pid)
    return pid
os.fork = fork

# 1. the child writes the recording; this process never loads Rerun
with R.recording_alongside(sr, out / "forked.rrd") as waited:
    pass
got["forks_1"] = len(forks)
got["wait"] = waited["recording wait"]
got["rerun_loaded_here"] = "rerun_bindings" in sys.modules
got["forked_size"] = (out / "forked.rrd").stat().st_size

# 2. a failure in the child is raised here as itself
real_write = R._write_rrd
def full_disk(path, data):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
R._write_rrd = full_disk  # the fork inherits the patch
try:
    with R.recording_alongside(sr, out / "fail.rrd"):
        pass
    got["error"] = None
except OSError as e:
    got["error"] = [e.errno, e.filename]
R._write_rrd = real_write

# 3. leaving by an exception kills and reaps the child
try:
    with R.recording_alongside(sr, out / "killed.rrd"):
        raise KeyboardInterrupt
except KeyboardInterrupt:
    pass
try:
    os.waitpid(forks[-1], os.WNOHANG)
    got["reaped"] = False
except ChildProcessError:
    got["reaped"] = True
got["forks_3"] = len(forks)

# 4. once Rerun is loaded here, the recording is written inline (no fork), the same file
R.write_recording(sr, out / "inline.rrd")
with R.recording_alongside(sr, out / "after.rrd"):
    pass
got["forks_4"] = len(forks)
got["inline_size"] = (out / "inline.rrd").stat().st_size
got["after_size"] = (out / "after.rrd").stat().st_size
got["out"] = str(out)
print(json.dumps(got))
"""


@pytest.fixture(scope="module")
def got(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("alongside")
    (out / "s.toml").write_text(SCENARIO, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "EVSIM_RECORDING_INLINE"}
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _content(path: Path) -> dict[tuple[str, bool, str], Any]:
    """Every entity's columns (static or not), chunks joined in logging order; row ids and the
    recording's start time (a wall-clock time) left out.

    Chunk boundaries are not compared: Rerun's batcher groups logged rows by time.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.recordings()
    parts: dict[tuple[str, bool, str], list[Any]] = {}
    for chunk in reader.stream(store=store):
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if "RowId" not in name and name != "RecordingInfo:start_time":
                parts.setdefault((chunk.entity_path, chunk.is_static, name), []).append(
                    rb.column(name)
                )
    return {k: pa.chunked_array(v).combine_chunks() for k, v in parts.items()}


def test_the_child_writes_the_recording_and_this_process_never_loads_rerun(
    got: dict, tmp_path_factory: pytest.TempPathFactory
) -> None:
    assert got["forks_1"] == 1
    assert got["wait"] >= 0.0
    assert not got["rerun_loaded_here"]
    assert got["forked_size"] > 100_000
    # the same chunks, entity by entity and value by value, as written in this process
    out = Path(got["out"])
    forked, inline = _content(out / "forked.rrd"), _content(out / "inline.rrd")
    assert forked.keys() == inline.keys()
    assert len(forked) > 50
    for key, values in forked.items():
        assert values.equals(inline[key]), key


def test_a_failure_in_the_child_is_raised_here_as_itself(got: dict, tmp_path: Path) -> None:
    assert got["error"] is not None
    code, filename = got["error"]
    assert code == 28
    assert filename.endswith("fail.rrd")


def test_leaving_by_an_exception_kills_and_reaps_the_child(got: dict) -> None:
    assert got["forks_3"] == 3
    assert got["reaped"]


KILLED = r"""
import os, signal, sys, time
from pathlib import Path
from evsim.inputs.scenario import load_scenario
from evsim.pipeline import run_scenario
from evsim.output import recording as R

out = Path(sys.argv[1])
sr = run_scenario(load_scenario(out / "s.toml"))
def slow_import():  # runs in the child, after it asked to end with its parent
    # written whole, then renamed: the parent must never see the file before its pid
    (out / "child.pid.part").write_text(str(os.getpid()))
    (out / "child.pid.part").rename(out / "child.pid")
    time.sleep(60)
R.load_rerun = slow_import
with R.recording_alongside(sr, out / "r.rrd"):
    while not (out / "child.pid").exists():
        time.sleep(0.01)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_parent_killed_outright_takes_the_child_with_it(tmp_path: Path) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    (tmp_path / "s.toml").write_text(SCENARIO, encoding="utf-8")
    with (tmp_path / "stderr").open("wb") as err:  # a file: nothing waits for the child's end
        p = subprocess.run(
            [sys.executable, "-c", KILLED, str(tmp_path)],
            stdout=subprocess.DEVNULL,
            stderr=err,
            timeout=300,
            check=False,
        )
    assert p.returncode == -9, (tmp_path / "stderr").read_text()
    pid = int((tmp_path / "child.pid").read_text())
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        stat = Path(f"/proc/{pid}/stat")
        if stat.exists() and stat.read_text().split()[2] == "Z":
            break  # dead, waiting for init to reap it
        time.sleep(0.05)
    else:
        pytest.fail(f"the recording's child {pid} outlived its killed parent")


def test_with_rerun_loaded_the_recording_is_written_inline(got: dict) -> None:
    assert got["forks_4"] == 3  # no fourth fork
    assert got["after_size"] > 100_000


def test_unwritable_target_and_inline_switch_fail_or_write_without_forking(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from evsim.inputs.scenario import load_scenario
    from evsim.output import recording as R
    from evsim.pipeline import run_scenario

    (tmp_path / "s.toml").write_text(SCENARIO, encoding="utf-8")
    sr = run_scenario(load_scenario(tmp_path / "s.toml"))
    monkeypatch.setattr(os, "fork", lambda: pytest.fail("forked"))
    monkeypatch.delitem(sys.modules, "rerun_bindings", raising=False)
    with pytest.raises(FileNotFoundError), R.recording_alongside(sr, tmp_path / "no" / "r.rrd"):
        pass
    monkeypatch.setenv("EVSIM_RECORDING_INLINE", "1")
    with R.recording_alongside(sr, tmp_path / "r.rrd"):
        pass
    assert (tmp_path / "r.rrd").stat().st_size > 100_000
