"""A new user's first hour (issue 14): vehicle files, evsim init / vehicles / schema,
a cycle file run directly, the --force guard, the run summary, progress and view.

All in-process (``cli.main`` with capsys), on the corpus's small files where a run
is needed.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest

from evsim import cli
from evsim.errors import ScenarioError
from evsim.inputs.cycles import read_cycle_csv
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.starter import starter_vehicle_toml, write_starter
from evsim.inputs.vehicle import VEHICLE_SPEC, bundled_vehicle_names, load_vehicle, override_paths
from evsim.resources import data_dir

REPO = Path(__file__).resolve().parents[2]
CORPUS = REPO / "tests" / "data" / "bad_inputs"
NO_EXTRAS = ("--no-rrd", "--no-pdf", "--no-html")
E2O_MAP = (data_dir("motors") / "e2o_asm.csv").resolve()


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("evsim: error: ")
    return err[0]


# ------------------------------------------------------------------ vehicle files


def test_a_copied_bundled_vehicle_runs_from_any_folder(tmp_path: Path) -> None:
    """The bundled files name their map (map = "e2o_asm"): a copy elsewhere is the same car."""
    for name in ("e2o", "bmw_i3_60ah"):
        copy = tmp_path / f"{name}.toml"
        shutil.copy(data_dir("vehicles") / f"{name}.toml", copy)
        mine, bundled = load_vehicle(copy), load_vehicle(name)
        assert mine.parameters == bundled.parameters
        assert mine.motor.map_file == bundled.motor.map_file
    # the paper's results.json records the same map file as before the switch to names
    assert load_vehicle("e2o").motor.map_file == str(E2O_MAP)


def test_a_map_path_in_a_scenarios_overrides_is_relative_to_the_scenario(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    shutil.copy(E2O_MAP, tmp_path / "maps" / "mine.csv")
    v = load_vehicle("e2o", {"motor.map": "maps/mine.csv"}, base_dir=tmp_path)
    assert v.motor.map_file == str(tmp_path / "maps" / "mine.csv")
    v = load_vehicle("e2o", {"motor.map": "bmw_i3_psm"}, base_dir=tmp_path)  # a name stays one
    assert v.motor.map_file == str((data_dir("motors") / "bmw_i3_psm.csv").resolve())


def _vehicle_with_map(tmp_path: Path, value: str) -> Path:
    text = (data_dir("vehicles") / "e2o.toml").read_text("utf-8")
    text = text.replace('map = "e2o_asm"', f'map = "{value}"', 1)
    assert f'map = "{value}"' in text
    p = tmp_path / "car.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_every_motor_map_error_names_the_vehicle_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    car = _vehicle_with_map(tmp_path, "e2o_asn")  # a typo of a bundled name
    assert cli.main(["validate", str(car)]) == 2
    line = _one_error(capsys)
    assert line.startswith(f"evsim: error: {car}: motor.map: no bundled motor map")
    assert 'did you mean "e2o_asm"' in line
    assert "got 'e2o_asn'" in line

    car = _vehicle_with_map(tmp_path, "../motors/e2o_asm.csv")  # the old relative path
    assert cli.main(["validate", str(car)]) == 2
    line = _one_error(capsys)
    assert line.startswith(f"evsim: error: {car}: motor.map: motor map file not found")
    assert str(tmp_path.parent / "motors" / "e2o_asm.csv") in line  # where it looked

    (tmp_path / "bad.csv").write_text("speed_rpm,torque_nm,efficiency\n0,0,x\n", "utf-8")
    car = _vehicle_with_map(tmp_path, "bad.csv")  # relative to the vehicle file
    assert cli.main(["validate", str(car)]) == 2
    line = _one_error(capsys)
    assert line.startswith(f"evsim: error: {car}: motor.map: {tmp_path / 'bad.csv'}: row 2")
    assert "not a number" in line


def test_vehicles_lists_the_bundled_vehicles_and_maps(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["vehicles", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    by_name = {v["name"]: v for v in doc["vehicles"]}
    assert sorted(by_name) == bundled_vehicle_names()
    e2o = by_name["e2o"]
    assert e2o["mass_kg"] == 1000.0  # e2o.toml, Table I
    assert e2o["battery_kwh"] == pytest.approx(53.6 * 200.0 / 1000.0, rel=1e-12)  # U0 Q_N
    assert (e2o["motor_power_kw"], e2o["motor_map"]) == (19.015, "e2o_asm")
    maps = {m["name"]: m for m in doc["motor_maps"]}
    assert sorted(maps) == ["bmw_i3_psm", "e2o_asm"]
    rows = [ln for ln in E2O_MAP.read_text("utf-8").splitlines() if ln and ln[0].isdigit()]
    values = np.array([[float(c) for c in ln.split(",")] for ln in rows])  # the grid rows
    assert maps["e2o_asm"]["speed_max_rpm"] == values[:, 0].max()
    assert maps["e2o_asm"]["torque_max_nm"] == values[:, 1].max()
    assert maps["e2o_asm"]["speeds"] * maps["e2o_asm"]["torques"] == len(values)

    assert cli.main(["vehicles"]) == 0
    text = capsys.readouterr().out
    header = next(ln for ln in text.splitlines() if ln.startswith("name "))
    e2o_line = next(ln for ln in text.splitlines() if ln.startswith("e2o "))
    # columns line up: the title starts where its header does
    assert e2o_line.index("Mahindra") == header.index("title")
    assert "10.7 kWh (53.6 V x 200 Ah)" in e2o_line


# ------------------------------------------------------------------ evsim init


_HEADER = re.compile(r"^(# )?\[[a-z_.0-9]+\]")  # a table header, live or commented out


@pytest.mark.parametrize("preset", ["e2o", "bmw_i3_60ah"])
def test_the_starter_vehicle_is_the_preset_with_every_key_present(
    tmp_path: Path, preset: str
) -> None:
    vehicle, _ = write_starter(tmp_path, preset)
    assert load_vehicle(vehicle).parameters == load_vehicle(preset).parameters
    text = vehicle.read_text("utf-8")
    lines = text.splitlines()
    for path, node in override_paths().items():
        *tables, key = path.split(".")
        header = f"[{'.'.join(tables)}]"
        start = next(i for i, ln in enumerate(lines) if ln.lstrip("# ").startswith(header))
        block = lines[start + 1 :]
        end = next((i for i, ln in enumerate(block) if _HEADER.match(ln)), len(block))
        where = [i for i, ln in enumerate(block[:end]) if re.match(rf"^(# )?{key} =", ln)]
        assert where, f"{path} missing from the starter vehicle"
        comment = " ".join(block[max(0, where[0] - 2) : where[0]])  # the lines above say what
        assert node.doc.split(" (")[0][:20] in comment, (path, comment)
        unit = getattr(node, "unit", "-")
        if unit not in ("-", ""):
            assert f"[{unit}]" in comment, (path, comment)
    for key in VEHICLE_SPEC.fields:
        assert any(ln.lstrip("# ").startswith((f"[{key}]", f"{key} =")) for ln in lines), key


def test_init_writes_a_scenario_that_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """About 2-5 s: three runs of the e2o to an empty battery."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["init", "my_car"]) == 0
    assert "my_car/vehicle.toml" in capsys.readouterr().out
    assert cli.main(["my_car/scenario.toml", "-q", *NO_EXTRAS]) == 0
    doc = json.loads((tmp_path / "reports" / "my_car" / "results.json").read_text("utf-8"))
    runs = {r["id"]: r for r in doc["runs"]}
    assert sorted(runs) == ["city", "const50", "wltc"]
    # the starter car is the e2o: at a constant 50 km/h it drives the paper run's range
    # (scenarios/paper_e2o.toml, run const50: 102.84 / 128.55 km), to rounding of the print
    assert runs["const50"]["range_km"]["80"] == pytest.approx(102.837, abs=0.001)
    assert runs["const50"]["range_km"]["100"] == pytest.approx(128.547, abs=0.001)
    assert doc["vehicle"]["name"] == "My car"


