"""Unit checks of the readers' guards against hostile inputs (issue 16, items 4-6).

The CLI corpus (``tests/cli/test_bad_inputs.py``) holds one case per fault; these
tests pin the bounds themselves: where a limit starts, that the value at the
limit still passes, and the helpers the messages rely on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evsim.errors import CycleError, MapError, ScenarioError
from evsim.inputs.cycles import MAX_ACCELERATION_MPS2, MAX_STEP_S, read_cycle_csv
from evsim.inputs.motor_maps import read_map_csv
from evsim.inputs.spec import MAX_NESTING, nesting_depth, quotable, resolve_path
from evsim.inputs.vehicle import read_toml
from evsim.runs.runner import _id_number

BASE_MAP = "speed_rpm,torque_nm,efficiency\n0,0,0.7\n0,30,0.8\n7000,0,0.7\n7000,30,0.8\n"


def _write(tmp_path: Path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_a_step_of_exactly_the_limit_passes_and_one_beyond_it_does_not(tmp_path: Path) -> None:
    ok = read_cycle_csv(_write(tmp_path, f"time_s,speed_kmh\n0,0\n{MAX_STEP_S:g},0\n", "a.csv"))
    assert ok.duration_s == 3600.0
    with pytest.raises(CycleError, match=r"row 3, column time_s: a step of 3600\.5 s"):
        read_cycle_csv(_write(tmp_path, "time_s,speed_kmh\n0,0\n3600.5,0\n", "b.csv"))


def test_an_acceleration_of_exactly_the_limit_passes(tmp_path: Path) -> None:
    # 15 m/s^2 for 2 s: 0 -> 30 m/s (108 km/h); speed_mps keeps the numbers exact
    ok = read_cycle_csv(_write(tmp_path, "time_s,speed_mps\n0,0\n2,30\n", "a.csv"))
    assert float(np.diff(ok.speed_mps)[0] / np.diff(ok.time_s)[0]) == MAX_ACCELERATION_MPS2
    # braking counts the same: 30 -> 0 m/s in 1.9 s is 15.8 m/s^2
    with pytest.raises(CycleError, match=r"row 4, column speed_mps: an acceleration of 15\.78"):
        read_cycle_csv(_write(tmp_path, "time_s,speed_mps\n0,30\n2,30\n3.9,0\n", "b.csv"))


def test_a_speed_of_exactly_the_limit_passes(tmp_path: Path) -> None:
    # 0 -> 500 km/h (138.9 m/s) in 10 s is 13.9 m/s^2, within the acceleration bound
    ok = read_cycle_csv(_write(tmp_path, "time_s,speed_kmh\n0,0\n10,500\n", "a.csv"))
    assert ok.max_speed_mps * 3.6 == pytest.approx(500.0, rel=1e-15)
    with pytest.raises(CycleError, match=r"row 3, column speed_kmh: speed above"):
        read_cycle_csv(_write(tmp_path, "time_s,speed_kmh\n0,0\n10,500.1\n", "b.csv"))


@pytest.mark.parametrize("digits", ["\u0662\u0660", "\uff12\uff10", "\u0968\u0966"])
def test_digits_of_other_scripts_are_not_numbers(tmp_path: Path, digits: str) -> None:
    # Python's float() reads all three as 20.0
    assert float(digits) == 20.0
    cycle = f"time_s,speed_kmh\n0,0\n5,{digits}\n"
    with pytest.raises(CycleError, match="row 3, column speed_kmh: not a number"):
        read_cycle_csv(_write(tmp_path, cycle, "c.csv"))
    with pytest.raises(MapError, match="row 3, column torque_nm: not a number"):
        read_map_csv(_write(tmp_path, BASE_MAP.replace("0,30,0.8", f"0,{digits},0.8"), "m.csv"))


def test_a_map_with_a_byte_order_mark_is_the_same_map(tmp_path: Path) -> None:
    plain = read_map_csv(_write(tmp_path, BASE_MAP, "plain.csv"))
    bom = read_map_csv(_write(tmp_path, "\ufeff" + BASE_MAP, "bom.csv"))
    np.testing.assert_array_equal(bom.efficiency, plain.efficiency)
    np.testing.assert_array_equal(bom.torque_nm, [0.0, 30.0])


def test_a_map_named_as_a_cycle_is_called_a_map(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match=r"a motor map \(speed_rpm,torque_nm,efficiency\)"):
        read_cycle_csv(_write(tmp_path, "\ufeff" + BASE_MAP, "m.csv"))


def test_headers_are_quoted_only_when_they_look_like_ours() -> None:
    assert quotable(["rpm", "nm", "eta"])
    assert quotable(["0"])
    assert quotable([""])
    assert not quotable(["root:$6$hash:19000:0:99999:7:::"])
    assert not quotable(["x" * 41])


def test_nesting_depth_counts_tables_and_arrays_without_recursion() -> None:
    assert nesting_depth(1) == 0
    assert nesting_depth({"a": [1, {"b": 2}]}) == 3
    deep: list[object] = []
    for _ in range(100_000):  # far past the interpreter's recursion limit
        deep = [deep]
    assert nesting_depth(deep) == MAX_NESTING + 1  # stops once it is too deep


def test_toml_nested_past_the_limit_is_one_error(tmp_path: Path) -> None:
    n = MAX_NESTING - 1  # the top table and 31 arrays: exactly the limit
    ok = _write(tmp_path, "x = " + "[" * n + "]" * n + "\n", "ok.toml")
    assert nesting_depth(read_toml(ok)) == MAX_NESTING
    deep = _write(tmp_path, "x = " + "[" * 5000 + "]" * 5000 + "\n", "deep.toml")
    with pytest.raises(ScenarioError, match=f"nested more than {MAX_NESTING} deep"):
        read_toml(deep)


def test_a_dotted_key_past_the_limit_is_refused_before_parsing(tmp_path: Path) -> None:
    """32 parts are refused with the line (tomllib is quadratic in them); 31 parse; quoted
    parts count, dots in strings and comments do not."""
    parts = ".".join(["a"] * (MAX_NESTING - 1))
    ok = _write(tmp_path, f'# {"b." * 100}\nn = "{"c." * 100}"\n[{parts}]\nx = 1\n', "ok.toml")
    assert nesting_depth(read_toml(ok)) == MAX_NESTING
    for key in (f"[{parts}.z]", f'[{parts}."z"]', f"{parts} . z = 1", f"y = {{ {parts}.z = 1 }}"):
        deep = _write(tmp_path, f"n = 1\n\n{key}\n", "deep.toml")
        with pytest.raises(
            ScenarioError, match=f"line 3: a dotted key of more than {MAX_NESTING - 1} parts"
        ):
            read_toml(deep)


@pytest.mark.parametrize(
    ("where", "key", "n", "limit"),
    [
        # each threshold a column of the range tables (5,000: 12 s and 0.7 GB of report)
        ("[stop]\nsoc = [{items}]\n", "stop.soc", 102, 101),
        # each slope a top-speed search (11 ms) and a row
        ("[performance]\nslopes_pct = [{items}]\n", "performance.slopes_pct", 101, 100),
    ],
    ids=["soc_thresholds", "slopes"],
)
def test_lists_that_cost_per_item_have_a_length_limit(tmp_path, where, key, n, limit) -> None:
    from evsim.inputs.scenario import load_scenario

    items = ", ".join(f"{0.9 - i / 200:.4f}" for i in range(n))
    run = '[[runs]]\nid = "a"\ncycle = "nedc"\n'
    for count, ok in ((limit, True), (n, False)):
        text = '[scenario]\nname = "l"\n' + where.format(items=items.rsplit(", ", n - count)[0])
        p = _write(tmp_path, text + run, "l.toml")
        if ok:
            load_scenario(p)
            continue
        with pytest.raises(ScenarioError) as err:
            load_scenario(p)
        msg = str(err.value)
        assert f"{key}: a list of {n} items" in msg
        assert f"expected a list of at most {limit} item(s)" in msg


def test_a_run_has_at_most_ten_thousand_events(tmp_path: Path) -> None:
    """50,000 events in one NEDC lap took 13 s and 0.8 GB of simulation."""
    from evsim.inputs.scenario import load_scenario

    ev = "[[runs.events]]\nat_time_s = 1\nset = { auxiliary_w = 1 }\n"
    head = '[scenario]\nname = "e"\n[[runs]]\nid = "a"\ncycle = "nedc"\n'
    assert len(load_scenario(_write(tmp_path, head + ev * 10_000, "e.toml")).runs[0].events) == (
        10_000
    )
    with pytest.raises(ScenarioError, match=r"runs\[0\]\.events: a list of 10001 items"):
        load_scenario(_write(tmp_path, head + ev * 10_001, "e.toml"))


@pytest.mark.parametrize(
    ("row", "column", "value"),
    [("2000000,10,0.9", "speed_rpm", "2000000"), ("10,-1e300,0.9", "torque_nm", "-1e300")],
)
def test_a_map_beyond_any_motor_is_refused(tmp_path: Path, row, column, value) -> None:
    """An axis of 1e300 was read, and overflowed the recording's float32 (a warning on
    stderr); both readers, numpy's and the row-by-row one, refuse it with the row."""
    rows = ["0,0,0.5", "0,10,0.5", "10,0,0.5", "10,10,0.5", row]
    for comment in ("", "# a comment\n"):  # a comment is blanked by the fast reader
        p = _write(
            tmp_path, comment + "speed_rpm,torque_nm,efficiency\n" + "\n".join(rows), "m.csv"
        )
        with pytest.raises(MapError) as err:
            read_map_csv(p)
        msg = str(err.value)
        assert f"row {6 + bool(comment)}, column {column}: beyond any traction motor" in msg
        assert f"got '{value}'" in msg
        assert "at most 1,000,000" in msg


