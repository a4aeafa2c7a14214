"""Parameter studies over a scenario's runs (one at a time, grids, random sampling) and
calibration (least-squares fits of free parameters to reference results).

Imports: :mod:`evsim.runs` (the base runs' results), :mod:`evsim.inputs`,
:mod:`evsim.sim` (the batch engine) and below.
"""