def test_every_commented_out_key_of_init_is_a_value_to_uncomment(tmp_path: Path) -> None:
    """BUG (probe): the scenario wrote '# trip_notes =' with no value, and uncommented as its
    header invites it is a TOML syntax error. Every '# key = ...' line of both files must
    parse once its '# ' is taken away."""
    import re
    import tomllib

    assert cli.main(["init", str(tmp_path / "car")]) == 0
    for name in ("scenario.toml", "vehicle.toml"):
        lines = (tmp_path / "car" / name).read_text(encoding="utf-8").splitlines()
        keys = [
            m for ln in lines if (m := re.fullmatch(r"# ([A-Za-z_][\w.]*|\"[^\"]+\") = ?(.*)", ln))
        ]
        assert len(keys) > 10, name
        for m in keys:
            tomllib.loads(f"{m.group(1)} = {m.group(2)}")  # raises on '# key =' with no value


def test_init_prints_a_command_that_runs_as_printed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder with a space: 'then run: evsim my car/scenario.toml' ran two arguments."""
    import shlex

    monkeypatch.chdir(tmp_path)
    assert cli.main(["init", "my car"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last == "next: edit 'my car/vehicle.toml', then run: evsim 'my car/scenario.toml'"
    argv = shlex.split(last.split("then run: ", 1)[1])
    assert argv == ["evsim", "my car/scenario.toml"]
    assert (tmp_path / argv[1]).is_file()


def test_init_from_a_vehicle_file_keeps_its_map_reachable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--from a vehicle file whose map path is relative to it (a probe: the path was copied
    as written, and the new vehicle file's map was not found beside it)."""
    from evsim.resources import data_dir

    car = tmp_path / "old"
    (car / "maps").mkdir(parents=True)
    shutil.copyfile(data_dir("motors") / "e2o_asm.csv", car / "maps" / "mine.csv")
    assert cli.main(["init", str(car / "start")]) == 0
    text = (car / "start" / "vehicle.toml").read_text(encoding="utf-8")
    (car / "car.toml").write_text(text.replace('map = "e2o_asm"', 'map = "maps/mine.csv"'))
    assert cli.main(["init", str(tmp_path / "new"), "--from", str(car / "car.toml")]) == 0
    capsys.readouterr()
    new = tmp_path / "new" / "vehicle.toml"
    assert f'map = "{car / "maps" / "mine.csv"}"' in new.read_text(encoding="utf-8")
    m = load_vehicle(str(new)).motor.efficiency_map
    assert m is not None
    assert m.efficiency.shape == load_vehicle("e2o").motor.efficiency_map.efficiency.shape


