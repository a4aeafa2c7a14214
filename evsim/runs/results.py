"""What a scenario's runs give: each run's outcome, the scenario's result, ``results.json``.

A run whose input is a logged trip (``Cycle.measured``) also gets its
measured references: ``measured`` (the log's pack energy, charge, SOC and
distance), ``simulated`` (the same quantities of the run) and
``deviation_pct`` (simulated against measured), and the log's gaps as
``data_gap`` events. Runs of other inputs have none of these keys.

Every run has ``warnings`` (:meth:`RunOutcome.warnings`: the limits and
inputs that make its numbers doubtful); the scenario's own (implausible vehicle
values, an analytic check beyond the top speed) are ``ScenarioResult.warnings``,
``results.json``'s top-level ``warnings`` when there are any;
:meth:`ScenarioResult.all_warnings` lists both for a report.

Plain data and its serialisation. The runner (:mod:`evsim.runs.runner`) and the
pipeline (:mod:`evsim.pipeline`) fill it; studies, claims and every output read it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evsim import __version__
from evsim.analysis.check import check_json
from evsim.inputs.cycles import Cycle
from evsim.inputs.scenario import RunSpec, Scenario
from evsim.inputs.trips import (
    MAX_GAP_S,
    MAX_ROAD_GRADE_PCT,
    Gap,
    MeasuredLog,
    elevation_summary,
    measured_totals,
)
from evsim.jsonutil import jsonable
from evsim.model.components import Vehicle
from evsim.sim.engine import ENERGY_KINDS, RunResult

#: Share of a run's steps on which the battery's power limit may bind before the run
#: carries a warning: a few limited steps at the very end of a discharge are the
#: pack running out, 1 % or more means the pack cannot drive the input.
BATTERY_WARNING_SHARE = 0.01
#: A run's input gaps each get a line up to this many; more are summarised in one line.
MAX_GAP_LINES = 5
#: A warning names at most this many items (events never applied, ...), then "N more".
MAX_LISTED = 5


@dataclass
class RunOutcome:
    spec: RunSpec
    vehicle: Vehicle
    cycle: Cycle
    result: RunResult
    variant_of: str | None = None
    label: str = ""
    #: Where the initial SOC of a logged trip came from: "log" (its first
    #: soc_pct sample), "scenario", or None (no logged SOC: the vehicle's).
    initial_soc_from: str | None = None
    #: the HVAC load the run used: measured, model or none
    hvac: str = "none"
    #: why part of a measured HVAC signal was replaced (None: used as logged)
    hvac_note: str | None = None
    #: a logged trip's notes from its dataset's index, what was applied and what not
    #: (evsim.runs.runner.apply_trip_notes); None: no index lists the trip
    trip_notes: dict[str, Any] | None = None
    #: the per-sample inputs the run was driven with (a logged trip's HVAC power and
    #: temperatures, evsim.sim.engine.Trace.channels; None: none), so that a study
    #: of the run drives its variants with the same
    channels: Any = field(default=None, repr=False)

    @property
    def id(self) -> str:
        return self.spec.id

    def summary(self) -> dict[str, Any]:
        r = self.result
        ref = self.spec.reference or {}
        ref_range = ref.get("range_km") or None
        rng = r.range_km
        dev = None
        if ref_range:
            dev = {k: (pct_change(rng.get(k), v)) for k, v in ref_range.items()}
        km = r.distance_m / 1000.0
        out = {
            "id": self.spec.id,
            "name": self.spec.name,
            "input": {
                "kind": self.spec.input.kind,
                "description": self.spec.input.describe(),
                "cycle": self.cycle.name,
                "source": self.cycle.source,
                "sha256": self.cycle.sha256,
                "lap_duration_s": self.cycle.duration_s,
                "lap_distance_km": self.cycle.distance_m / 1000.0,
                "max_speed_kmh": self.cycle.max_speed_mps * 3.6,
                "mean_speed_kmh": self.cycle.mean_speed_mps * 3.6,
            },
            "trace_miss_policy": self.spec.trace_miss,
            "range_km": rng,
            "reference_range_km": ref_range,
            "range_deviation_pct": dev,
            "reference_source": ref.get("source") or None,
            "reference_energy_wh_per_km": ref.get("energy_wh_per_km"),
            "energy_wh_per_km": r.energy_wh_per_km("terminal"),
            "energy_cell_wh_per_km": r.energy_wh_per_km("cell"),
            "distance_km": km,
            "duration_s": r.duration_s,
            "laps": r.laps,
            "steps": r.n_steps,
            "stop_reason": r.stop_reason,
            "final_soc": r.final_soc,
            "charge_drawn_c": r.charge_c,
            "energy_cell_wh": r.cell_energy_j / 3600.0,
            "energy_terminal_wh": r.terminal_energy_j / 3600.0,
            "traction_wh": r.traction_j / 3600.0,
            "recovered_wh": r.recovered_j / 3600.0,
            "energy_by_kind_wh": {k: r.totals_j[k] / 3600.0 for k in ENERGY_KINDS},
            "thresholds": [
                {
                    "soc": t.soc,
                    "label": t.label,
                    "time_s": t.time_s,
                    "distance_km": None if t.distance_m is None else t.distance_m / 1000.0,
                    "lap": t.lap,
                }
                for t in r.thresholds
            ],
            "slope_pct": self.spec.slope_pct,
            "payload_kg": self.spec.payload_kg,
            "overrides": self.spec.overrides,
            "trace": {
                "max_speed_deficit_kmh": r.trace["max_speed_deficit_mps"] * 3.6,
                "distance_deficit_km": r.trace["distance_deficit_m"] / 1000.0,
                "time_out_of_tolerance_s": r.trace["time_out_of_tolerance_s"],
                "max_target_speed_kmh": r.trace["max_target_speed_mps"] * 3.6,
                "top_speed_kmh": r.trace["top_speed_mps"] * 3.6,
                "reachable": r.trace["max_target_speed_mps"]
                <= r.trace["top_speed_mps"] * (1 + 1e-9),
            },
            "flags": r.flags,
            "warnings": self.warnings(),
            "note": self.spec.note,
            "events": [e.to_dict() for e in r.events],
        }
        if self.cycle.measured is not None:
            out.update(self._against_log(self.cycle.measured, out["events"]))
        return out

    def notes(self) -> list[str]:
        """What the run took from outside the scenario, one line each (a logged trip's notes)."""
        tn = self.trip_notes
        if not tn or not tn["applied"]:
            return []
        what = ", ".join(
            f"{k} = {'true' if v is True else f'{v:g}'}" for k, v in tn["applied"].items()
        )
        said = ", ".join(f"{k} {tn[k]!r}" for k in ("weather", "note") if tn[k])
        return [
            f"{what}: from the trip's notes in {tn['index']} line {tn['line']} ({said}); "
            "loads.trip_notes = 'ignore' leaves them out"
        ]

    def warnings(self) -> list[str]:
        """One line per limit that makes the run's numbers doubtful (results.json ``warnings``).

        * torque: any step that demands more torque than the motor's envelope
          (under ``trace_miss = 'ignore'`` it is priced anyway, as the paper does);
        * battery: at least :data:`BATTERY_WARNING_SHARE` of the steps demand more
          electrical power than the pack can deliver, ``P_max = U0^2 / (4 R)``
          [W] (the Rint pack at matched load: beyond it eq. 13 has no real current,
          :func:`evsim.physics.battery.max_discharge_power_w`). The energy drawn is
          then cut at that limit, so energy per km and range describe a vehicle
          that did not do the drive (a pack voltage typed as 5.36 V for 53.6 V
          gives a few Wh/km): a physically impossible result, said as loudly as
          the torque one;
        * map: at least :data:`BATTERY_WARNING_SHARE` of the steps run outside the
          motor map's speeds or torques (their efficiency is the map's edge value);
        * behind: a ``follow`` run fell behind its input beyond the tolerance
          (:meth:`_behind`);
        * full pack: recuperation curtailed by a pack at its upper SOC limit
          (:meth:`_full_pack`), with the energy the brakes took;
        * payload: a scheduled payload change while the car moves, whose kinetic
          energy the pack never paid for (``evsim.sim.engine._apply``);
        * speed: the input asks for more than the vehicle's top speed, the speed
          at which the motor reaches its ``speed_max_rpm``
          (``Vehicle.top_speed_from_motor_mps``), with the speed and the limit;
        * gaps: each stretch of the input without samples longer than its limit
          (:func:`gap_warnings`) that the run drove over;
        * grade: a logged trip's elevation steeper than the grade evsim drives
          (:func:`grade_warnings`): the run climbs less than the log;
        * resampling: ``dt_s`` coarser than the input's samples (:meth:`_resampling`);
        * events: scheduled events the run ended before (:meth:`_events_missed`),
          which never changed anything;
        * range: the input ended (``repeat = false``) before a stop the run asks
          for (a SOC threshold, ``stop.distance_km``, ``stop.time_s``), with the
          distance driven: that range is missing because the input was too short.
        """
        r = self.result
        steps = r.n_steps
        out: list[str] = []
        over = r.flags.get("over_torque_steps", 0)
        if over:
            out.append(
                f"{over} of {steps} steps demand more torque than the motor has "
                f"({self._slope_text()}); policy '{self.spec.trace_miss}'"
                + (
                    ": computed anyway (a backward model: the input's speeds are driven as given)"
                    if self.spec.trace_miss == "ignore"
                    else ""
                )
            )
        batt = r.flags.get("over_battery_steps", 0)
        if steps and batt >= BATTERY_WARNING_SHARE * steps:
            ba = self.vehicle.battery  # a table replaces its constant: name what sets the pack
            u0 = "ocv_table" if ba.ocv_table is not None else "open_circuit_voltage_v"
            ri = "resistance_table" if ba.resistance_table is not None else "resistance_ohm"
            out.append(
                f"{batt} of {steps} steps ({100.0 * batt / steps:.0f} %) demand more power than the "
                "battery can deliver (U0^2 / 4R): the energy drawn is cut at that limit, so the "
                "energy per km and the range are not those of this drive; check the battery's "
                f"{u0} and {ri}"
            )
        outside = r.flags.get("outside_map_steps", 0)
        if steps and outside >= BATTERY_WARNING_SHARE * steps:
            out.append(
                f"{outside} of {steps} steps ({100.0 * outside / steps:.0f} %) run outside the "
                "motor map's speeds or torques: their efficiency is the map's edge value, so the "
                "motor's losses there are a guess; check that the map covers the motor's "
                "speed_max_rpm and torque_max_nm"
            )
        out += self._behind()
        out += self._full_pack()
        out += [
            f"event at {e.time_s:g} s ({e.distance_m / 1000.0:.3f} km): {e.message}"
            for e in r.events
            if e.kind == "scheduled" and e.level == "WARN"
        ]
        out += speed_warning(r.trace["max_target_speed_mps"], self.vehicle, self.spec.trace_miss)
        out += gap_warnings(self.cycle, r.duration_s)
        out += grade_warnings(self.cycle)
        out += self._late_soc()
        out += self._short_soc()
        out += self._start_below()
        out += self._resampling()
        out += self._events_missed()
        missed = self._stops_missed()
        if missed:
            out.append(
                f"the input ended after {r.distance_m / 1000.0:.2f} km ({r.duration_s:g} s, "
                f"repeat = false) before {' and '.join(missed)} "
                f"{'was' if len(missed) == 1 else 'were'} reached: no result for "
                f"{'it' if len(missed) == 1 else 'them'} (repeat = true drives the input again "
                "until the stop)"
            )
        return out

    def _slope_text(self) -> str:
        """The road the run drove, for a warning: its slope, and where the grade came from."""
        text = f"slope {self.spec.slope_pct:g} %"
        if self.cycle.grade_pct is not None:
            text += " plus the input's grade"
        if any("slope_pct" in e.set for e in self.spec.events):
            text += ", changed by its events"
        return text

    def _behind(self) -> list[str]:
        """One line when a ``follow`` run fell behind its input beyond the tolerance.

        Under ``follow`` the car drives what its drive allows: its energy per km
        and range are those of a slower drive than the input's, and the line says
        by how much (the summary's ``trace`` numbers).
        """
        r = self.result
        t_out = r.trace["time_out_of_tolerance_s"]
        if self.spec.trace_miss != "follow" or not t_out > 0.0:
            return []
        return [
            f"the vehicle fell behind the input (trace_miss = 'follow'): up to "
            f"{r.trace['max_speed_deficit_mps'] * 3.6:.1f} km/h slower, {t_out:g} s beyond the "
            f"tolerance, {r.trace['distance_deficit_m'] / 1000.0:.2f} km short of the input's "
            "distance; its energy per km and range are those of the drive it managed"
        ]

    def _full_pack(self) -> list[str]:
        """One line when a full pack turned recuperation away (``full_pack`` steps).

        At the pack's upper SOC limit the motor's recuperation is curtailed and the
        friction brakes take it (:mod:`evsim.sim.kernel`): energy a pack with room
        would have stored. The energy is summed from the series where the run kept it.
        """
        r = self.result
        n = r.flags.get("full_pack_steps", 0)
        if not n:
            return []
        lost = ""
        s = r.series
        if s is not None and "recuperation_curtailed_w" in s and "full_pack" in s:
            w = s["recuperation_curtailed_w"] * s["dt_s"]
            lost = f": {float(w[s['full_pack']].sum()) / 3600.0:.4g} Wh went to the friction brakes"
        return [
            f"recuperation curtailed on {n} of {r.n_steps} steps by a full pack (SOC at its "
            f"upper limit, battery.soc_max = {self.vehicle.battery.soc_max:g}){lost}; a lower "
            "initial_soc leaves the pack room for it"
        ]

    def _soc_at(self, time_s: float | None) -> float | None:
        """The simulated SOC at ``time_s`` (None: at the end); None where it is not kept."""
        r = self.result
        if time_s is None or time_s >= r.duration_s:
            return r.final_soc
        s = r.series
        if s is None or "soc" not in s or not len(s["soc"]):
            return None  # record = false: only the end's SOC is known
        t = np.concatenate(([0.0], s["time_s"]))
        y = np.concatenate(([self.vehicle.battery.initial_soc], s["soc"]))
        return float(np.interp(time_s, t, y))

    def _start_below(self) -> list[str]:
        """One line when the run starts at or below SOC thresholds: their range is 0 km."""
        soc0 = self.vehicle.battery.initial_soc
        below = [t for t in self.result.thresholds if t.soc >= soc0]
        if not below:
            return []
        names = ", ".join(f"SOC {t.soc:g} (range {t.label} %)" for t in below)
        return [
            f"the run starts at SOC {soc0:g}, at or below {names}: "
            f"{'it is' if len(below) == 1 else 'they are'} reached at the start, a range of "
            "0 km that says nothing of the car (initial_soc, or the log's first soc_pct sample, "
            "sets where it starts)"
        ]

    def _short_soc(self) -> list[str]:
        """One line when a trip's logged SOC ends before the run: the end SOC is compared there."""
        log = self.cycle.measured
        if log is None:
            return []
        last = log.last_valid("soc_pct")
        end = min(self.result.duration_s, log.duration_s)
        if last is None or last[0] >= end:
            return []
        return [
            f"the log's last soc_pct sample is at t = {last[0]:g} s, {end - last[0]:g} s before "
            f"the end ({end:g} s): the end SOC is compared with the simulated SOC at "
            f"{last[0]:g} s"
        ]

    def _late_soc(self) -> list[str]:
        """One line when a trip run starts from a ``soc_pct`` sample logged after t = 0.

        The run starts at t = 0 with the log's first valid SOC sample; when that
        sample is later, the run drives the stretch before it from a SOC the
        log did not have there.
        """
        log = self.cycle.measured
        if self.initial_soc_from != "log" or log is None:
            return []
        first = log.first_valid("soc_pct")
        if first is None or first[0] <= 0.0:
            return []
        t0, soc = first
        return [
            f"the log's first soc_pct sample is at t = {t0:g} s ({soc:g} %): the run starts at "
            f"t = 0 with it, so its first {t0:g} s are driven from a SOC the log does not give "
            "there; initial_soc sets the SOC at t = 0"
        ]

    def _resampling(self) -> list[str]:
        """One line when ``dt_s`` resampled some of the input's intervals more coarsely.

        The resampled input is another input: its speed changes inside the new
        intervals are gone (accelerations smoothed away) and it covers another
        distance, which the line gives. A ``dt_s`` at or below the input's
        smallest spacing only adds points; above it, even a 1 s resampling of a
        log with a few shorter intervals leaves speed changes out (a probe's
        phone log: 708 intervals under 1 s, its energy 2 % lower).
        """
        orig = self.cycle.resampled_from
        dt = self.spec.dt_s
        if orig is None or dt is None or not orig[3]:
            return []
        d0, median, smallest, shorter = orig
        d1 = self.cycle.distance_m
        change = f" ({100.0 * (d1 / d0 - 1.0):+.2f} %)" if d0 > 0.0 else ""
        return [
            f"dt_s = {dt:g} s resamples the input, {shorter} of whose intervals are shorter "
            f"(its samples are {median:g} s apart in the median, {smallest:g} s at the least): "
            f"the resampled speeds cover {d1 / 1000.0:.3f} km where the input's cover "
            f"{d0 / 1000.0:.3f} km{change}, and the speed changes inside the new intervals are "
            f"left out, the accelerations (and their energy) with them; a dt_s of "
            f"{smallest:g} s or less keeps them"
        ]

    def _events_missed(self) -> list[str]:
        """One line naming the scheduled events the run ended before (empty: all applied).

        An event applies when the run passes its time, distance or the start of
        its lap; one at or beyond where the run ended (the end of a
        ``repeat = false`` input, or a stop) never changed anything, which the
        results would otherwise not show.
        """
        r, spec = self.result, self.spec
        if not spec.events:
            return []
        fired = sum(1 for e in r.events if e.kind == "scheduled")
        if fired >= len(spec.events):
            return []
        reach = {"time": r.duration_s, "distance": r.distance_m, "lap": r.laps + 1.0}
        late = [e for e in spec.events if e.value >= reach[e.at]]
        names = []
        for e in late:
            key, value = {
                "time": ("at_time_s", e.value),
                "distance": ("at_distance_km", e.value / 1000.0),
                "lap": ("at_lap", e.value),
            }[e.at]
            names.append(f"{e.label or 'scheduled event'!r} ({key} = {value:g})")
        if len(names) > MAX_LISTED:  # thousands of names made one line the PDF took 14 s over
            names = [*names[: MAX_LISTED - 1], f"{len(names) - MAX_LISTED + 1} more"]
        before = (
            " before "
            + (", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else names[0])
            if names
            else ""
        )
        n = len(spec.events) - fired
        return [
            f"{n} of {len(spec.events)} scheduled event{'s' if len(spec.events) != 1 else ''} "
            f"{'was' if n == 1 else 'were'} never applied: the run ended at {r.duration_s:g} s, "
            f"{r.distance_m / 1000.0:.2f} km after {r.laps:g} lap{'' if r.laps == 1 else 's'} "
            f"({r.stop_reason}){before}"
        ]

    def _stops_missed(self) -> list[str]:
        """The stops a run that ended with its input did not reach (empty: none asked or all reached)."""
        r, spec = self.result, self.spec
        if r.stop_reason != "end of input":
            return []
        missed = [
            f"SOC {t.soc:g} (range {t.label} %)" for t in r.thresholds if t.distance_m is None
        ]
        if spec.max_distance_km and r.distance_m < spec.max_distance_km * 1000.0:
            missed.append(f"stop.distance_km = {spec.max_distance_km:g}")
        if spec.max_time_s and r.duration_s < spec.max_time_s:
            missed.append(f"stop.time_s = {spec.max_time_s:g}")
        return missed

    def _against_log(self, log: MeasuredLog, events: list[dict[str, Any]]) -> dict[str, Any]:
        """``measured``, ``simulated`` and ``deviation_pct`` of a logged trip; gaps as events.

        The measurements are taken over the simulated time, ``[0, duration]``
        (the whole log for a run that ends with its input). A run that
        repeated the log has no like-for-like reference: its deviations are
        None.
        """
        r = self.result
        one_pass = r.duration_s <= log.duration_s * (1.0 + 1e-12)
        meas = measured_totals(log, r.duration_s if one_pass else None)
        meas["missing_samples"] = dict(log.missing)
        meas["gaps"] = len(log.gaps)
        meas["gap_limit_s"] = MAX_GAP_S
        meas["elevation"] = elevation_summary(log)
        sim = {
            "energy_wh": r.terminal_energy_j / 3600.0,
            "charge_ah": r.charge_c / 3600.0,
            "soc_start": self.vehicle.battery.initial_soc,
            "soc_start_from": self.initial_soc_from,
            # at the log's last SOC sample, where the log's SOC ends before the run
            "soc_end": self._soc_at(meas.get("soc_end_time_s")),
            "distance_km": r.distance_m / 1000.0,
            "duration_s": r.duration_s,
            "hvac": self.hvac,
            "hvac_note": self.hvac_note,
            "trip_notes": self.trip_notes,
            "hvac_wh": float(np.sum(r.series["hvac_w"] * r.series["dt_s"])) / 3600.0
            if r.series is not None and "hvac_w" in r.series
            else None,
        }
        keys = ("energy_wh", "charge_ah", "soc_end", "distance_km")
        dev = {k: pct_change(sim[k], meas[k]) if one_pass else None for k in keys}
        start = meas.get("soc_start")
        if (
            self.initial_soc_from == "scenario"
            and start is not None
            and abs(self.vehicle.battery.initial_soc - start) > 0.005
        ):
            # the run started from the scenario's SOC, not the log's: its end SOC is another
            # trip's (a probe's 0.3 for a log starting at 0.63: -33.8 points in the summary)
            dev["soc_end"] = None
        for g in log.gaps:
            if g.time_s > r.duration_s:
                continue
            soc = self._soc_at(g.time_s) if r.series else None  # as kept in the series
            inside = log.time_s <= g.time_s
            dist_m = float(np.trapezoid(log.speed_mps[inside], log.time_s[inside]))
            events.append(
                {
                    "time_s": g.time_s,
                    "distance_km": dist_m / 1000.0,
                    "soc": soc,
                    "kind": "data_gap",
                    "level": "WARNING",
                    "message": f"no samples for {g.duration_s:g} s from t = {g.time_s:g} s "
                    f"(longer than {MAX_GAP_S:g} s): input and measurements are linear across it",
                    "duration_s": g.duration_s,
                }
            )
        events.sort(key=lambda e: e["time_s"])
        return {"measured": meas, "simulated": sim, "deviation_pct": dev}


def speed_warning(speed_mps: float, veh: Vehicle, policy: str) -> list[str]:
    """The line for an input that asks for ``speed_mps`` [m/s] beyond ``veh``'s top speed ([]: it does not).

    The top speed is where the motor reaches its ``speed_max_rpm``
    (``Vehicle.top_speed_from_motor_mps``; a relative 1e-9 is rounding, as the
    summary's ``trace.reachable``).
    """
    top = veh.top_speed_from_motor_mps
    if not speed_mps > top * (1 + 1e-9):
        return []
    return [
        f"the input asks for {speed_mps * 3.6:.1f} km/h, beyond the vehicle's top speed of "
        f"{top * 3.6:.1f} km/h (the motor's speed_max_rpm, {veh.motor.speed_max_rpm:g} rpm); "
        f"policy '{policy}'"
    ]


def grade_warnings(cycle: Cycle) -> list[str]:
    """The line for a logged trip whose filtered elevation is steeper than the grade evsim
    drives (:data:`evsim.inputs.trips.MAX_ROAD_GRADE_PCT`) somewhere ([]: nowhere).

    The grade is clipped there, so the road the run climbs is not the profile's (which
    it otherwise integrates back to exactly): a probe's log rising 2 m a second climbed
    429 of its 596 m, with only ``clipped_intervals`` in results.json to say so.
    """
    log = cycle.measured
    if log is None or log.elevation is None or not log.elevation.clipped:
        return []
    src = cycle.source.removeprefix("bundled:")
    return [
        f"{src}: the filtered elevation is steeper than +-{MAX_ROAD_GRADE_PCT:g} % on "
        f"{log.elevation.clipped} interval(s): the grade is clipped there, so the run climbs "
        "less than the log's profile (measured.elevation in results.json)"
    ]


def gap_warnings(cycle: Cycle, until_s: float = float("inf")) -> list[str]:
    """One line per gap of ``cycle`` before ``until_s`` [s] (``Cycle.gaps``), or a summary of many.

    Each line names the input (its file), the time and row where the samples
    resume, the gap's length and the limit: across the gap the input is the
    straight line the reader drew. Up to :data:`MAX_GAP_LINES` gaps get a line
    each; more give one line with their count, the longest and the first few.
    """
    gaps = [g for g in cycle.gaps if g.time_s < until_s]
    if not gaps:
        return []
    src = cycle.source.removeprefix("bundled:")
    lim = f"longer than the {cycle.gap_limit_s:g} s limit"

    def at(g: Gap) -> str:
        row = f", row {g.row}" if g.row is not None else ""
        return f"{g.duration_s:g} s from t = {g.time_s:g} s{row}"

    bridged = "speed and measurements" if cycle.measured is not None else "the speed"
    tail = f"the input is a straight line across it ({bridged} bridged linearly)"
    if len(gaps) <= MAX_GAP_LINES:
        return [f"{src}: no samples for {at(g)} ({lim}): {tail}" for g in gaps]
    longest = max(gaps, key=lambda g: g.duration_s)
    first = "; ".join(at(g) for g in gaps[:3])
    every = "; every one a data_gap event" if cycle.measured is not None else ""
    return [
        f"{src}: {len(gaps)} gaps without samples {lim} (longest {at(longest)}; first {first}"
        f"{every}): the input is a straight line across each"
    ]


def _shape(line: str) -> str:
    """A warning with its numbers blanked: the same warning of another run or variant."""
    return re.sub(r"\d[\d.,e+-]*", "#", line)


@dataclass
class ScenarioResult:
    scenario: Scenario
    vehicle: Vehicle
    check: list[dict[str, Any]] | None
    runs: list[RunOutcome]
    variation_runs: list[RunOutcome]
    variations: list[dict[str, Any]]
    performance: dict[str, Any] | None
    claims: list[dict[str, Any]] | None
    studies: list[Any] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    command: str = ""
    #: What makes the scenario's numbers doubtful beyond a single run: vehicle values no
    #: road vehicle has (:func:`evsim.analysis.plausibility.implausible_values`, prefixed
    #: with the runs whose overrides give them), an analytic check beyond the top speed.
    #: results.json ``warnings`` (absent when empty); each run's own are its ``warnings``.
    warnings: list[str] = field(default_factory=list)

    def all_warnings(self) -> list[tuple[str | None, str]]:
        """Every warning of the scenario for a report: ``(run id or None, line)``.

        The scenario's (:attr:`warnings`, run None) first, then each run's
        (:meth:`RunOutcome.warnings`) in run order, Table III variant runs last
        with only what their base run does not say already (a line that differs
        from one of the base run's in its numbers alone is the base run's).
        """
        out: list[tuple[str | None, str]] = [(None, w) for w in self.warnings]
        said: dict[str, set[str]] = {}
        for o in self.runs:
            lines = o.warnings()
            said[o.id] = {_shape(w) for w in lines}
            out += [(o.id, w) for w in lines]
        for o in self.variation_runs:
            base = said.get(o.variant_of or "", set())
            out += [(o.id, w) for w in o.warnings() if _shape(w) not in base]
        return out

    def outcome(self, run_id: str) -> RunOutcome:
        for o in self.runs:
            if o.id == run_id:
                return o
        raise KeyError(run_id)


def pct_change(value: float | None, ref: float | None) -> float | None:
    """``value`` against ``ref`` in per cent (None where either is missing or ref is 0, and
    where the ratio is not a number: a ref so small (1e-319 Wh, a probe's log of 1e-320 A)
    that it overflows; such a change has no per cent to tell, and the report's axes none
    to scale to)."""
    if value is None or ref is None or ref == 0:
        return None
    out = (value / ref - 1.0) * 100.0
    return out if math.isfinite(out) else None


def study_summaries(sr: ScenarioResult) -> list[dict[str, Any]]:
    """Each study's ``summary()``, naming only the files the scenario writes.

    The studies' files are written with the runs' Parquet series: without
    ``parquet`` in ``outputs.artefacts`` none exists, and none is named (a probe
    found results.json and the report naming ``studies/g.parquet``, absent).
    """
    out = [s.summary() for s in sr.studies]
    if "parquet" not in sr.scenario.artefacts:
        for d in out:
            if isinstance(d, dict):
                d["files"] = []
                if "vehicle_file" in d:
                    d["vehicle_file"] = None
    return out


def results_document(sr: ScenarioResult) -> dict[str, Any]:
    """The ``results.json`` content: deterministic (no wall-clock times or temp paths)."""
    sc = sr.scenario
    v = sr.vehicle
    doc: dict[str, Any] = {
        "evsim_version": __version__,
        "scenario": {
            "name": sc.name,
            "title": sc.title,
            "file": sc.file,
            "sha256": sc.sha256,
            "reference": sc.reference,
        },
        "vehicle": {
            "name": v.name,
            "file": v.file,
            "parameters": jsonable(v.parameters),
            "sources": v.sources,
            "tyre_diameter_m": v.tyres.diameter_m,
            "motor_map": v.motor.map_file and v.motor.efficiency_map.source
            if v.motor.efficiency_map
            else None,
            "top_speed_from_motor_kmh": v.top_speed_from_motor_mps * 3.6,
        },
    }
    if sr.check is not None:
        doc["analytic_check"] = check_json(sr.check)
        doc["analytic_check_detail"] = sr.check
    doc["runs"] = [o.summary() for o in sr.runs]
    doc["variations"] = sr.variations
    if sr.performance is not None:
        doc["performance"] = sr.performance
    if sr.claims is not None:
        doc["claims"] = sr.claims
    if sr.studies:
        doc["studies"] = study_summaries(sr)
    if sr.warnings:
        doc["warnings"] = list(sr.warnings)
    return jsonable(doc)
