"""Physical constants and unit conversions, exact, each with its source.

Simulation inputs that a paper may choose differently (gravity, air density)
are vehicle/environment parameters; the values here are their defaults.
"""

from __future__ import annotations

import math

#: Gravitational acceleration used by Bhatt (2016), Section II [m/s^2].
#: (Standard gravity is 9.80665 m/s^2, CGPM 1901; the paper rounds to 9.81.)
GRAVITY_MPS2 = 9.81
#: Standard gravity, CGPM 1901 [m/s^2]; exposed for users who want it.
STANDARD_GRAVITY_MPS2 = 9.80665
#: Air density used by Bhatt (2016), Table I [kg/m^3].
AIR_DENSITY_KGPM3 = 1.2

#: km/h -> m/s, exact (1 km / 3600 s).
KMH_TO_MPS = 1.0 / 3.6
MPS_TO_KMH = 3.6
#: One inch in metres, exact (international yard and pound agreement, 1959).
INCH_M = 0.0254
#: rpm -> rad/s, exact.
RPM_TO_RADPS = 2.0 * math.pi / 60.0
RADPS_TO_RPM = 60.0 / (2.0 * math.pi)
#: One ampere-hour in coulombs, exact.
AH_TO_C = 3600.0
#: One watt-hour in joules, exact.
WH_TO_J = 3600.0
#: Reference speed of the rolling-resistance polynomial, eq. (3): 100 km/h
#: (the paper prints 27.78 m/s, which is 100 km/h rounded) [m/s].
ROLLING_REFERENCE_SPEED_MPS = 100.0 * KMH_TO_MPS
