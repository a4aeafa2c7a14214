"""The readers of evsim's files, strict at the boundary: scenario and vehicle TOML, drive
cycle and motor map CSV, the declarative spec that validates them (and prints ``evsim
schema``), the parameter paths and the ``[[studies]]`` section.

Every error names the file, the key or row, the value and what is valid.
Imports: :mod:`evsim.sim` (run settings, events), :mod:`evsim.model`,
:mod:`evsim.physics` and the foundation.
"""
