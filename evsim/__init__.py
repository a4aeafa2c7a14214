"""evsim: an electric-vehicle energy and range simulator.

Layers (imports point one way only):
``physics`` (pure numpy functions) <- ``components`` (frozen parameter
dataclasses) <- ``engine`` (the only time loop) <- ``scenario``/``cycles``
(inputs) and ``output`` (Rerun, plots, report) <- ``cli``.
"""

__version__ = "0.1.0"
