"""The Rerun recording, read back: every column of every run bit for bit at the same
integer-ns times, every event, the lanes, the map, the properties, the blueprint, and a
file that verifies."""

from __future__ import annotations

import copy
import dataclasses
import os
import subprocess
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa  # type: ignore[import-untyped]
import pytest
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from evsim import __version__
from evsim.output import recording as R
from evsim.runs.results import RunOutcome, ScenarioResult, results_document


@dataclasses.dataclass
class Readback:
    """The recording's chunks by entity path (the recording store only)."""

    temporal: dict[str, list[pa.RecordBatch]]
    static: dict[str, list[pa.RecordBatch]]

    def times(self, entity: str, timeline: str) -> np.ndarray:
        """A timeline of an entity's temporal rows as int64 (ns or mm), in logging order."""
        parts = [b.column(timeline) for b in self.temporal[entity]]
        return pa.chunked_array(parts).combine_chunks().cast(pa.int64()).to_numpy()

    def column(self, entity: str, component: str) -> Any:
        """A component of an entity's temporal rows (an Arrow array), in logging order."""
        parts = [b.column(component) for b in self.temporal[entity]]
        return pa.chunked_array(parts).combine_chunks()


@pytest.fixture(scope="module")
def readback(paper_recording: Any) -> Readback:
    reader = RrdReader(paper_recording.path)
    (store,) = reader.recordings()
    temporal: dict[str, list[pa.RecordBatch]] = {}
    static: dict[str, list[pa.RecordBatch]] = {}
    for chunk in reader.stream(store=store):
        target = static if chunk.is_static else temporal
        target.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return Readback(temporal, static)


def _outcomes(sr: ScenarioResult) -> Iterator[tuple[RunOutcome, str]]:
    outcomes = [*sr.runs, *sr.variation_runs]
    yield from zip(outcomes, R.run_keys(outcomes), strict=True)


def _bits(x: np.ndarray) -> np.ndarray:
    """The float64 bit patterns (NaN-safe, -0.0 distinct from 0.0)."""
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


def _lists(arr: pa.Array, width: int) -> np.ndarray:
    """list<double> with ``width`` items per row -> (rows, width)."""
    offsets = arr.offsets.to_numpy()
    assert np.all(np.diff(offsets) == width)
    return arr.flatten().to_numpy(zero_copy_only=False).reshape(-1, width)


# --------------------------------------------------------------------------- units


def test_time_ns_rounds_instead_of_truncating() -> None:
    # 2.05 s * 1e9 = 2049999999.9999998: a cast gives 2049999999 ns
    t = np.array([2.05, 1.0, 9280.493477838158, 1e-9 * 3])
    assert np.array_equal(R.time_ns(t), [2_050_000_000, 1_000_000_000, 9_280_493_477_838, 3])
    assert (t * 1e9).astype(np.int64)[0] == 2_049_999_999  # what the rounding avoids
    assert np.array_equal(R.distance_mm([0.0004, 0.0006, 84638.76206907489]), [0, 1, 84638762])


def test_series_names_carry_their_units() -> None:
    # display units are the report's: km/h, kW, kN, km, kWh, SOC in %
    assert R.series_label("battery_power_w") == "battery power [kW]"
    assert R.series_label("acceleration_mps2") == "acceleration [m/s²]"
    assert R.series_label("motor_torque_nm") == "motor torque [N·m]"
    assert R.series_label("speed_mps") == "speed [km/h]"
    assert R.series_label("force_shaft_n") == "force shaft [kN]"
    assert R.series_label("distance_m") == "distance [km]"
    assert R.series_label("energy_cell_j") == "energy cell [kWh]"
    assert R.series_label("soc") == "soc [%]"
    assert R.series_label("dt_s") == "dt [s]"
    assert R.unit_of("shaft_speed_rpm") == "rpm"
    assert R.unit_of("motor_efficiency") is None


def test_a_c_suffix_is_a_temperature_only_where_the_name_says_so() -> None:
    """``_c``: coulombs for a charge, degrees Celsius for a temperature (issue 14.10)."""
    assert R.series_label("charge_drawn_c") == "charge drawn [C]"
    assert R.series_label("battery_temperature_c") == "battery temperature [°C]"
    assert R.series_label("ambient_temperature_c") == "ambient temperature [°C]"
    assert R.unit_of("heating_threshold_c") == "°C"
    assert R.unit_of("charge_drawn_c") == "C"


