"""The equations of the model, each written once: road load, drivetrain, motor, battery.

Every function is one equation with its number in Bhatt (2016) or its source,
its units and its edge cases in the docstring. They are scalar functions compiled
with numba, so the compiled step kernel (:mod:`evsim.sim.kernel`) calls them as
they are, and plain Python (the analytic check, tests, ``NUMBA_DISABLE_JIT=1``)
calls the same code.

Imports: numpy, numba, :mod:`evsim.constants` and :mod:`evsim.errors`; no I/O, no state.
"""
