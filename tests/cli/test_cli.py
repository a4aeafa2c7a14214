"""The command line: exit statuses, where text goes, and the commands besides running.

Exit statuses (docs/exit-status.md): 0 success, 2 bad input or usage, 1 an
internal fault, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 129 hung up
(SIGHUP). Errors are
one line on stderr, progress goes to stderr, the summary to stdout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import evsim_process
import pytest

from evsim import __version__, cli, pipeline

REPO = Path(__file__).resolve().parents[2]
CORPUS = REPO / "tests" / "data" / "bad_inputs"
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html")


def evsim(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``python -m evsim ARGS`` in ``cwd``, forked from a warm process (tests/evsim_process.py)."""
    return evsim_process.run_evsim(cwd, *args, timeout=120)


def test_version_and_help(tmp_path: Path) -> None:
    r = evsim(tmp_path, "--version")
    version, kernel = r.stdout.strip().splitlines()
    assert (r.returncode, version) == (0, f"evsim {__version__}")
    # where the compiled code comes from: numba here (an editable checkout), the module in a wheel
    assert kernel.startswith("compiled kernel: "), kernel
    r = evsim(tmp_path)  # no command: the help, exit 0
    assert r.returncode == 0
    assert "usage: evsim" in r.stdout
    assert "Exit statuses" in r.stdout


def test_schema_is_json(tmp_path: Path) -> None:
    r = evsim(tmp_path, "schema")
    assert r.returncode == 0, r.stderr
    schema = json.loads(r.stdout)
    assert {"scenario", "vehicle", "stop", "runs", "outputs"} <= set(schema["properties"])
    assert schema["additionalProperties"] is False


def test_a_run_prints_its_summary_on_stdout_and_progress_only_to_a_terminal(
    tmp_path: Path,
) -> None:
    scenario = str(CORPUS / "scenarios" / "ok.toml")
    r = evsim(tmp_path, scenario, "--out", "out", *NO_EXTRAS)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # captured stderr carries errors only
    assert "wrote 2 file(s) to out/" in r.stdout
    # with stderr on a terminal, the header and one line per run
    progress = _stderr_on_a_terminal(tmp_path, scenario, "--out", "out2", *NO_EXTRAS)
    assert progress.splitlines()[0] == f"evsim {__version__}: {scenario}"  # before the imports
    assert "  ok: checking its inputs" in progress
    assert "  run base" in progress
    assert _stderr_on_a_terminal(tmp_path, scenario, "--out", "out3", "-q", *NO_EXTRAS) == ""


def _stderr_on_a_terminal(cwd: Path, *args: str) -> str:
    """Run evsim with stderr on a pseudo-terminal; return what it wrote there."""
    import pty

    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "evsim", *args],
            cwd=cwd,
            stdout=subprocess.DEVNULL,
            stderr=slave,
        )
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the terminal's other end is closed
                break
            if not data:
                break
            chunks.append(data)
        assert proc.wait(timeout=120) == 0
    finally:
        os.close(master)
    return b"".join(chunks).decode().replace("\r\n", "\n")


def test_validate_reports_one_line(tmp_path: Path) -> None:
    r = evsim(tmp_path, "validate", str(REPO / "scenarios" / "paper_e2o.toml"))
    assert r.returncode == 0, r.stderr
    first, *rest = r.stdout.splitlines()
    assert "valid scenario 'paper_e2o' with 6 run(s)" in first
    # then the runs' warnings (NEDC's 120 km/h and JC08's 81.6 km/h beyond the e2o's
    # 81.0 km/h) and what only the full run checks
    assert [ln.split(":")[0] for ln in rest] == [
        "  ! run nedc",
        "  ! run japanese",
        "  checked only by the full run",
    ]
    r = evsim(tmp_path, "validate", str(CORPUS / "vehicles" / "ok_map.toml"))
    assert (r.returncode, "valid vehicle 'corpus base vehicle'" in r.stdout) == (0, True)


def test_check_json(tmp_path: Path) -> None:
    r = evsim(tmp_path, "check", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert rows
    assert {"symbol", "quantity", "unit", "value", "paper"} <= set(rows[0])


UNCLIMBABLE_IGNORE = """\
# 30 % on a car that can climb about 16 %: under "ignore" evsim prices the demand
# anyway (the paper's backward model) and flags it.
[scenario]
name = "steep"

[vehicle]
preset = "{vehicle}"

[simulation]
trace_miss = "ignore"

[road]
slope_pct = 30.0

[[runs]]
id = "up"
cycle = "{cycle}"
repeat = false
"""


def test_a_slope_beyond_the_envelope_under_ignore_is_computed_and_flagged(
    tmp_path: Path,
) -> None:
    """The defined behaviour (see tests/data/bad_inputs/README.md): exit 0, every step flagged."""
    (tmp_path / "steep.toml").write_text(
        UNCLIMBABLE_IGNORE.format(
            vehicle=CORPUS / "vehicles" / "ok_map.toml", cycle=CORPUS / "cycles" / "ok.csv"
        ),
        encoding="utf-8",
    )
    r = evsim(tmp_path, "steep.toml", "--out", "out", "-q", *NO_EXTRAS)
    assert r.returncode == 0, r.stderr
    run = json.loads((tmp_path / "out" / "results.json").read_text("utf-8"))["runs"][0]
    moving_steps = run["steps"]  # the cycle moves in every step
    assert run["flags"]["over_torque_steps"] == moving_steps
    assert any(e["kind"] == "over_torque" for e in run["events"])
    assert run["energy_wh_per_km"] > 500  # 30 % costs several times the flat road's energy
    assert "more torque than the motor has" in r.stdout
    assert "policy 'ignore'" in r.stdout


def test_an_internal_fault_is_one_line_exit_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(pipeline, "run_scenario", broken)
    monkeypatch.delenv("EVSIM_DEBUG", raising=False)
    monkeypatch.chdir(tmp_path)
    code = cli.main([str(CORPUS / "scenarios" / "ok.toml"), "--out", "out", "-q", *NO_EXTRAS])
    err = capsys.readouterr().err
    assert code == 1
    assert err.splitlines() == [
        "evsim: internal error: ZeroDivisionError: float division by zero "
        "(set EVSIM_DEBUG=1 for the traceback)"
    ]
    assert not (tmp_path / "out").exists()
    monkeypatch.setenv("EVSIM_DEBUG", "1")  # developers get the traceback
    with pytest.raises(ZeroDivisionError):
        cli.main([str(CORPUS / "scenarios" / "ok.toml"), "--out", "out", *NO_EXTRAS])


def test_ctrl_c_is_exit_130_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "run_scenario", interrupted)
    monkeypatch.chdir(tmp_path)
    code = cli.main([str(CORPUS / "scenarios" / "ok.toml"), "--out", "out", "-q", *NO_EXTRAS])
    assert code == 130
    assert capsys.readouterr().err == "evsim: interrupted; earlier outputs are untouched\n"
    assert not (tmp_path / "out").exists()