def test_a_toml_file_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    """Windows Notepad saves UTF-8 with a BOM: it was 'TOML syntax error: Invalid
    statement' on line 1 (cycle and map CSVs took it). A bad byte after it is still
    located in the file's own offsets."""
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf# a comment\n[scenario]\nname = 'b'\n")
    assert read_toml(p) == {"scenario": {"name": "b"}}
    p.write_bytes(b"\xef\xbb\xbfx = 1\n\xff\n")
    with pytest.raises(ScenarioError, match=r"byte 0xff at byte offset 9\)"):
        read_toml(p)


def test_a_symbolic_link_loop_is_an_input_error(tmp_path: Path) -> None:
    (tmp_path / "a").symlink_to("b")
    (tmp_path / "b").symlink_to("a")
    with pytest.raises(CycleError, match="a symbolic link loop"):
        resolve_path(tmp_path / "a", error=CycleError, key="cycle")


@pytest.mark.parametrize(
    ("value", "text"),
    [(10.5, "10.5"), (1140.0, "1140"), (0.26, "0.26"), (10.5000001, "10.5000001"), (1e-7, "1e-07")],
)
def test_run_ids_keep_every_digit_that_tells_values_apart(value: float, text: str) -> None:
    assert _id_number(value) == text
    assert float(_id_number(value)) == value


