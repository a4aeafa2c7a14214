"""Analyses of one vehicle: the paper's analytic check at a constant speed and the
performance figures (acceleration, top speed, gradeability).

Imports: :mod:`evsim.sim`, :mod:`evsim.model`, :mod:`evsim.physics`, the foundation.
"""
