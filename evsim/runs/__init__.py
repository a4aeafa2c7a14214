"""A scenario's runs: resolving vehicles and inputs, running the engine, the paper's
Table III rows (:mod:`~evsim.runs.runner`), their results and ``results.json``
(:mod:`~evsim.runs.results`), and the paper's claims checked against them
(:mod:`~evsim.runs.claims`).

Imports: :mod:`evsim.analysis`, :mod:`evsim.inputs`, :mod:`evsim.sim`,
:mod:`evsim.model` and the foundation.
"""