def test_every_exit_status_is_documented() -> None:
    doc = (REPO / "docs" / "exit-status.md").read_text("utf-8")
    for status in ("| 0 |", "| 1 |", "| 2 |", "| 130 |", "| 143 |", "| 129 |"):
        assert status in doc
    assert "0 success" in cli.__doc__  # the module docstring states them too


def test_no_writable_cache_for_the_compiled_kernel_is_one_clear_line(tmp_path: Path) -> None:
    """Where numba can cache evsim's kernel nowhere (here: only a locator that never applies),
    a run fails with one line naming the setting that fixes it, exit 2, no outputs."""
    env = {k: v for k, v in os.environ.items() if k != "EVSIM_DEBUG"}
    env["NUMBA_CACHE_LOCATOR_CLASSES"] = "ZipCacheLocator"
    env["EVSIM_JIT"] = "1"  # numba, not the ahead-of-time module, whatever this checkout has built
    r = subprocess.run(
        [sys.executable, "-m", "evsim", str(REPO / "scenarios" / "paper_e2o.toml"), "--out", "o"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "NUMBA_CACHE_DIR" in lines[0]
    assert "writable" in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def _ok_run(*extra: str) -> int:
    return cli.main(
        [str(CORPUS / "scenarios" / "ok.toml"), "--out", "out", "-q", *NO_EXTRAS, *extra]
    )


def test_a_bad_evsim_workers_variable_is_one_line_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EVSIM_WORKERS", "abc")
    assert _ok_run() == 2
    assert capsys.readouterr().err.splitlines() == [
        "evsim: error: EVSIM_WORKERS (environment variable): bad number of worker processes; "
        "got 'abc'; expected an integer >= 1, or unset (all cores)"
    ]
    assert not (tmp_path / "out").exists()
    monkeypatch.setenv("EVSIM_WORKERS", "0")
    assert _ok_run() == 2
    capsys.readouterr()
    assert _ok_run("--workers", "1") == 0  # the command line wins over the variable
    assert os.environ["EVSIM_WORKERS"] == "1"


def test_a_scheduler_without_dask_is_the_friendly_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails: not installed
    monkeypatch.delenv("EVSIM_DASK_SCHEDULER", raising=False)
    assert _ok_run("--scheduler", "tcp://host:8786") == 2
    assert capsys.readouterr().err.splitlines() == [
        "evsim: error: --scheduler: Dask distributed is not installed; got 'tcp://host:8786'; "
        "expected pip install 'evsim[dask]', or no --scheduler (local processes)"
    ]
    assert "EVSIM_DASK_SCHEDULER" not in os.environ


def test_control_characters_of_a_title_are_escaped_on_the_terminal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (CORPUS / "scenarios" / "ok.toml").read_text("utf-8")
    title = 'title = "red\\u001b[31m alarm\\u0007\\u009b2J"'
    scenario = text.replace('name = "ok"', 'name = "ok"\n' + title)
    scenario = scenario.replace('"../', f'"{CORPUS}/scenarios/../')
    (tmp_path / "t.toml").write_text(scenario, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["t.toml", "--out", "out", "-q", *NO_EXTRAS]) == 0
    out = capsys.readouterr().out
    assert "red\\x1b[31m alarm\\x07\\x9b2J" in out.splitlines()[1]
    assert not any(c in out for c in "\x1b\x07\x9b")
    assert cli._printable("a\nb\tc") == "a\nb\\tc"
    assert cli._printable("a\nb", one_line=True) == "a\\nb"


def test_schema_enums_admit_what_the_bundled_scenarios_use() -> None:
    """Every study parameter path and variation parameter of a bundled scenario is in the
    schema's enum (a probe: study_oat_e2o's vehicle.rotating_mass_in_inertia was not)."""
    import tomllib

    from evsim.cli import scenario_schema

    schema = scenario_schema()["properties"]
    study_paths = schema["studies"]["items"]["properties"]["parameters"]["items"]
    study_enum = set(study_paths["properties"]["path"]["enum"])
    variation_enum = set(schema["variations"]["items"]["properties"]["parameter"]["enum"])
    used_study, used_variation = set(), set()
    for f in sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml")):
        doc = tomllib.loads(f.read_text(encoding="utf-8"))
        used_study |= {p["path"] for s in doc.get("studies", []) for p in s.get("parameters", [])}
        used_variation |= {v["parameter"] for v in doc.get("variations", [])}
    assert "vehicle.rotating_mass_in_inertia" in used_study
    assert used_study <= study_enum
    assert used_variation <= variation_enum