def test_display_values_are_the_si_values_scaled() -> None:
    # 25 m/s = 90 km/h; 1500 W = 1.5 kW; 3.6 MJ = 1 kWh; 12.5 km; SOC 0.8 = 80 %
    assert R.display_values("speed_mps", [25.0])[0] == pytest.approx(90.0, rel=1e-15)
    assert R.display_values("battery_power_w", [1500.0])[0] == pytest.approx(1.5, rel=1e-15)
    assert R.display_values("energy_cell_j", [3.6e6])[0] == pytest.approx(1.0, rel=1e-15)
    assert R.display_values("distance_m", [12500.0])[0] == pytest.approx(12.5, rel=1e-15)
    assert R.display_values("soc", [0.8])[0] == pytest.approx(80.0, rel=1e-15)
    v = np.array([1.0, 2.0])
    assert R.display_values("motor_speed_rpm", v) is not None
    assert np.array_equal(R.display_values("motor_speed_rpm", v), v)  # not scaled


def test_event_text_gives_the_distance_in_km() -> None:
    assert R.event_text("threshold", "SOC 80 % consumed", 0.2, 8017784.0 / 1000.0) == (
        "threshold: SOC 80 % consumed (SOC 0.2000, at 8.018 km)"
    )


def test_run_keys_are_unique() -> None:
    @dataclasses.dataclass
    class Run:
        id: str

    runs = [Run("a"), Run("b"), Run("a"), Run("a")]
    assert R.run_keys(runs) == ["a", "b", "a~2", "a~3"]  # type: ignore[arg-type]
    assert (
        R.run_path("nedc@drivetrain.gear_ratio=10.5") == r"/runs/nedc\@drivetrain.gear_ratio\=10.5"
    )


def test_every_column_has_one_place(paper_result: ScenarioResult) -> None:
    for o, _ in _outcomes(paper_result):
        s = o.result.series
        assert s
        lay = R.signal_layout(s)
        placed = [c for sig in lay.signals for c in sig.columns] + [ln.column for ln in lay.lanes]
        assert sorted(placed) == sorted(s), o.id
        entities = [sig.entity for sig in lay.signals] + [ln.entity for ln in lay.lanes]
        assert len(entities) == len(set(entities)), o.id
        for sig in lay.signals:
            # one entity, one kind: states drawn linearly, flows as steps
            assert {R.is_state(c) for c in sig.columns} == {sig.state}
            comp = sig.entity.split("/")[0]
            assert comp in R.COMPONENTS
            assert all(R.component_of(c) == comp for c in sig.columns)
        assert lay.lanes[0] == R.Lane(R.MODE_LANE, "mode")


# --------------------------------------------------------------------------- read back


def test_every_signal_of_every_run_is_bit_exact_at_every_step(
    paper_result: ScenarioResult, readback: Readback
) -> None:
    """Each entity logs a subset of the steps (first and last always), and at every step
    the viewer's latest-at value is the step's, bit for bit; a step left out repeats both
    neighbours (every column of the entity), so every way of drawing it is unchanged."""
    n_checked = 0
    logged = total = 0
    for o, key in _outcomes(paper_result):
        s = o.result.series
        assert s is not None
        t_ns = R.time_ns(s["time_s"])
        d_mm = R.distance_mm(s["distance_m"])
        for sig in R.signal_layout(s).signals:
            entity = f"{R.run_path(key)}/{sig.entity}"
            assert len(readback.temporal[entity]) == 1, f"{entity}: one chunk, one send_columns"
            t_log = readback.times(entity, R.TIME_TIMELINE)
            rows = np.searchsorted(t_ns, t_log)
            assert np.array_equal(t_ns[rows], t_log), f"{entity}: logged at step ends only"
            assert np.all(np.diff(rows) > 0), entity
            assert rows[0] == 0, entity
            assert rows[-1] == len(t_ns) - 1, entity
            assert np.array_equal(readback.times(entity, R.DISTANCE_TIMELINE), d_mm[rows]), entity
            logged += len(rows)
            total += len(t_ns)
            # the latest-at row of every step: the last logged at or before it
            at = np.searchsorted(t_log, t_ns, side="right") - 1
            values = _lists(readback.column(entity, "Scalars:scalars"), len(sig.columns))
            left_out = np.setdiff1d(np.arange(len(t_ns)), rows)
            shown_all = []
            for i, c in enumerate(sig.columns):
                expected = np.asarray(s[c])
                shown = R.display_values(c, expected)  # the display unit: one multiplication
                shown_all.append(_bits(shown))
                assert np.array_equal(_bits(values[at, i]), _bits(shown)), f"{o.id}: {c}"
                if expected.dtype.kind in "iu" and R.display_unit(c)[1] == 1.0:
                    # integers survive the float64 exactly
                    assert np.array_equal(values[at, i].astype(expected.dtype), expected)
                n_checked += 1
            bits = np.column_stack(shown_all)
            assert np.array_equal(bits[left_out], bits[left_out - 1]), entity
            assert np.array_equal(bits[left_out], bits[left_out + 1]), entity
            # names (with units) and interpolation, logged once, static
            (style,) = readback.static[entity]
            names = style.column("SeriesLines:names").to_pylist()[0]
            assert names == [R.series_label(c) for c in sig.columns]
    series = [o.result.series for o, _ in _outcomes(paper_result) if o.result.series]
    assert n_checked == sum(len(s) - len(R.signal_layout(s).lanes) for s in series)
    # the paper's standstills, cruises and constant signals: well under the full rows
    assert logged < 0.75 * total, (logged, total)


