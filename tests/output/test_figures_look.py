"""What issue 14.10 found by looking at the figures, held by tests.

Each defect was seen on the rendered pages; the checks here are the parts a
test can state: distinct run colours, whole labels, framed legends, the target
line on top, and the shared time-series frame giving a fresh figure's drawing.
"""

from __future__ import annotations

import re

import matplotlib
import numpy as np
import pytest

from evsim.output import figures as F
from evsim.runs.results import ScenarioResult


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)], float)


def test_runs_that_were_alike_get_distinct_colours(paper_result: ScenarioResult) -> None:
    col = {o.id: F.run_colour(paper_result, o) for o in paper_result.runs}
    assert len(set(col.values())) == len(col)  # six runs, six colours
    # NEDC and const 81 were two blues, IDC and const 50 two oranges: now far apart
    # (Euclidean RGB distance; 100 of 441 is a clearly different hue or lightness)
    for a, b in (("nedc", "const81"), ("idc", "const50")):
        assert np.linalg.norm(_rgb(col[a]) - _rgb(col[b])) > 100, (a, b)


def test_a_variant_takes_its_base_runs_colour(paper_result: ScenarioResult) -> None:
    v = paper_result.variation_runs[0]
    assert F.run_colour(paper_result, v) == F.run_colour(
        paper_result, paper_result.outcome(v.variant_of or "")
    )


def test_legends_have_a_frame() -> None:
    assert F.RC["legend.frameon"] is True


def _svg_texts(svg: str) -> list[str]:
    return re.findall(r"<text[^>]*>([^<]*)</text>", svg)


def test_table3_labels_are_whole(paper_result: ScenarioResult) -> None:
    with matplotlib.rc_context(F._rc()):
        fig = F.fig_table3(paper_result)
    assert fig is not None
    texts = _svg_texts(fig.svg)
    assert not any("\u2026" in t for t in texts)  # nothing cut
    assert "Indian driving cycle (IDC)" in texts


def test_shared_time_series_frame_draws_what_a_fresh_figure_draws(
    paper_result: ScenarioResult,
) -> None:
    runs = F._cycle_runs(paper_result)[:2]
    with matplotlib.rc_context(F._rc()):
        canvas = F._TimeSeriesCanvas()
        shared = [F.fig_time_series(paper_result, o, canvas).svg for o in runs]
        fresh = [F.fig_time_series(paper_result, o).svg for o in runs]
    assert shared == fresh
    assert shared[0] != shared[1]


def test_the_target_line_is_drawn_over_the_vehicle_line(paper_result: ScenarioResult) -> None:
    o = paper_result.outcome("nedc")
    with matplotlib.rc_context(F._rc()):
        canvas = F._TimeSeriesCanvas()
        canvas.draw(paper_result, o)
    lines = {ln.get_label(): ln for ln in canvas.axs[0].lines}
    target, vehicle = lines["cycle (target)"], lines["vehicle"]
    assert target.get_zorder() > vehicle.get_zorder()
    assert target.get_linewidth() < vehicle.get_linewidth()  # the wide line stays visible beneath
    assert target.get_linestyle() != "-"


@pytest.mark.parametrize("n", [10, 5000])
def test_decimation_keeps_every_peak(n: int) -> None:
    x = np.arange(n, dtype=float)
    y = np.sin(x / 7.0)
    y[n // 3] = 5.0  # one spike
    xd, yd = F.decimate(x, y, 400)
    assert len(xd) <= max(400, n)
    assert yd.max() == 5.0
    assert yd.min() == y.min()