def test_init_never_overwrites(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "scenario.toml").write_text("# mine\n", encoding="utf-8")
    assert cli.main(["init", str(tmp_path)]) == 2
    line = _one_error(capsys)
    assert f"{tmp_path / 'scenario.toml'}: exists" in line
    assert (tmp_path / "scenario.toml").read_text("utf-8") == "# mine\n"
    assert not (tmp_path / "vehicle.toml").exists()  # nothing written at all
    assert cli.main(["init", str(tmp_path / "x"), "--from", "e2p"]) == 2
    assert 'did you mean "e2o"' in _one_error(capsys)


def test_the_vehicle_format_document_is_current() -> None:
    """docs/vehicles.md's reference tables are those of the spec (python tools/vehicle_doc.py)."""
    spec = importlib.util.spec_from_file_location("vehicle_doc", REPO / "tools" / "vehicle_doc.py")
    assert spec is not None
    assert spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    text = tool.DOC.read_text("utf-8")
    assert tool.rendered(text) == text, "run: python tools/vehicle_doc.py"
    for path in override_paths():  # every key is in it, by its last name
        assert f"| `{path.split('.')[-1]}` |" in text
    assert "e2o_asm" in starter_vehicle_toml("e2o")


# ------------------------------------------------------------------ evsim CYCLE.csv


