"""Plain JSON values from results: numpy scalars unwrapped, non-finite floats made explicit."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def jsonable(x: Any) -> Any:
    """``x`` with dict keys as strings, tuples as lists, numpy scalars as Python numbers.

    NaN becomes ``null``; infinities become the strings ``"inf"``/``"-inf"``
    (``regen.max_torque_nm = inf`` means "no limit" and must stay visible).
    """
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x
