"""Every parameter path a scenario may set, vary or calibrate, with its unit and bounds.

The vehicle's paths (:func:`evsim.inputs.vehicle.parameter_paths`) and the scenario's
loads. Overrides, variations, events and studies all check against this one table.
"""

from __future__ import annotations

from evsim.inputs.spec import Num
from evsim.inputs.vehicle import parameter_paths

SCENARIO_PARAMS = {
    "road.slope_pct": Num(unit="%", doc="Road slope", minimum=-100.0, maximum=100.0),
    "loads.payload_kg": Num(
        unit="kg", doc="Payload added to the vehicle mass", minimum=0.0, maximum=1e5
    ),
    "loads.auxiliary_w": Num(
        unit="W", doc="Auxiliary power (replaces the vehicle's)", minimum=0.0, maximum=1e6
    ),
}


def all_parameter_paths() -> dict[str, Num]:
    """``{path: Num}`` of every vehicle parameter and scenario load."""
    return {**parameter_paths(), **SCENARIO_PARAMS}