def test_a_cycle_file_runs_directly_on_a_preset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    cycle = tmp_path / "commute.csv"
    shutil.copy(CORPUS / "cycles" / "ok.csv", cycle)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["commute.csv", "-q", *NO_EXTRAS]) == 0
    out = capsys.readouterr().out
    assert "commute.csv: a first look" in out
    doc = json.loads((tmp_path / "reports" / "commute" / "results.json").read_text("utf-8"))
    assert doc["scenario"]["file"] == str(cycle.resolve())  # the cycle is the scenario file
    assert doc["vehicle"]["name"] == "Mahindra e2o (Bhatt 2016)"  # the default preset
    (run,) = doc["runs"]
    assert set(run["range_km"]) == {"80", "100"}  # the default stops, SOC 0.2 and 0
    # repeated until the battery is empty: the run ends within one lap of the 100 % range,
    # and with a near-constant U0 the 100 % range is 100/80 of the 80 % one (2 %: the
    # pack's voltage sag and the lap granularity)
    lap_km = read_cycle_csv(cycle).distance_m / 1000.0
    assert run["distance_km"] == pytest.approx(run["range_km"]["100"], abs=lap_km)
    assert run["range_km"]["100"] / run["range_km"]["80"] == pytest.approx(1.25, rel=0.02)

    assert (
        cli.main(["commute.csv", "--vehicle", "bmw_i3_60ah", "--out", "i3", "-q", *NO_EXTRAS]) == 0
    )
    capsys.readouterr()
    doc = json.loads((tmp_path / "i3" / "results.json").read_text("utf-8"))
    assert doc["vehicle"]["name"] == "BMW i3 (60 Ah)"


def test_a_bundled_cycle_is_runnable_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli._scenario_path(Path("nedc")) == data_dir("cycles") / "nedc.csv"
    assert cli._scenario_path(Path("paper_e2o")) == data_dir("scenarios") / "paper_e2o.toml"
    assert cli.main(["nedcc", *NO_EXTRAS]) == 2
    line = _one_error(capsys)
    assert "no scenario file, bundled scenario or bundled cycle of that name" in line
    assert 'did you mean "nedc"' in line


def test_vehicle_option_needs_a_cycle_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([str(CORPUS / "scenarios" / "ok.toml"), "--vehicle", "e2o", *NO_EXTRAS]) == 2
    assert "--vehicle drives a cycle file" in _one_error(capsys)


# ------------------------------------------------------------------ --force