def test_a_constant_speed_run_logs_its_constant_signals_at_their_ends(
    paper_result: ScenarioResult, readback: Readback
) -> None:
    (o, key), *_ = [(o, k) for o, k in _outcomes(paper_result) if o.id == "const50"]
    s = o.result.series
    assert s is not None
    lay = R.signal_layout(s)
    # the constant speed is held from the first step on: mean speed, acceleration and
    # mass (the vehicle entity) never change, and the entity logs the run's two ends
    (veh,) = [g for g in lay.signals if "mass_kg" in g.columns]
    assert all(len(np.unique(s[c])) == 1 for c in veh.columns), veh.columns
    t_log = readback.times(f"{R.run_path(key)}/{veh.entity}", R.TIME_TIMELINE)
    assert t_log.tolist() == [R.time_ns(s["time_s"])[0], R.time_ns(s["time_s"])[-1]]
    assert len(s["time_s"]) > 9000


def test_kept_rows_keeps_the_ends_changes_and_signed_zeros() -> None:
    v = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, -0.0, 0.0, 0.0, 0.0])
    keep = R.kept_rows(v)
    assert keep is not None
    assert np.flatnonzero(keep).tolist() == [0, 2, 3, 6, 7, 8, 10]
    # two columns: a row goes only where both repeat
    two = np.column_stack([v, np.arange(len(v), dtype=np.float64) // 5])
    keep2 = R.kept_rows(two)
    assert keep2 is not None
    assert np.flatnonzero(keep2).tolist() == [0, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    assert R.kept_rows(np.arange(5.0)) is None  # nothing repeats: every row
    assert R.kept_rows(np.ones(2)) is None


def test_mode_and_flags_are_lanes_that_change_at_step_starts(
    paper_result: ScenarioResult, readback: Readback
) -> None:
    for o, key in _outcomes(paper_result):
        s = o.result.series
        assert s is not None
        t_end = R.time_ns(s["time_s"])
        t_start = np.concatenate([R.time_ns([s["time_s"][0] - s["dt_s"][0]]), t_end[:-1]])
        for lane in R.signal_layout(s).lanes:
            entity = f"{R.run_path(key)}/{lane.entity}"
            t_change = readback.times(entity, R.TIME_TIMELINE)
            states = np.array(
                [x[0] for x in readback.column(entity, "StateChange:state").to_pylist()]
            )
            assert np.all(np.diff(t_change) > 0)
            assert np.isin(t_change, t_start).all()
            # the state of every step: the last change at or before the step's start
            at = np.searchsorted(t_change, t_start, side="right") - 1
            expected, possible = R.lane_states(lane.column, s[lane.column])
            assert np.array_equal(states[at], expected), f"{o.id}: {lane.column}"
            (config,) = readback.static[entity]
            assert config.column("StateConfiguration:values").to_pylist()[0] == possible


def test_every_event_of_results_json_is_logged_with_its_level(
    paper_result: ScenarioResult, readback: Readback
) -> None:
    doc = results_document(paper_result)
    summaries = {r["id"]: r for r in doc["runs"]}
    n = 0
    for o, key in _outcomes(paper_result):
        # results.json holds the scenario's runs; variation runs serialise the same way
        events = summaries[o.id]["events"] if o.variant_of is None else o.summary()["events"]
        entity = f"{R.run_path(key)}/events"
        logged = list(
            zip(
                readback.times(entity, R.TIME_TIMELINE).tolist(),
                [x[0] for x in readback.column(entity, "TextLog:level").to_pylist()],
                [x[0] for x in readback.column(entity, "TextLog:text").to_pylist()],
                readback.times(entity, R.DISTANCE_TIMELINE).tolist(),
                strict=True,
            )
        )
        wanted = [
            (
                int(R.time_ns([e["time_s"]])[0]),
                e["level"],
                R.event_text(e["kind"], e["message"], e["soc"], e["distance_km"] * 1000.0),
                int(R.distance_mm([e["distance_km"] * 1000.0])[0]),
            )
            for e in events
        ]
        assert Counter(x[:3] for x in logged) == Counter(x[:3] for x in wanted), o.id
        # the distance, to the mm (results.json holds km: one more rounding)
        got, want = sorted(logged), sorted(wanted)
        assert all(abs(a[3] - b[3]) <= 1 for a, b in zip(got, want, strict=True)), o.id
        n += len(events)
    kinds = {e.kind for o, _ in _outcomes(paper_result) for e in o.result.events}
    assert {"soc_threshold", "mode", "over_torque"} <= kinds
    assert n > 1000


def test_operating_point_moves_over_the_map(
    paper_result: ScenarioResult, readback: Readback
) -> None:
    for o, key in _outcomes(paper_result):
        s = o.result.series
        assert s is not None
        mp = f"{R.run_path(key)}/motor/map"
        op = readback.column(f"{mp}/operating_point", "Points2D:positions")
        xy = np.asarray(op.flatten().to_pylist(), dtype=np.float32)
        assert np.array_equal(xy[:, 0], s["motor_speed_rpm"].astype(np.float32))
        assert np.array_equal(xy[:, 1], s["motor_torque_nm"].astype(np.float32))
        assert np.array_equal(
            readback.times(f"{mp}/operating_point", R.TIME_TIMELINE),
            R.time_ns(s["time_s"]),
        )
        (image,) = readback.static[f"{mp}/efficiency"]
        fmt = image.column("DepthImage:format").to_pylist()[0][0]
        m = o.vehicle.motor.efficiency_map
        assert m is not None
        # both torque quadrants: 2 * len(torque) - 1 rows (zero torque once), a column per speed
        assert (fmt["height"], fmt["width"]) == (2 * len(m.torque_nm) - 1, len(m.speed_rpm))
        (env,) = readback.static[f"{mp}/envelope"]
        strips = env.column("LineStrips2D:strips").to_pylist()[0]
        upper = np.asarray(strips[0])
        assert np.allclose(upper[:, 1].max(), o.vehicle.motor.torque_max_nm)
        assert upper[-1, 0] == pytest.approx(o.vehicle.motor.speed_max_rpm)


def test_properties_hold_version_scenario_vehicle_and_runs(
    paper_result: ScenarioResult, paper_recording: Any
) -> None:
    reader = RrdReader(paper_recording.path)
    props: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream().filter(content="/__properties/**"):
        rb = chunk.to_record_batch()
        row = {
            n: rb.column(n).to_pylist()[0] for n in rb.schema.names if not n.startswith("rerun.")
        }
        props.setdefault(chunk.entity_path, {}).update(row)
    assert props["/__properties/evsim"]["version"] == [__version__]
    scenario = props["/__properties/scenario"]
    assert scenario["name"] == [paper_result.scenario.name]
    assert scenario["sha256"] == [paper_result.scenario.sha256]
    vehicle = props["/__properties/vehicle"]
    assert vehicle["vehicle.mass_kg"] == [1000.0]
    assert vehicle["drivetrain.gear_ratio"] == [8.59]
    assert props["/__properties"]["RecordingInfo:name"] == [paper_result.scenario.title]
    for o, key in _outcomes(paper_result):
        run = props["/__properties/" + rr.escape_entity_path_part(f"run {key}")]
        assert run["id"] == [o.id]
        assert run["steps"] == [o.result.n_steps]
        if o.variant_of:
            assert run["variant_of"] == [o.variant_of]


@pytest.mark.slow
def test_the_file_verifies(paper_recording: Any, rerun_exe: str) -> None:
    out = subprocess.run(
        [rerun_exe, "rrd", "verify", str(paper_recording.path)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    assert out.returncode == 0, out.stderr


def test_blueprint_is_stored_and_mirrors_the_paper(
    paper_result: ScenarioResult, paper_recording: Any
) -> None:
    reader = RrdReader(paper_recording.path)
    (bp_store,) = reader.blueprints()
    (rec_store,) = reader.recordings()
    assert bp_store.application_id == rec_store.application_id == "evsim_paper_e2o"
    bp = R.blueprint(paper_result)
    tabs = bp.root_container.contents
    names = [t.name for t in tabs]
    assert names[: len(paper_result.runs)] == [o.id for o in paper_result.runs]
    assert names[-2:] == ["compare runs", "Table III"]
    views = {v.name: v for v in _views(bp.root_container)}
    for title in (
        "Speed [km/h]",
        "Shaft force [kN]",
        "Shaft & motor power [kW]",
        "Battery power [kW]",
    ):
        assert title in views
    # the paper's Table III comparison: NEDC's SOC at gear ratio 8.59 and 10.5 in one plot
    gear = views["SOC [%], nedc: gear ratio i 8.59 → 10.5"]
    assert _contents(gear) == [
        "/runs/nedc/battery/soc",
        r"/runs/nedc\@drivetrain.gear_ratio\=10.5/battery/soc",
    ]


def _views(c: Any) -> Iterator[Any]:
    for x in c.contents:
        if isinstance(x, rrb.View):
            yield x
        else:
            yield from _views(x)


def _contents(view: Any) -> list[str]:
    q = view.contents
    return [str(x) for x in (q if isinstance(q, list) else [q])]


def test_a_run_without_series_keeps_its_events(
    paper_result: ScenarioResult, tmp_path: Path
) -> None:
    sr = copy.copy(paper_result)
    o = copy.copy(paper_result.runs[0])
    o.result = dataclasses.replace(o.result, series=None)
    sr.runs, sr.variation_runs, sr.variations = [o], [], []
    path = tmp_path / "r.rrd"
    R.write_recording(sr, path)
    reader = RrdReader(path)
    entities = {c.entity_path for c in reader.stream() if not c.is_static}
    assert entities == {f"/runs/{o.id}/events"}


def test_runs_beyond_the_tab_limit_are_named_in_a_last_tab(
    paper_result: ScenarioResult, tmp_path: Path, many_runs: Any
) -> None:
    """50 runs: the first 48 get a tab, the other two are named in a text tab (and are in
    the compare plots and the entity tree), so the layout stays bounded however many runs."""
    base = copy.copy(paper_result.runs[0])
    base.result = dataclasses.replace(base.result, series=None)  # events only: a small file
    sr = many_runs(paper_result, base, 50)
    runs = sr.runs
    assert R.MAX_RUN_TABS == 48
    names = [t.name for t in R.blueprint(sr).root_container.contents]
    assert names[:48] == [f"r{i}" for i in range(48)]
    assert names[48:] == ["compare runs", "2 runs without a tab"]
    assert R.untabbed(sr) == [("r48", "run 48"), ("r49", "run 49")]
    path = tmp_path / "r.rrd"
    R.write_recording(sr, path)
    reader = RrdReader(path)
    (doc,) = [c for c in reader.stream() if c.entity_path == R.UNTABBED_ENTITY]
    text = doc.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
    assert "| run 48 | `/runs/r48` |" in text
    assert "| run 49 | `/runs/r49` |" in text
    assert "first 48 runs" in text
    # under the limit: a tab per run, then the compare tab, and no text tab
    sr.runs = runs[:3]
    assert [t.name for t in R.blueprint(sr).root_container.contents] == [
        "r0",
        "r1",
        "r2",
        "compare runs",
    ]
    assert R.untabbed(sr) == []


# --------------------------------------------------------------------------- speed


# --------------------------------------------------------------------------- logged trips


def _logged(log: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """What each measured entity must hold: the log's own samples (t, value), empty cells out."""
    c = log.columns
    want = {
        "vehicle/speed_mps": log.speed_mps,
        "battery/power_w": c["battery_power_mean_w"],
        "battery/current_a": c["battery_current_a"],
        "battery/voltage_v": c["battery_voltage_v"],
        "battery/soc": c["soc_pct"] / 100.0,
        "hvac/power_w": c["heating_power_w"] + c["aircon_power_w"],
    }
    # sent in the display unit of the simulated counterpart (km/h, kW, %)
    return {
        e: (
            log.time_s[np.isfinite(v)],
            R.display_values(R.MEASURED_COUNTERPART[e], v[np.isfinite(v)]),
        )
        for e, v in want.items()
    }


def test_a_trip_runs_measured_signals_are_the_logs_samples(
    trip_result: ScenarioResult, tmp_path: Path
) -> None:
    path = tmp_path / "trips.rrd"
    R.write_recording(trip_result, path)
    reader = RrdReader(path)
    (store,) = reader.recordings()
    temporal: dict[str, list[pa.RecordBatch]] = {}
    for chunk in reader.stream(store=store):
        if not chunk.is_static:
            temporal.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    rb = Readback(temporal, {})
    checked = 0
    for o, key in _outcomes(trip_result):
        log = o.cycle.measured
        assert log is not None
        base = f"{R.run_path(key)}/measured"
        want = _logged(log)
        assert {e for e in temporal if e.startswith(base + "/")} == {f"{base}/{e}" for e in want}
        for entity, (t, v) in want.items():
            got_t = rb.times(f"{base}/{entity}", R.TIME_TIMELINE)
            got_v = rb.column(f"{base}/{entity}", "Scalars:scalars").flatten().to_numpy()
            # the log's times to the ns and its values bit for bit
            assert np.array_equal(got_t, np.rint(t * 1e9).astype(np.int64)), entity
            assert np.array_equal(_bits(got_v), _bits(v)), entity
            checked += 1
        # TripB19 has one empty soc_pct cell: left out, not bridged
        n_soc = len(rb.times(f"{base}/battery/soc", R.TIME_TIMELINE))
        assert n_soc == len(log.time_s) - log.missing["soc_pct"]
        # the distance timeline ends at the log's own distance (results.json), to 1 mm
        d_mm = rb.times(f"{base}/vehicle/speed_mps", R.DISTANCE_TIMELINE)
        assert d_mm[0] == 0
        assert abs(d_mm[-1] - o.summary()["measured"]["distance_km"] * 1e6) <= 1.0
    assert checked == 3 * 6
    assert trip_result.runs[2].cycle.measured.missing["soc_pct"] == 1  # type: ignore[union-attr]


def test_measured_and_simulated_share_the_plots(trip_result: ScenarioResult) -> None:
    bp = R.blueprint(trip_result)
    o, key = trip_result.runs[0], R.run_keys(trip_result.runs)[0]
    base = R.run_path(key)
    run_tab = bp.root_container.contents[0]
    tabs = {t.name: t for t in run_tab.contents}
    assert list(tabs) == [o.spec.name or key, "measured vs simulated", "all signals"]
    panels = {v.name: _contents(v) for v in _views(tabs["measured vs simulated"])}
    assert panels == {
        "Speed [km/h]": [f"{base}/vehicle/speed_mps", f"{base}/measured/vehicle/speed_mps"],
        "Battery power [kW]": [f"{base}/battery", f"{base}/measured/battery/power_w"],
        "Battery current [A]": [f"{base}/battery", f"{base}/measured/battery/current_a"],
        "Battery voltage [V]": [f"{base}/battery", f"{base}/measured/battery/voltage_v"],
        "SOC [%]": [f"{base}/battery/soc", f"{base}/measured/battery/soc"],
        "HVAC power [kW]": [f"{base}/other", f"{base}/measured/hvac/power_w"],
    }
    # the overview's paper panels carry the measured signal too
    overview = {v.name: _contents(v) for v in _views(tabs[o.spec.name or key])}
    assert overview["Battery power [kW]"] == panels["Battery power [kW]"]
    assert overview["SOC [%]"] == panels["SOC [%]"]
    # the simulated side is named "simulated" and coloured apart from "measured"
    picks = R._picks_beside_measured(o, key, ("speed_target_mps", "speed_mps"))
    assert [(p.column, p.name, p.color) for p in picks] == [
        ("speed_target_mps", None, None),
        ("speed_mps", "simulated", R.SIMULATED_COLOR),
    ]
    assert R.SIMULATED_COLOR != R.MEASURED_COLOR


def test_the_paper_recording_has_no_measured_signals(readback: Readback) -> None:
    assert not [e for e in readback.temporal if "/measured/" in e]
