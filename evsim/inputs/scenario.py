"""Scenario files (TOML): what to simulate, validated at the boundary.

The format is described once, in :data:`SCENARIO_SPEC`; that description
validates files (unknown keys get a "did you mean"), fills defaults and is
printed as a JSON Schema by ``evsim schema``. ``scenarios/README.md`` is the
human reference.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from evsim.errors import ScenarioError, did_you_mean
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.spec import (
    MAX_NAME_CHARS,
    REQUIRED,
    AnyOf,
    Bool,
    List,
    Num,
    Str,
    Table,
    flatten,
)
from evsim.inputs.study_spec import STUDY_SPEC, check_studies, labels_expected, same_label
from evsim.inputs.vehicle import VEHICLE_SPEC, parameter_paths, read_toml
from evsim.sim.engine import RunSettings, ScheduledEvent, StepParams, threshold_label

#: The vehicle parameter a run's ``initial_soc`` sets (and a logged trip's first SOC sample).
INITIAL_SOC = "battery.initial_soc"

EVENT_SET_KEYS = {
    "slope_pct": "road.slope_pct",
    "payload_kg": "loads.payload_kg",
    "auxiliary_w": "loads.auxiliary_w",
}

_soc = Num(doc="SOC threshold (fraction)", minimum=0.0, maximum=1.0)
STOP_SPEC = Table(
    doc="When a run stops: the first condition met. Ranges are reported at every SOC threshold.",
    fields={
        "soc": List(
            item=_soc,
            doc="SOC thresholds, descending (0.2 = 80 % consumed)",
            default=None,
            min_items=1,
            # a range at every per cent of SOC; each is a column of the range tables
            max_items=101,
        ),
        "distance_km": Num(
            unit="km",
            doc="Stop after this distance",
            default=None,
            minimum=0.0,
            exclusive_minimum=True,
        ),
        "time_s": Num(
            unit="s", doc="Stop after this time", default=None, minimum=0.0, exclusive_minimum=True
        ),
        "laps": Num(
            doc="Stop after this many repetitions of the input",
            default=None,
            minimum=1.0,
            integer=True,
        ),
    },
)
ROAD_SPEC = Table(
    doc="Road",
    fields={
        "slope_pct": Num(
            unit="%",
            doc="Road slope (added to a cycle's grade column)",
            default=None,
            minimum=-100.0,
            maximum=100.0,
        )
    },
)
#: What a run's ``loads.hvac`` may say (see LOADS_SPEC).
HVAC_MODES = ("auto", "measured", "model", "none")
#: What a run's ``loads.trip_notes`` may say (see LOADS_SPEC).
TRIP_NOTES_MODES = ("use", "ignore")
LOADS_SPEC = Table(
    doc="Loads",
    fields={
        "payload_kg": Num(
            unit="kg",
            doc="Payload added to the vehicle mass",
            default=None,
            minimum=0.0,
            maximum=1e5,
        ),
        "auxiliary_w": Num(
            unit="W",
            doc="Auxiliary power (default: the vehicle's)",
            default=None,
            minimum=0.0,
            maximum=1e6,
        ),
        "hvac": Str(
            doc="HVAC load on top of the auxiliary power: 'measured' (a logged trip's "
            "heating_power_w + aircon_power_w), 'model' (the vehicle's auxiliary.hvac_model of "
            "the ambient temperature), 'none', or 'auto' (measured where the log has the "
            "columns, else the model where the vehicle has one, else none)",
            default=None,
            choices=HVAC_MODES,
        ),
        "trip_notes": Str(
            doc="A logged trip's notes from the trips.csv index its dataset keeps beside it "
            "(the trip's folder or the one above, the TUM dataset's layout): 'use' takes its "
            "weather (rain, drizzle, showers, sleet, snow: environment.road_wet) and its "
            "extra load ('+ 160 kg': payload_kg) where the scenario does not set them; "
            "'ignore' reads nothing (default 'use'; evsim.inputs.trip_notes)",
            default=None,
            choices=TRIP_NOTES_MODES,
        ),
    },
)
REFERENCE_SPEC = Table(
    doc="Values to compare against (the paper's or your measurements)",
    fields={
        "range_km": Table(
            doc='Range at each consumption label ("80" = SOC 0.2)',
            values=Num(unit="km", minimum=0.0, exclusive_minimum=True),
            key_pattern=r"\d+(\.\d+)?",
        ),
        "energy_wh_per_km": Num(
            unit="Wh/km",
            doc="Battery energy per km at the terminals",
            default=None,
            minimum=0.0,
            exclusive_minimum=True,
        ),
        "source": Str(doc="Where the values come from", default=""),
    },
)
EVENT_SPEC = Table(
    doc="A scheduled change: exactly one of at_time_s, at_distance_km, at_lap",
    fields={
        "at_time_s": Num(unit="s", default=None, minimum=0.0),
        "at_distance_km": Num(unit="km", default=None, minimum=0.0),
        "at_lap": Num(
            doc="At the start of this lap (1 = first)", default=None, minimum=1.0, integer=True
        ),
        "set": Table(
            doc="What changes",
            fields={
                "slope_pct": Num(unit="%", default=None, minimum=-100.0, maximum=100.0),
                "payload_kg": Num(unit="kg", default=None, minimum=0.0, maximum=1e5),
                "auxiliary_w": Num(unit="W", default=None, minimum=0.0, maximum=1e6),
            },
        ),
        "label": Str(default=""),
    },
)
CONSTANT_SPEC = Table(
    doc="A constant-speed input (the paper's constant 50 and 81 km/h)",
    fields={
        "speed_kmh": Num(
            unit="km/h", doc="Speed", minimum=0.0, exclusive_minimum=True, maximum=500.0
        ),
        "duration_s": Num(
            unit="s",
            doc="Length of one repetition (default 3600 s)",
            default=None,
            minimum=0.0,
            exclusive_minimum=True,
        ),
        "distance_km": Num(
            unit="km",
            doc="Length of one repetition as a distance",
            default=None,
            minimum=0.0,
            exclusive_minimum=True,
        ),
    },
)
OVERRIDES = Table(
    doc='Vehicle parameters by path, e.g. "drivetrain.gear_ratio" = 10.5',
    values=AnyOf(
        # a list: a table's axis or values ("battery.ocv_table.soc" = [0.0, 1.0]), which
        # schema --parameters lists as overridable; checked against the vehicle's own key
        options=(Num(allow_inf=True), Str(), Bool(), List(item=Num(allow_inf=True))),
        expected="a number, string, boolean or list of numbers",
    ),
)
RUN_SPEC = Table(
    doc="One run: a cycle or a constant speed, repeated until the stop",
    fields={
        "id": Str(
            doc="Identifier (letters, digits, _, - and ., not starting with .)",
            max_chars=MAX_NAME_CHARS,
        ),
        "name": Str(doc="Display name", default=None),
        "cycle": Str(
            doc="A bundled cycle name (evsim cycles), a bundled logged trip "
            "(tum_i3/TripA03) or a CSV path (a logged trip if it has measured columns)",
            default=None,
            path=True,
        ),
        "constant": Table(doc=CONSTANT_SPEC.doc, fields=CONSTANT_SPEC.fields, default=None),
        "repeat": Bool(doc="Repeat the input until the stop", default=True),
        "initial_soc": Num(
            doc="SOC at the start of this run (fraction); default: a logged trip's first "
            "soc_pct sample, else the vehicle's battery.initial_soc",
            default=None,
            minimum=0.0,
            maximum=1.0,
            exclusive_minimum=True,
        ),
        "stop": Table(doc=STOP_SPEC.doc, fields=STOP_SPEC.fields, default=None),
        "trace_miss": Str(
            doc="ignore (the paper's backward model) or follow",
            choices=("ignore", "follow"),
            default=None,
        ),
        "dt_s": Num(
            unit="s",
            doc="Resample the input to this step",
            default=None,
            minimum=1e-3,
            maximum=60.0,
        ),
        "road": Table(doc=ROAD_SPEC.doc, fields=ROAD_SPEC.fields, default=None),
        "loads": Table(doc=LOADS_SPEC.doc, fields=LOADS_SPEC.fields, default=None),
        "overrides": Table(doc=OVERRIDES.doc, values=OVERRIDES.values, default=None),
        # each event applied splits a step and is a segment of the walk: 50,000 in one
        # NEDC lap took 13 s and 0.8 GB; a route's stops are hundreds
        "events": List(item=EVENT_SPEC, default=None, max_items=10_000),
        "reference": Table(doc=REFERENCE_SPEC.doc, fields=REFERENCE_SPEC.fields, default=None),
        "record": Bool(doc="Keep the full time series (recording, Parquet, figures)", default=True),
        "note": Str(doc="Free text shown in the report", default=""),
    },
)
VARIATION_SPEC = Table(
    doc="One parameter changed from -> to on the listed runs (the paper's Table III)",
    fields={
        "parameter": Str(doc="Parameter path, e.g. drivetrain.gear_ratio or road.slope_pct"),
        "from": Num(doc="Value before (default: the scenario's)", default=None, allow_inf=False),
        "to": Num(doc="Value after"),
        "runs": List(item=Str(), doc="Run ids", min_items=1),
        "label": Str(default=""),
        "reference_before_km": Table(
            doc="Range at 80 % before, by run id", values=Num(unit="km", minimum=0.0), default=None
        ),
        "reference_after_km": Table(
            doc="Range at 80 % after, by run id", values=Num(unit="km", minimum=0.0), default=None
        ),
        "source": Str(default=""),
    },
)
ARTEFACTS = ("results", "parquet", "rrd", "html", "pdf")


def scenario_spec() -> Table:
    return Table(
        doc="An evsim scenario",
        fields={
            "scenario": Table(
                doc="About this scenario",
                fields={
                    "name": Str(
                        doc="Name (letters, digits, _, - and .; default: the file name); names "
                        "the output folder",
                        default=None,
                        max_chars=MAX_NAME_CHARS,
                    ),
                    "title": Str(default=None),
                    "description": Str(default=""),
                    "reference": Str(doc="Citation of the reference values", default=""),
                },
            ),
            "vehicle": Table(
                doc="The vehicle: a bundled name or a path, plus overrides",
                fields={
                    "preset": Str(
                        doc="Bundled vehicle (e2o) or a path to a vehicle TOML",
                        default="e2o",
                        path=True,
                    ),
                    "overrides": Table(doc=OVERRIDES.doc, values=OVERRIDES.values, default=None),
                },
            ),
            "road": ROAD_SPEC,
            "loads": LOADS_SPEC,
            "simulation": Table(
                doc="Engine settings shared by all runs",
                fields={
                    "trace_miss": Str(
                        doc="ignore (the paper's backward model) or follow",
                        choices=("ignore", "follow"),
                        default="ignore",
                    ),
                    "dt_s": Num(
                        unit="s",
                        doc="Resample inputs to this step",
                        default=None,
                        minimum=1e-3,
                        maximum=60.0,
                    ),
                    "tolerance_kmh": Num(
                        unit="km/h",
                        doc="Speed band for time out of tolerance",
                        default=2.0,
                        minimum=0.0,
                        exclusive_minimum=True,
                    ),
                    "memory_budget_gb": Num(
                        unit="GB",
                        doc="Memory the scenario may use (evsim.runs.cost); "
                        "EVSIM_MEMORY_BUDGET_GB wins; default: half the machine's",
                        default=None,
                        minimum=0.0,
                        exclusive_minimum=True,
                    ),
                },
            ),
            "stop": Table(doc=STOP_SPEC.doc, fields=STOP_SPEC.fields),
            "analytic_check": Table(
                doc="The paper's Section II check at a constant speed",
                default=None,
                fields={
                    "speed_kmh": Num(
                        unit="km/h",
                        default=50.0,
                        minimum=0.0,
                        exclusive_minimum=True,
                        maximum=300.0,
                    )
                },
            ),
            "performance": Table(
                doc="Vehicle performance: 0-60 km/h, top speed, gradeability",
                default=None,
                fields={
                    # each slope is a search for the top speed there (some 11 ms) and a row
                    "slopes_pct": List(
                        item=Num(unit="%", minimum=-30.0, maximum=60.0),
                        default=[0.0, 5.0, 10.0],
                        max_items=100,
                    ),
                    "accel_to_kmh": Num(unit="km/h", default=60.0, minimum=1.0, maximum=300.0),
                },
            ),
            "runs": List(item=RUN_SPEC, doc="The runs", default=[]),
            "variations": List(item=VARIATION_SPEC, default=[]),
            "studies": List(item=STUDY_SPEC, default=[]),
            "claims": Bool(
                doc="Check the paper's qualitative claims (paper scenarios)", default=False
            ),
            "outputs": Table(
                doc="Where and what to write",
                fields={
                    "dir": Str(
                        doc="Output folder (default reports/<name>)", default=None, path=True
                    ),
                    "artefacts": List(
                        item=Str(choices=ARTEFACTS), min_items=1, default=list(ARTEFACTS)
                    ),
                },
            ),
        },
    )


@dataclass(frozen=True)
class InputSpec:
    kind: str  # "cycle" or "constant"
    cycle: str | None = None
    speed_kmh: float | None = None
    duration_s: float | None = None
    distance_km: float | None = None

    def describe(self) -> str:
        if self.kind == "cycle":
            return f"cycle {self.cycle}"
        what = f"{self.distance_km:g} km" if self.distance_km else f"{self.duration_s or 3600:g} s"
        return f"constant {self.speed_kmh:g} km/h ({what} per repetition)"


@dataclass(frozen=True)
class RunSpec:
    id: str
    name: str
    input: InputSpec
    repeat: bool
    soc_thresholds: tuple[float, ...]
    max_distance_km: float | None
    max_time_s: float | None
    max_laps: int | None
    trace_miss: str
    dt_s: float | None
    slope_pct: float
    payload_kg: float
    auxiliary_w: float | None
    overrides: dict[str, Any]
    events: tuple[ScheduledEvent, ...]
    reference: dict[str, Any] | None
    record: bool
    note: str = ""
    #: HVAC load mode (HVAC_MODES): resolved against the input and vehicle by the runner
    hvac: str = "auto"
    #: whether the scenario sets the payload (the run's or the scenario's [loads]):
    #: a logged trip's notes then leave it alone (evsim.runs.runner.apply_trip_notes)
    payload_set: bool = False
    #: a logged trip's notes: TRIP_NOTES_MODES
    trip_notes: str = "use"

    @property
    def range_labels(self) -> list[str]:
        """The labels the run reports ranges at: its SOC thresholds as % consumed ("80")."""
        return [threshold_label(x) for x in self.soc_thresholds]

    def settings(self, auxiliary_w: float, tolerance_mps: float) -> RunSettings:
        return RunSettings(
            trace_miss=self.trace_miss,  # type: ignore[arg-type]
            params=StepParams(self.slope_pct, self.payload_kg, auxiliary_w),
            soc_thresholds=self.soc_thresholds,
            max_distance_m=self.max_distance_km * 1000.0 if self.max_distance_km else math.inf,
            max_time_s=self.max_time_s or math.inf,
            max_laps=float(self.max_laps) if self.max_laps else math.inf,
            repeat=self.repeat,
            events=self.events,
            tolerance_mps=tolerance_mps,
            keep_series=self.record,
        )


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    description: str
    reference: str
    file: str
    sha256: str
    base_dir: Path
    vehicle_preset: str
    vehicle_overrides: dict[str, Any]
    runs: tuple[RunSpec, ...]
    analytic_check_kmh: float | None
    performance: dict[str, Any] | None
    variations: tuple[dict[str, Any], ...]
    studies: tuple[dict[str, Any], ...]
    claims: bool
    out_dir: str | None
    artefacts: tuple[str, ...]
    tolerance_mps: float
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    def run(self, run_id: str) -> RunSpec:
        for r in self.runs:
            if r.id == run_id:
                return r
        raise KeyError(run_id)


def _stop(d: dict[str, Any] | None, default: dict[str, Any], file: str, key: str) -> dict[str, Any]:
    out = dict(default)
    if d:
        out.update({k: v for k, v in d.items() if v is not None})
    soc = out.get("soc")
    if soc is not None and any(a <= b for a, b in itertools.pairwise(soc)):
        raise ScenarioError(
            "SOC thresholds not in strictly descending order",
            file=file,
            key=f"{key}.soc",
            value=soc,
            expected="e.g. [0.2, 0.0] (80 % then 100 % consumed)",
        )
    return out


def _check_reference_labels(
    reference: dict[str, Any] | None, labels: list[str], file: str, key: str
) -> None:
    """Refuse a reference range at a label the run reports no range at (a typo would
    otherwise print an empty column and compare nothing)."""
    for lab in (reference or {}).get("range_km") or {}:
        if not any(same_label(lab, own) for own in labels):
            raise ScenarioError(
                "the run reports no range at this label",
                file=file,
                key=f"{key}.range_km.{lab}",
                value=lab,
                expected=labels_expected(
                    labels, "a SOC stop (stop.soc) for the run, or no range_km"
                ),
            )


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and resolve a scenario file. Raises ScenarioError (one line)."""
    p = Path(path)
    raw = read_toml(p, "scenario file")
    f = str(p)
    data = scenario_spec().check(raw, "", f)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    meta = data["scenario"]
    name = meta["name"] or p.stem
    if not _ident(name):
        raise ScenarioError(
            "name may hold only letters, digits, '_', '-' and '.'",
            file=f,
            key="scenario.name",
            value=name,
            expected="e.g. paper_e2o",
        )
    sim = data["simulation"]
    base_stop = _stop(
        data["stop"], {"soc": None, "distance_km": None, "time_s": None, "laps": None}, f, "stop"
    )
    vehicle_over = flatten(data["vehicle"]["overrides"] or {})
    _check_overrides(vehicle_over, f, "vehicle.overrides")
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for i, r in enumerate(data["runs"]):
        key = f"runs[{i}]"
        rid = r["id"]
        if not _ident(rid) or rid.startswith("."):
            # a leading dot names a hidden file (timeseries/..parquet for the id ".")
            raise ScenarioError(
                "run id may hold only letters, digits, '_', '-' and '.', and not start with '.'",
                file=f,
                key=f"{key}.id",
                value=rid,
                expected="e.g. nedc",
            )
        if rid in seen:
            raise ScenarioError(
                "duplicate run id", file=f, key=f"{key}.id", value=rid, expected="unique ids"
            )
        seen.add(rid)
        if (r["cycle"] is None) == (r["constant"] is None):
            raise ScenarioError(
                "a run needs exactly one input",
                file=f,
                key=key,
                expected='either cycle = "..." or constant = { speed_kmh = ... }',
            )
        if r["cycle"] is not None:
            inp = InputSpec("cycle", cycle=r["cycle"])
        else:
            c = r["constant"]
            if c["duration_s"] is not None and c["distance_km"] is not None:
                raise ScenarioError(
                    "give a duration or a distance, not both",
                    file=f,
                    key=f"{key}.constant",
                    expected="duration_s or distance_km",
                )
            inp = InputSpec(
                "constant",
                speed_kmh=c["speed_kmh"],
                duration_s=c["duration_s"],
                distance_km=c["distance_km"],
            )
        stop = _stop(r["stop"], base_stop, f, f"{key}.stop")
        if stop["soc"] is None and not r["repeat"]:
            stop["soc"] = []
        if stop["soc"] is None:
            stop["soc"] = (
                [0.2, 0.0] if not any(stop[k] for k in ("distance_km", "time_s", "laps")) else []
            )
        road = r["road"] or {}
        loads = r["loads"] or {}
        slope = road.get("slope_pct")
        if slope is None:
            slope = data["road"]["slope_pct"] or 0.0
        payload = loads.get("payload_kg")
        if payload is None:
            payload = data["loads"]["payload_kg"]
        payload_set = payload is not None
        payload = payload or 0.0
        aux = loads.get("auxiliary_w")
        if aux is None:
            aux = data["loads"]["auxiliary_w"]
        hvac = loads.get("hvac") or data["loads"]["hvac"] or "auto"
        notes = loads.get("trip_notes") or data["loads"]["trip_notes"] or "use"
        over = flatten(r["overrides"] or {})
        _check_overrides(over, f, f"{key}.overrides")
        if r["initial_soc"] is not None:
            if INITIAL_SOC in over:
                raise ScenarioError(
                    f"initial_soc and overrides.{INITIAL_SOC} both set",
                    file=f,
                    key=f"{key}.initial_soc",
                    value=r["initial_soc"],
                    expected=f"one of them (initial_soc is the same as overrides.{INITIAL_SOC})",
                )
            # the run's own vehicle parameter: variations and the vehicle cache see it as one
            over[INITIAL_SOC] = r["initial_soc"]
        events = []
        for j, e in enumerate(r["events"] or []):
            ek = f"{key}.events[{j}]"
            ats = [
                (k2, e[k2]) for k2 in ("at_time_s", "at_distance_km", "at_lap") if e[k2] is not None
            ]
            if len(ats) != 1:
                raise ScenarioError(
                    "an event needs exactly one of at_time_s, at_distance_km, at_lap",
                    file=f,
                    key=ek,
                    expected="one trigger",
                )
            changes = {k2: v for k2, v in e["set"].items() if v is not None}
            if not changes:
                raise ScenarioError(
                    "an event must set something",
                    file=f,
                    key=f"{ek}.set",
                    expected="slope_pct, payload_kg or auxiliary_w",
                )
            k2, val = ats[0]
            at = {"at_time_s": "time", "at_distance_km": "distance", "at_lap": "lap"}[k2]
            value = val * 1000.0 if at == "distance" else float(val)
            events.append(ScheduledEvent(at, value, changes, e["label"]))  # type: ignore[arg-type]
        runs.append(
            RunSpec(
                id=rid,
                name=r["name"] or rid,
                input=inp,
                repeat=r["repeat"],
                soc_thresholds=tuple(stop["soc"]),
                max_distance_km=stop["distance_km"],
                max_time_s=stop["time_s"],
                max_laps=stop["laps"],
                trace_miss=r["trace_miss"] or sim["trace_miss"],
                dt_s=r["dt_s"] or sim["dt_s"],
                slope_pct=slope,
                payload_kg=payload,
                payload_set=payload_set,
                auxiliary_w=aux,
                hvac=hvac,
                trip_notes=notes,
                overrides=over,
                events=tuple(events),
                reference=r["reference"],
                record=r["record"],
                note=r["note"],
            )
        )
        if (
            not runs[-1].repeat
            and not runs[-1].soc_thresholds
            and not any(stop[k] for k in ("distance_km", "time_s", "laps"))
        ):
            pass  # one pass over the input
        if (
            runs[-1].repeat
            and not runs[-1].soc_thresholds
            and not any(stop[k] for k in ("distance_km", "time_s", "laps"))
        ):
            raise ScenarioError(
                "a repeating run needs a stop",
                file=f,
                key=f"{key}.stop",
                expected="soc, distance_km, time_s or laps",
            )
    if not runs:
        raise ScenarioError(
            "a scenario needs at least one run",
            file=f,
            key="runs",
            expected='a [[runs]] table, e.g. id = "nedc" and cycle = "nedc"',
        )
    labels = {r.id: r.range_labels for r in runs}
    for i, r in enumerate(runs):
        _check_reference_labels(r.reference, labels[r.id], f, f"runs[{i}] ({r.id}).reference")
    ids = [r.id for r in runs]
    for i, v in enumerate(data["variations"]):
        key = f"variations[{i}]"
        node = _check_parameter(v["parameter"], f, f"{key}.parameter")
        node.check(v["to"], f"{key}.to", f)
        if v["from"] is not None:
            node.check(v["from"], f"{key}.from", f)
        for j, rid in enumerate(v["runs"]):
            if rid not in ids:
                raise ScenarioError(
                    f"unknown run id{did_you_mean(rid, ids)}",
                    file=f,
                    key=f"{key}.runs[{j}]",
                    value=rid,
                    expected=f"one of {', '.join(ids)}",
                )
    check_studies(data["studies"], ids, f, labels)
    return Scenario(
        name=name,
        title=meta["title"] or name,
        description=meta["description"],
        reference=meta["reference"],
        file=str(p.resolve()),
        sha256=digest,
        base_dir=p.resolve().parent,
        vehicle_preset=data["vehicle"]["preset"],
        vehicle_overrides=vehicle_over,
        runs=tuple(runs),
        analytic_check_kmh=data["analytic_check"]["speed_kmh"]
        if data["analytic_check"] is not None
        else None,
        performance=data["performance"],
        variations=tuple(data["variations"]),
        studies=tuple(data["studies"]),
        claims=data["claims"],
        out_dir=data["outputs"]["dir"],
        artefacts=tuple(data["outputs"]["artefacts"]),
        tolerance_mps=sim["tolerance_kmh"] / 3.6,
        raw=data,
    )


