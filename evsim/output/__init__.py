"""The outputs: the Rerun recording, the figures, the HTML and PDF reports, Parquet
tables and the all-or-nothing staging of artefacts.

Outputs read results and never recompute physics. Imports: the result types of
:mod:`evsim.runs` and the display constants of :mod:`evsim.sim`; rerun, matplotlib,
jinja2 and typst are imported only here.
"""

#: Runs given a time-series figure in the report (0.2 s of drawing each); the runs beyond
#: are in its tables and SOC figure, the Parquet files and the recording.
MAX_RUN_FIGURES = 12