def test_a_trip_logged_with_a_subnormal_current_gets_its_report(tmp_path: Path) -> None:
    """BUG (probe): a log whose current is 1e-320 A on every row measures 3.2e-319 Wh; the
    energy deviation overflowed to inf and the report's figure crashed (exit 1, axis limits
    NaN or Inf). A change against such a reference has no per cent: None, as against 0."""
    from evsim.cli import main
    from evsim.inputs.cycles import bundled_trip_file
    from evsim.runs.results import pct_change

    assert pct_change(1.0, 3.2e-319) is None
    assert pct_change(1.0, 0.0) is None
    assert pct_change(3.0, 2.0) == 50.0
    lines = bundled_trip_file("tum_i3/TripA03").read_text(encoding="utf-8").splitlines()[:301]
    col = lines[0].split(",").index("battery_current_a")
    rows = [
        ",".join("1e-320" if i == col else x for i, x in enumerate(ln.split(",")))
        for ln in lines[1:]
    ]
    (tmp_path / "trip.csv").write_text("\n".join([lines[0], *rows]) + "\n", encoding="utf-8")
    (tmp_path / "s.toml").write_text(
        '[vehicle]\npreset = "bmw_i3_60ah"\n[[runs]]\nid = "t"\ncycle = "trip.csv"\n'
        'repeat = false\nloads = { hvac = "measured" }\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert main([str(tmp_path / "s.toml"), "--out", str(out), "--no-rrd", "--no-pdf", "-q"]) == 0
    assert "Validation against measured trips" in (out / "report.html").read_text(encoding="utf-8")


def test_a_logged_climb_steeper_than_the_driven_grade_is_said(tmp_path: Path) -> None:
    """A log rising 2 m a second (a probe: 197 intervals over 15 %) is driven at the clipped
    grade, so the run climbs less than the log's profile, which the docs say the grade
    integrates back to: the run now says so, with the count; the bundled trips do not clip."""
    from evsim.inputs.cycles import bundled_trip_file
    from evsim.inputs.scenario import load_scenario
    from evsim.pipeline import run_scenario

    lines = bundled_trip_file("tum_i3/TripA03").read_text(encoding="utf-8").splitlines()[:301]
    col = lines[0].split(",").index("elevation_m")
    rows = [
        ",".join(f"{500 + 2 * k}" if i == col else x for i, x in enumerate(ln.split(",")))
        for k, ln in enumerate(lines[1:])
    ]
    (tmp_path / "trip.csv").write_text("\n".join([lines[0], *rows]) + "\n", encoding="utf-8")
    (tmp_path / "s.toml").write_text(
        '[vehicle]\npreset = "bmw_i3_60ah"\n[[runs]]\nid = "t"\ncycle = "trip.csv"\n'
        "repeat = false\n",
        encoding="utf-8",
    )
    (o,) = run_scenario(load_scenario(tmp_path / "s.toml")).runs
    clipped = o.cycle.measured.elevation.clipped
    assert clipped > 100
    said = [w for w in o.warnings() if "steeper than +-15 %" in w]
    assert said == [
        f"{tmp_path / 'trip.csv'}: the filtered elevation is steeper than +-15 % on {clipped} "
        "interval(s): the grade is clipped there, so the run climbs less than the log's "
        "profile (measured.elevation in results.json)"
    ]