def _ident(s: str) -> bool:
    return bool(s) and all(c.isalnum() or c in "_-." for c in s)


def _check_parameter(path: str, file: str, key: str) -> Num:
    paths = all_parameter_paths()
    if path not in paths:
        raise ScenarioError(
            f"unknown parameter{did_you_mean(path, paths)}",
            file=file,
            key=key,
            value=path,
            expected="a parameter path such as vehicle.mass_kg, drivetrain.gear_ratio or road.slope_pct",
        )
    return paths[path]


def _check_overrides(over: dict[str, Any], file: str, key: str) -> None:
    for path, value in over.items():
        node: Any = VEHICLE_SPEC
        for part in path.split("."):
            fields = node.fields if isinstance(node, Table) else {}
            if part not in fields or part == "sources":
                valid = list(parameter_paths())
                raise ScenarioError(
                    f"unknown vehicle parameter{did_you_mean(path, valid)}",
                    file=file,
                    key=f"{key}.{path}",
                    expected="a vehicle parameter path such as drivetrain.gear_ratio",
                )
            node = fields[part]
        node.check(value, f"{key}.{path}", file)


def with_parameter(run: RunSpec, path: str, value: float) -> RunSpec:
    """A copy of the run with one parameter (vehicle or scenario path) set."""
    if path == "road.slope_pct":
        return replace(run, slope_pct=float(value))
    if path == "loads.payload_kg":
        return replace(run, payload_kg=float(value), payload_set=True)
    if path == "loads.auxiliary_w":
        return replace(run, auxiliary_w=float(value))
    return replace(run, overrides={**run.overrides, path: value})


__all__ = [
    "INITIAL_SOC",
    "REQUIRED",
    "RunSpec",
    "Scenario",
    "load_scenario",
    "scenario_spec",
    "with_parameter",
]
