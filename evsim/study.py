"""Parameter studies (sweeps, grids, random sampling, calibration). See issue 4."""

from __future__ import annotations

from evsim.spec import Str, Table

STUDY_SPEC = Table(
    doc="A parameter study",
    fields={"kind": Str(choices=("sweep", "grid", "random", "calibration"))},
)