def test_another_scenario_files_outputs_need_force(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    ok = CORPUS / "scenarios" / "ok.toml"
    text = ok.read_text("utf-8").replace('"../', f'"{CORPUS}/scenarios/../')
    copy = tmp_path / "copy.toml"  # a copy that keeps name = "ok"
    copy.write_text(text, encoding="utf-8")
    assert cli.main([str(ok), "--out", "out", "-q", *NO_EXTRAS]) == 0
    before = (tmp_path / "out" / "results.json").read_bytes()
    capsys.readouterr()
    assert cli.main([str(copy), "--out", "out", "-q", *NO_EXTRAS]) == 2
    line = _one_error(capsys)
    assert str(ok.resolve()) in line
    assert str(copy.resolve()) in line
    assert "--force" in line
    assert (tmp_path / "out" / "results.json").read_bytes() == before  # untouched
    assert cli.main([str(copy), "--out", "out", "-q", "--force", *NO_EXTRAS]) == 0
    doc = json.loads((tmp_path / "out" / "results.json").read_text("utf-8"))
    assert doc["scenario"]["file"] == str(copy.resolve())
    assert cli.main([str(copy), "--out", "out", "-q", *NO_EXTRAS]) == 0  # same file again: fine
    capsys.readouterr()

    # a project folder copied (or moved) whole keeps its outputs: the same file name and
    # bytes, or the recorded file gone
    shutil.copytree(tmp_path, tmp_path / "moved", ignore=shutil.ignore_patterns("moved"))
    moved = tmp_path / "moved"
    assert cli.main([str(moved / "copy.toml"), "--out", str(moved / "out"), "-q", *NO_EXTRAS]) == 0
    # ... but a same-named file elsewhere with other content, its original still there, is not
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copytree(tmp_path / "out", other / "out")
    (other / "copy.toml").write_text(text.replace('name = "ok"', 'name = "ok"\ntitle = "x"'))
    assert cli.main([str(other / "copy.toml"), "--out", str(other / "out"), "-q", *NO_EXTRAS]) == 2
    assert str(copy.resolve()) in _one_error(capsys)


# ------------------------------------------------------------------ evsim schema


def test_schema_lists_every_parameter_path(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    over = schema["properties"]["vehicle"]["properties"]["overrides"]["properties"]
    assert list(over) == list(override_paths())
    assert over["vehicle.mass_kg"]["exclusiveMinimum"] == 0.0
    assert "[kg]" in over["vehicle.mass_kg"]["description"]
    assert over["battery.initial_soc"] == {
        **over["battery.initial_soc"],
        "exclusiveMinimum": 0.0,
        "maximum": 1.0,
    }
    run_over = schema["properties"]["runs"]["items"]["properties"]["overrides"]["properties"]
    assert run_over == over
    variation = schema["properties"]["variations"]["items"]["properties"]["parameter"]
    assert variation["enum"] == list(all_parameter_paths())
    assert "road.slope_pct" in variation["enum"]

    assert cli.main(["schema", "--parameters"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {ln.split()[0]: ln for ln in lines[2:] if ln and not ln.startswith(" ")}
    assert set(all_parameter_paths()) | set(override_paths()) <= set(rows)
    assert re.search(r"^vehicle\.mass_kg\s+kg\s+> 0\s+required\s+all\s", rows["vehicle.mass_kg"])
    assert re.search(r"\s%\s+>= -100 and <= 100\s", rows["road.slope_pct"])


# ------------------------------------------------------------------ summary and progress


def test_table_columns_fit_their_content_and_wrap_never_cuts() -> None:
    long = "cycle /a/very/long/folder/name/of/someone/elses/commute_to_work_and_back.csv"
    rows = [["japanese_1015cycle", long, "81.98"], ["a", "cycle jp1015", "102.65"]]
    lines = cli._table(["run", "input", "range"], rows, "<<>", wrap={1: 40})
    assert lines[0].index("input") == len("japanese_1015cycle") + 2  # widened, two apart
    cont = [ln for ln in lines[1:] if ln.startswith(" ")]
    assert cont  # the long input continues on the next line(s)
    text = " ".join(ln[20:60].strip() for ln in lines[1:-1])
    assert text.replace(" ", "") == long.replace(" ", "")  # every character kept
    # right-aligned numbers end in the same column
    ends = {
        ln.rstrip().__len__() for ln in lines if ln.rstrip().endswith(("range", "81.98", "102.65"))
    }
    assert len(ends) == 1


def test_the_summary_labels_both_energies(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main([str(CORPUS / "scenarios" / "ok.toml"), "--out", "out", *NO_EXTRAS]) == 0
    out = capsys.readouterr().out.splitlines()
    run = json.loads((tmp_path / "out" / "results.json").read_text("utf-8"))["runs"][0]
    header = next(ln for ln in out if ln.startswith("run "))
    assert header.split("  ")[0] == "run"
    assert "Wh/km terminals" in header
    assert "Wh/km cells" in header
    assert "paper" not in header  # no reference, no reference columns
    row = next(ln for ln in out if ln.startswith("base "))
    assert row.split()[-2:] == [
        f"{run['energy_wh_per_km']:.1f}",
        f"{run['energy_cell_wh_per_km']:.1f}",
    ]
    # the cells give more than the terminals (the pack's own I^2 R loss)
    assert run["energy_cell_wh_per_km"] > run["energy_wh_per_km"]


def test_claims_print_grouped_by_source(capsys: pytest.CaptureFixture[str]) -> None:
    claims = [
        {"claim": "A", "holds": True, "evsim": "1", "source": "paper"},
        {"claim": "B", "holds": False, "evsim": "2", "source": "evsim"},
        {"claim": "C", "holds": True, "evsim": "3"},  # no source: the paper's
    ]
    sr = SimpleNamespace(
        scenario=SimpleNamespace(title="t"),
        warnings=[],
        runs=[],
        variations=[],
        claims=claims,
        studies=[],
    )
    cli._print_summary(sr, Path("out"), [], 0.0, {}, 0.0)
    out = capsys.readouterr().out
    paper = out.index("claims of the paper:")
    own = out.index("evsim's own inferences:")
    assert paper < out.index("[holds] A: 1") < out.index("[holds] C: 3") < own
    assert own < out.index("[FAILS] B: 2")


def test_progress_names_each_output_stage_on_a_terminal_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    ok = str(CORPUS / "scenarios" / "ok.toml")
    monkeypatch.setattr(cli.sys.stderr, "isatty", lambda: True)
    assert cli.main([ok, "--out", "out", *NO_EXTRAS]) == 0
    err = capsys.readouterr().err
    assert "  writing results.json" in err
    assert "  writing the time series (Parquet)" in err
    monkeypatch.setattr(cli.sys.stderr, "isatty", lambda: False)
    assert cli.main([ok, "--out", "out", *NO_EXTRAS]) == 0
    assert capsys.readouterr().err == ""  # piped: plain, nothing but errors
    # the report's stages, as render_report records them
    said: list[str] = []
    progress = cli._ReportProgress(said.append, html=True, pdf=True)
    for stage in ("context", "figures", "html", "pdf", "total"):
        progress[stage] = 0.1
    assert said == [
        "  drawing the figures",
        "  writing report.html",
        "  writing report.pdf (Typst)",
    ]


# ------------------------------------------------------------------ evsim view


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "recording.rrd").write_bytes(b"RRF2")  # never opened: the viewer is not started
    return out


def test_view_starts_the_viewer_on_this_machine_only(
    recording: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import subprocess

    calls: list[list[str]] = []
    monkeypatch.setattr(subprocess, "call", lambda argv: calls.append(argv) or 0)
    monkeypatch.setattr(cli, "_display_problem", lambda: None)  # a display that answers
    assert cli.main(["view", str(recording)]) == 0
    (argv,) = calls
    assert argv[1:] == ["--bind", "127.0.0.1", str(recording / "recording.rrd")]
    assert cli.main(["view", str(recording / "recording.rrd")]) == 0
    assert calls[1][-1] == str(recording / "recording.rrd")


def test_view_without_a_display_or_a_recording_is_one_line(
    recording: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import subprocess

    monkeypatch.setattr(subprocess, "call", lambda argv: pytest.fail(f"viewer started: {argv}"))
    monkeypatch.setattr(cli.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli.main(["view", str(recording)]) == 2
    assert "no display" in _one_error(capsys)
    monkeypatch.setenv("DISPLAY", ":0")
    assert cli.main(["view", str(CORPUS / "scenarios" / "ok.toml")]) == 2
    assert "not a Rerun recording" in _one_error(capsys)
    assert cli.main(["view", str(recording.parent)]) == 2  # a folder without recording.rrd
    assert "no recording.rrd" in _one_error(capsys)


def test_view_needs_a_display_that_answers(
    recording: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """BUG (probe): a stale DISPLAY (an ended SSH forwarding, a display with no X server)
    started the viewer, which failed with exit 1 and a page of its own log. Now the display
    must answer: one line, exit 2, naming what was tried; a socket that listens will do."""
    import socket
    import subprocess

    calls: list[list[str]] = []
    monkeypatch.setattr(subprocess, "call", lambda argv: calls.append(argv) or 0)
    monkeypatch.setattr(cli.sys, "platform", "linux")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("DISPLAY", ":9999")
    assert cli.main(["view", str(recording)]) == 2
    assert "DISPLAY=':9999': no X server answers at /tmp/.X11-unix/X9999" in _one_error(capsys)
    with socket.socket() as server:  # an X server by TCP, as SSH forwards one: port 6000 + n
        for n in range(100, 400):
            try:
                server.bind(("127.0.0.1", 6000 + n))
                break
            except OSError:
                continue
        server.listen()
        monkeypatch.setenv("DISPLAY", f"127.0.0.1:{n}.0")
        assert cli.main(["view", str(recording)]) == 0
    monkeypatch.delenv("DISPLAY")
    monkeypatch.setenv("WAYLAND_DISPLAY", str(recording / "no-compositor"))
    assert cli.main(["view", str(recording)]) == 2
    assert "no compositor at" in _one_error(capsys)
    with socket.socket(socket.AF_UNIX) as compositor:
        compositor.bind(str(recording / "wayland-0"))
        compositor.listen()
        monkeypatch.setenv("WAYLAND_DISPLAY", str(recording / "wayland-0"))
        assert cli.main(["view", str(recording)]) == 0
    assert len(calls) == 2


def test_a_table_of_the_vehicle_can_be_overridden_as_schema_parameters_lists_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """BUG (probe): 'evsim schema --parameters' lists battery.ocv_table.soc and .ocv_v as
    overrides, but [vehicle.overrides] took only numbers, strings and booleans. A list is
    now checked against the vehicle's own key, and the overridden table is the one used:
    a flat 350 V OCV table gives 350 V at every step."""
    head = '[vehicle]\npreset = "bmw_i3_60ah"\n[vehicle.overrides]\n'
    run = '[[runs]]\nid = "u"\ncycle = "udds"\nstop = { laps = 1 }\n'
    (tmp_path / "table.toml").write_text(
        head
        + '"battery.ocv_table.soc" = [0.0, 1.0]\n"battery.ocv_table.ocv_v" = [350.0, 350.0]\n'
        + run
    )
    (tmp_path / "bad.toml").write_text(head + '"battery.ocv_table.soc" = [0.0, "x"]\n' + run)
    assert cli.main(["validate", str(tmp_path / "bad.toml")]) == 2
    assert "expected a number, string, boolean or list of numbers" in _one_error(capsys)
    assert (
        cli.main([str(tmp_path / "table.toml"), "--out", str(tmp_path / "o"), "-q", *NO_EXTRAS])
        == 0
    )
    u = np.asarray(pl.read_parquet(tmp_path / "o" / "timeseries" / "u.parquet")["battery_ocv_v"])
    assert u.size > 1000
    assert np.all(u == 350.0)  # the bundled i3's OCV rises with SOC: this is the override's


def test_an_override_of_the_efficiency_model_replaces_the_files() -> None:
    """A probe: 'motor.constant_efficiency' over a map was 'efficiency given 2 ways'."""

    v = load_vehicle("e2o", {"motor.constant_efficiency": 0.9})
    assert v.motor.constant_efficiency == 0.9
    assert v.motor.efficiency_map is None
    lm = {
        "motor.loss_model.copper_w_per_nm2": 1.8,
        "motor.loss_model.iron_w_per_radps": 0.003,
        "motor.loss_model.windage_w_per_radps3": 0.0,
        "motor.loss_model.constant_w": 450.0,
        "motor.loss_model.base_speed_rpm": 4000.0,
    }
    v = load_vehicle("e2o", lm)
    assert v.motor.loss_model is not None
    assert v.motor.efficiency_map is None
    with pytest.raises(ScenarioError, match="the overrides give the motor 2 efficiency models"):
        load_vehicle("e2o", {**lm, "motor.constant_efficiency": 0.9})
