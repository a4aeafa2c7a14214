"""evsim: an electric-vehicle energy and range simulator.

The package is laid out by layers; each imports only the ones before it
(``tests/unit/test_layers.py`` holds it, ``docs/architecture.md`` draws it):

``physics`` (the equations, once) <- ``model`` (the vehicle's parameters) <-
``sim`` (compiled step kernel, event-based engine, batch engine) <- ``inputs``
(scenario, vehicle, cycle and map files) <- ``analysis`` (analytic check,
performance) <- ``runs`` (a scenario's runs and results) <- ``studies``
(parameter studies, calibration) <- ``pipeline`` (a whole scenario) <- ``output``
(Rerun, figures, reports) <- ``cli``.

The names most scripts need are importable from here (``from evsim import
simulate, load_vehicle, Trace``). They are resolved on first use, so ``import
evsim`` stays cheap (the command line imports only what a command runs).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> the module that defines it (imported on first access)
_PUBLIC = {
    "simulate": "evsim.sim.engine",
    "Trace": "evsim.sim.engine",
    "RunSettings": "evsim.sim.engine",
    "StepParams": "evsim.sim.engine",
    "ScheduledEvent": "evsim.sim.engine",
    "RunResult": "evsim.sim.engine",
    "run_batch": "evsim.sim.batch",
    "Vehicle": "evsim.model.components",
    "load_vehicle": "evsim.inputs.vehicle",
    "load_scenario": "evsim.inputs.scenario",
    "read_cycle_csv": "evsim.inputs.cycles",
    "resolve_cycle": "evsim.inputs.cycles",
    "analytic_check": "evsim.analysis.check",
    "performance": "evsim.analysis.performance",
    "run_scenario": "evsim.pipeline",
    "results_document": "evsim.runs.results",
    "EvsimError": "evsim.errors",
    "InputError": "evsim.errors",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    # lazy: resolving a public name imports its module only when a script uses it
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'evsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
