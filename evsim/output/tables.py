"""Result tables as polars DataFrames, and the Parquet time series."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from evsim.sim.engine import MODE_NAMES

if TYPE_CHECKING:
    from evsim.runs.results import RunOutcome


def series_frame(o: RunOutcome) -> pl.DataFrame:
    """Every signal of a run, one row per step, unit-suffixed columns; ``mode`` as a category."""
    s = o.result.series
    if s is None:
        raise ValueError(f"run {o.id} kept no time series")
    cols: dict[str, pl.Series] = {}
    for k, v in s.items():
        if k == "mode":
            cols["mode"] = pl.Series(
                "mode", np.asarray(MODE_NAMES)[v], dtype=pl.Enum(list(MODE_NAMES))
            )
        else:
            cols[k] = pl.Series(k, v)
    return pl.DataFrame(cols)


def write_parquet(df: pl.DataFrame, path: Path) -> None:
    # statistics off and one row group: byte-identical files for identical inputs
    df.write_parquet(path, compression="zstd", statistics=False, row_group_size=max(df.height, 1))
