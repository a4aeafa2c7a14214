"""The simulation engines.

* :mod:`evsim.sim.kernel`: the backward model of one step, composed of the
  equations of :mod:`evsim.physics` and compiled with numba (one pass per step),
  with the cumulative states and the location of state events;
* :mod:`evsim.sim.engine`: :func:`~evsim.sim.engine.simulate`, the event-based
  walk over an input (scheduled events, SOC thresholds, limits, ``follow``);
* :mod:`evsim.sim.batch`: many variants of a vehicle on one input (studies).

Imports: :mod:`evsim.model`, :mod:`evsim.physics` and the foundation; never the
readers, studies or outputs above.
"""
