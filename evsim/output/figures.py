"""The report's figures: matplotlib, drawn once, kept as SVG text.

Every figure reads a :class:`~evsim.runs.results.ScenarioResult` (series, summaries,
the motor map) and never recomputes physics. The same SVG goes inline into
``report.html`` and as an image file into the Typst PDF, so both show exactly
the same drawing.

Choices that keep the report small and fast:

* ``matplotlib.figure.Figure`` without pyplot (no GUI backend, no global state);
* text stays text (``svg.fonttype = "none"``, DejaVu Sans, the font matplotlib
  ships; the PDF engine is given the same font files), so SVGs stay small and
  their labels can be searched and copied;
* a line never has more than :data:`MAX_POINTS` vertices (min/max decimation
  keeps the peaks); operating points on the motor map are de-duplicated on a
  fine grid;
* a fixed ``svg.hashsalt`` per figure and no date: identical inputs give
  byte-identical SVGs, and element ids are unique across the inline figures of
  one HTML page;
* nothing is rasterised;
* the cycles' time-series figures share one frame (:class:`_TimeSeriesCanvas`:
  figure, axes and ticks built once, only the data redrawn), whose SVG is byte
  for byte a fresh figure's.

What a reader sees (issue 14.10, checked on the rendered pages): every run has
one colour in every figure (:func:`run_colour`, :data:`RUN_COLOURS`), legends
have a frame and sit in head room above the data or below the axes, the
cycle's target is drawn dashed on top of the wider vehicle line, and labels
are whole (Table III's on two lines). Only a scenario that reproduces the
paper (:func:`is_paper`) gets the paper's words ("paper's range", its figure
numbers); a legend entry appears only for what is drawn.

Logged trips (runs with a measured log) also get the validation figures
(:func:`validation_figures`). These are a parity plot of simulated against measured pack
energy, the per-trip deviations, and the battery power and SOC of the worst trip. Their
rows (:func:`validation_rows`) are the runs' ``measured``/``simulated`` of
``results.json``, with the season taken from the trip set's ``trips.csv``.

Strings from scenario files reach matplotlib only through :func:`mpl_text`,
which disables mathtext (``$``) so that a name can never be parsed as markup.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evsim.errors import CycleError
from evsim.inputs.trip_notes import trip_notes
from evsim.output import MAX_RUN_FIGURES
from evsim.sim.engine import ENERGY_KINDS, MODE_NAMES

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from evsim.runs.results import RunOutcome, ScenarioResult

#: Most vertices drawn for one line (min/max decimation beyond).
MAX_POINTS = 2000
#: Width of every figure [in]: the text width of an A4 page with 2 cm margins.
FIG_WIDTH_IN = 6.7
#: Okabe-Ito, a palette that stays distinct for colour-blind readers and in grey.
PALETTE = (
    "#0072B2",
    "#D55E00",
    "#009E73",
    "#CC79A7",
    "#E69F00",
    "#56B4E9",
    "#000000",
    "#F0E442",
)
#: One colour per run, the same in every figure (index = the run's place in the
#: scenario). Okabe-Ito's most distinct hues first, then black, olive and wine
#: (Tol's muted), so that six runs never give two blues or two oranges: the
#: palette above puts NEDC (blue) beside const 81 (sky blue) and IDC
#: (vermillion) beside const 50 (orange).
RUN_COLOURS = (
    "#0072B2",
    "#D55E00",
    "#009E73",
    "#CC79A7",
    "#000000",
    "#999933",
    "#882255",
    "#56B4E9",
)
RC = {
    "svg.fonttype": "none",
    "font.family": "DejaVu Sans",
    "font.size": 8.0,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "legend.fontsize": 7.0,
    "legend.frameon": True,  # a legend over a grid or data must read as one block
    "legend.framealpha": 0.92,
    "legend.edgecolor": "#b0b0b0",
    "legend.fancybox": False,
    "axes.grid": True,
    "grid.color": "#d0d0d0",
    "grid.linewidth": 0.5,
    "axes.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.0,
    "axes.prop_cycle": None,  # set in _rc() (needs cycler)
    "figure.dpi": 72.0,
    "savefig.dpi": 72.0,
    "path.simplify": True,
    "axes.formatter.use_mathtext": False,
    "text.usetex": False,
}
#: Display labels of the energy kinds (engine names -> words).
ENERGY_LABELS = {
    "aero": "aerodynamic drag",
    "rolling": "rolling resistance",
    "bearing": "bearing friction",
    "grade": "grade (climbing)",
    "kinetic": "kinetic energy (net)",
    "brake": "friction brakes",
    "gearbox": "gearbox",
    "motor": "motor-inverter",
    "battery": "battery resistance",
    "aux": "auxiliary",
    "unmet": "unmet demand",
}
ENERGY_COLOURS = {
    "aero": "#56B4E9",
    "rolling": "#0072B2",
    "bearing": "#9BB7D4",
    "grade": "#8C564B",
    "kinetic": "#BBBBBB",
    "brake": "#7F7F7F",
    "gearbox": "#F0E442",
    "motor": "#E69F00",
    "battery": "#D55E00",
    "aux": "#CC79A7",
    "unmet": "#000000",
}
#: The paper's figure numbers for its two time-series cycles (Bhatt 2016).
PAPER_TIME_FIGS = {"nedc": "Fig. 12-14", "idc": "Fig. 15-17"}
PAPER_GEAR_FIGS = {"nedc": "Fig. 18", "idc": "Fig. 19"}


@dataclass(frozen=True)
class ReportFigure:
    """One figure of the report: an SVG document and its words."""

    key: str  #: file stem and HTML anchor (``[a-z0-9_-]``)
    section: str  #: the report section it belongs to
    title: str
    caption: str
    svg: str  #: a complete ``<svg>`` element (no XML prolog)

    @property
    def nbytes(self) -> int:
        return len(self.svg.encode())


# --------------------------------------------------------------------------- helpers


def mpl_text(s: object, max_chars: int | None = None) -> str:
    """A string safe for matplotlib text: ``$`` cannot start mathtext; optionally shortened."""
    t = " ".join(str(s).split())
    if max_chars is not None and len(t) > max_chars:
        t = t[: max_chars - 1] + "\u2026"
    return t.replace("\\", "\\\\").replace("$", r"\$")


def slug(s: str) -> str:
    """A lower-case ``[a-z0-9_-]`` identifier made from any string."""
    out = re.sub(r"[^a-z0-9_-]+", "-", s.lower()).strip("-")
    return out or "x"


def decimate(x: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most ``n`` points of ``(x, y)``: the min and the max of each of ``n/2`` buckets.

    Keeps every peak and trough of a long series (unlike a stride), in order.
    """
    m = len(x)
    if m <= n:
        return x, y
    k = -(-m // max(n // 2, 1))  # bucket length
    buckets = -(-m // k)
    yy = np.full(buckets * k, np.nan)
    yy[:m] = y
    yy = yy.reshape(buckets, k)
    base = np.arange(buckets) * k
    idx = np.unique(
        np.concatenate((base + np.nanargmin(yy, axis=1), base + np.nanargmax(yy, axis=1)))
    )
    return x[idx], y[idx]


def _series(o: RunOutcome) -> dict[str, np.ndarray]:
    """A run's time series; callers pick runs that kept one (``record = true``)."""
    s = o.result.series
    if s is None or len(s.get("time_s", ())) == 0:  # a run of zero steps has no columns
        raise ValueError(f"run {o.id!r} kept no time series")
    return s


def _has_series(o: RunOutcome) -> bool:
    return o.result.series is not None and len(o.result.series.get("time_s", ())) > 0


def _first_lap(o: RunOutcome) -> dict[str, np.ndarray]:
    """The rows of the first lap of a run's time series."""
    s = _series(o)
    lap = s["lap"]
    mask = lap == lap[0]
    return {k: v[mask] for k, v in s.items()}


def _new_figure(
    height_in: float,
    salt: str,
    *,
    left: float = 0.62,
    right: float = 0.12,
    top: float = 0.12,
    bottom: float = 0.45,
    hspace: float = 0.12,
    wspace: float = 0.25,
) -> Figure:
    """A figure with fixed margins [in] (a layout engine would draw every figure twice)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIG_WIDTH_IN, height_in))
    fig.subplots_adjust(
        left=left / FIG_WIDTH_IN,
        right=1.0 - right / FIG_WIDTH_IN,
        top=1.0 - top / height_in,
        bottom=bottom / height_in,
        hspace=hspace,
        wspace=wspace,
    )
    fig._evsim_salt = salt  # type: ignore[attr-defined]
    return fig


def _svg(fig: Figure) -> str:
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": "evsim-" + fig._evsim_salt}):  # type: ignore[attr-defined]
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    start = text.find("<svg")
    if start < 0:  # a matplotlib that writes no <svg> is a bug to hear about
        raise RuntimeError("matplotlib produced no <svg> element")
    # one SVG per figure inline in one HTML page: keep the <svg> element only
    return _trim_numbers(text[start:])


_D_ATTR = re.compile(r'(?<= d=")[^"]*')
_XY_ATTR = re.compile(r'( [xy]=")(-?\d+\.\d\d)\d+"')
_DECIMALS = re.compile(r"(?<=\.\d\d)\d+")


def _trim_numbers(svg: str) -> str:
    """Coordinates to 0.01 pt (matplotlib writes 6 decimals): a third smaller, invisibly.

    Only path data (``d="..."``) and ``x``/``y`` attributes are touched, never text.
    """
    svg = _D_ATTR.sub(lambda m: _DECIMALS.sub("", m.group(0)), svg)
    return _group_markers(_XY_ATTR.sub(r'\1\2"', svg))


_USE = re.compile(r'^(\s*<use xlink:href="#\w+" x="[^"]*" y="[^"]*") style="([^"]*)"/>$')


def _group_markers(svg: str) -> str:
    """Runs of markers with one style: the style once on a ``<g>``, not on every ``<use>``."""
    lines = svg.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        m = _USE.match(lines[i])
        if m is None:
            out.append(lines[i])
            i += 1
            continue
        style = m.group(2)
        j = i
        run: list[str] = []
        while j < len(lines) and (mj := _USE.match(lines[j])) is not None and mj.group(2) == style:
            run.append(mj.group(1) + "/>")
            j += 1
        if len(run) >= 3:
            out += [f'<g style="{style}">', *run, "</g>"]
        else:
            out += lines[i:j]
        i = j
    return "\n".join(out)


def _rc() -> dict[str, Any]:
    from cycler import cycler

    rc = dict(RC)
    rc["axes.prop_cycle"] = cycler(color=list(PALETTE))
    return rc


def _label_width_in(labels: Iterable[str], size_pt: float = 7.5) -> float:
    """Left margin [in] for tick labels: DejaVu Sans averages about 0.6 em per character."""
    longest = max((len(s) for s in labels), default=4)
    return min(0.3 + longest * 0.53 * size_pt / 72.0, 3.6)


def _legend_entries(ax: Axes) -> tuple[list[Any], list[str]]:
    """Legend handles with markers large enough to see (the plotted ones may be tiny)."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    out = []
    for h in handles:
        if isinstance(h, Line2D) and h.get_linestyle() in ("None", "none", ""):
            out.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker=h.get_marker(),
                    color=h.get_color(),
                    ms=max(h.get_markersize(), 5.0),
                    mec=h.get_markeredgecolor(),
                    mew=h.get_markeredgewidth(),
                )
            )
        else:
            out.append(h)
    return out, labels


def _stairs_xy(t_end: np.ndarray, y: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Step values held over ``(t_{k-1}, t_k]`` as a polyline (flows are constant in a step)."""
    t_start = np.concatenate(([t0], t_end[:-1]))
    x = np.empty(2 * len(y))
    x[0::2], x[1::2] = t_start, t_end
    return x, np.repeat(y, 2)


def _line(ax: Axes, x: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    xd, yd = decimate(np.asarray(x, float), np.asarray(y, float))
    ax.plot(xd, yd, **kw)


def _flow(ax: Axes, t: np.ndarray, y: np.ndarray, t0: float, **kw: Any) -> None:
    x, yy = _stairs_xy(t, y, t0)
    _line(ax, x, yy, **kw)


#: Longest label on a figure (tick labels, legend entries) [characters].
MAX_LABEL = 56


def _run_label(o: RunOutcome) -> str:
    return mpl_text(o.spec.name or o.id, MAX_LABEL)


def run_colour(sr: ScenarioResult, o: RunOutcome) -> str:
    """The run's colour in every figure (a variant takes its base run's)."""
    rid = o.variant_of or o.id
    ids = [r.id for r in sr.runs]
    k = ids.index(rid) if rid in ids else len(ids)
    return RUN_COLOURS[k % len(RUN_COLOURS)]


def _headroom(ax: Axes, share: float) -> None:
    """Raise the top of the y axis so that the top ``share`` of the panel holds no data.

    A legend placed there (``loc="upper left"``) sits above the curves, not on them.
    """
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, lo + (hi - lo) / (1.0 - share))


def _cycle_runs(sr: ScenarioResult) -> list[RunOutcome]:
    return [o for o in sr.runs if o.spec.input.kind == "cycle" and _has_series(o)]


def is_paper(sr: ScenarioResult) -> bool:
    """Whether the scenario reproduces the paper (its reference names Bhatt 2016).

    Only such a scenario's report and figures speak of "the paper" (its table and
    figure numbers); any other speaks of its own references, or of none.
    """
    return "bhatt" in (sr.scenario.reference or "").lower()


_is_paper = is_paper


# --------------------------------------------------------------------------- the figures


def _map_grid(sr: ScenarioResult) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(speed [rpm], torque [N m], eta[speed, torque]) of the base vehicle's motor, if any."""
    m = sr.vehicle.motor
    if m.efficiency_map is not None:
        em = m.efficiency_map
        return em.speed_rpm, em.torque_nm, em.efficiency
    if m.loss_model is not None:
        em = m.loss_model.to_map(m.speed_max_rpm * 1.2, m.torque_max_nm * 1.2)
        return em.speed_rpm, em.torque_nm, em.efficiency
    return None


def _draw_map(ax: Axes, sr: ScenarioResult, t_lim: float, n_lim: float, filled: bool) -> Any:
    """Efficiency contours (mirrored into recuperation: the same map is used there) and envelope."""
    import matplotlib

    grid = _map_grid(sr)
    motor = sr.vehicle.motor
    cs = None
    if grid is not None:
        n, t, eta = grid
        keep_t = t <= t_lim * 1.02
        keep_n = n <= n_lim * 1.02
        if keep_n.sum() < 2 or keep_t.sum() < 2:  # a map coarser than the limits: draw it all
            keep_n, keep_t = np.ones_like(keep_n), np.ones_like(keep_t)
        if keep_n.sum() > 60:  # a smooth map: every other speed is plenty for contours
            keep_n &= np.arange(len(n)) % 2 == 0
        if keep_t.sum() > 100:  # and every other torque
            keep_t &= np.arange(len(t)) % 2 == 0
        n, t = n[keep_n], t[keep_t]
        em = motor.efficiency_map
        eta_r = em.regen_efficiency if em is not None and em.regen_efficiency is not None else eta
        eta, eta_r = eta[np.ix_(keep_n, keep_t)], eta_r[np.ix_(keep_n, keep_t)]
        tt = np.concatenate((-t[::-1][:-1], t))
        ee = np.concatenate((eta_r[:, ::-1][:, :-1], eta), axis=1)
        top = float(np.nanmax(ee))
        levels = [lv for lv in (0.6, 0.7, 0.8, 0.85, 0.875, 0.9, 0.925, 0.95) if lv < top]
        if filled and levels:
            cs = ax.contourf(
                n,
                tt,
                ee.T,
                levels=[*levels, top + 1e-6],
                cmap=matplotlib.colormaps["Greys"].with_extremes(under="white"),
                alpha=0.5,
                extend="min",
                vmin=levels[0] - 0.3,
                vmax=top,
            )
        if levels:
            lines = ax.contour(n, tt, ee.T, levels=levels, colors="#444444", linewidths=0.5)
            ax.clabel(lines, fmt="%.3g", fontsize=6, inline_spacing=1)
    ns = np.linspace(0.0, motor.speed_max_rpm, 120)
    env = motor.max_torque_nm(ns)
    # grey out what the motor cannot deliver
    ns_x = np.concatenate((ns, [motor.speed_max_rpm, n_lim]))
    env_x = np.concatenate((env, [0.0, 0.0]))
    ax.fill_between(ns_x, env_x, t_lim, color="white", alpha=0.55, lw=0)
    ax.fill_between(ns_x, -t_lim, -env_x, color="white", alpha=0.55, lw=0)
    ax.plot(ns, env, color="black", lw=1.3, label="torque envelope")
    ax.plot(ns, -env, color="black", lw=1.3)
    ax.plot([motor.speed_max_rpm] * 2, [-env[-1], env[-1]], color="black", lw=1.3)
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlim(0, n_lim)
    ax.set_ylim(-t_lim, t_lim)
    ax.set_xlabel("motor speed n_m [rpm]")
    ax.set_ylabel("motor torque M_m [N m]   (< 0: recuperation)")
    return cs


#: Grid on which operating points are de-duplicated [rpm], [N m]: about half a
#: marker (2.4 pt) on the motor-map figure (10,000 rpm and +-60 N m over some
#: 360 x 250 pt), so that no two drawn markers could be told apart anyway.
POINT_GRID_RPM = 50.0
POINT_GRID_NM = 0.5


def _unique_points(n: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Operating points de-duplicated on a :data:`POINT_GRID_RPM` x :data:`POINT_GRID_NM` grid."""
    q = np.unique(
        np.stack((np.round(n / POINT_GRID_RPM), np.round(t / POINT_GRID_NM)), axis=1), axis=0
    )
    return q[:, 0] * POINT_GRID_RPM, q[:, 1] * POINT_GRID_NM


def fig_motor_map(sr: ScenarioResult) -> ReportFigure | None:
    runs = [o for o in sr.runs if _has_series(o)]
    if not runs:
        return None
    motor = sr.vehicle.motor
    pts: list[tuple[RunOutcome, np.ndarray, np.ndarray]] = []
    t_max, n_max = motor.torque_max_nm, motor.speed_max_rpm
    for o in runs:
        s = _first_lap(o)
        moving = (s["mode"] != MODE_NAMES.index("standstill")) & (np.abs(s["motor_torque_nm"]) > 0)
        n, t = s["motor_speed_rpm"][moving], s["motor_torque_nm"][moving]
        if len(n):
            n, t = _unique_points(n, t)
            pts.append((o, n, t))
            t_max = max(t_max, float(np.max(np.abs(t))))
            n_max = max(n_max, float(np.max(n)))
    t_lim = math.ceil(t_max * 1.08 / 5.0) * 5.0
    n_lim = math.ceil(n_max * 1.03 / 500.0) * 500.0
    rows_legend = math.ceil((len(pts) + 1 + (sr.check is not None)) / 2)
    fig = _new_figure(
        4.4 + 0.16 * rows_legend, "motor_map", right=1.0, bottom=0.5 + 0.16 * rows_legend
    )
    ax = fig.add_subplot()
    cs = _draw_map(ax, sr, t_lim, n_lim, filled=True)
    markers = "o^sDvP*X"
    for k, (o, n, t) in enumerate(pts):
        if o.spec.input.kind == "cycle":
            ax.plot(
                n,
                t,
                ls="none",
                marker=markers[k % len(markers)],
                ms=2.4,
                mew=0,
                alpha=0.7,
                color=run_colour(sr, o),
                label=f"{_run_label(o)} ({len(n)} points)",
            )
        else:
            ax.plot(
                n,
                t,
                ls="none",
                marker="*",
                ms=9,
                mec="black",
                mew=0.5,
                color=run_colour(sr, o),
                label=_run_label(o),
            )
    paper_pt = _paper_map_point(sr)
    if paper_pt is not None:
        n_p, t_p, eta_p = paper_pt
        ax.plot(
            n_p,
            t_p,
            marker="x",
            ms=8,
            mew=1.6,
            color="#D55E00",
            ls="none",
            label=f"paper: eta_m = {eta_p:g} at ({t_p:g} N m, {n_p:g} rpm)",
        )
    fig.legend(
        *_legend_entries(ax), loc="lower center", ncols=2, fontsize=6.8, bbox_to_anchor=(0.5, 0.0)
    )
    if cs is not None:
        pos = ax.get_position()
        cax = fig.add_axes((pos.x1 + 0.1 / FIG_WIDTH_IN, pos.y0, 0.12 / FIG_WIDTH_IN, pos.height))
        cb = fig.colorbar(cs, cax=cax)
        cb.set_ticks([lv for lv in cs.levels[:-1]])
        cb.ax.yaxis.set_major_formatter("{x:.3g}")
        cb.set_label("efficiency eta_m [-]")
    return ReportFigure(
        "motor_map",
        "figures",
        "Motor-inverter efficiency map with the operating points of each run",
        "Efficiency of the motor and inverter over speed and torque (contours; the same map mirrored "
        "into recuperation, as the model uses it), the torque envelope (black, closed at the speed "
        "limit; what lies outside is paled) and the operating points of the first lap of each run (de-duplicated on a "
        f"{POINT_GRID_RPM:g} rpm x {POINT_GRID_NM:g} N m grid). Points outside the envelope are demands the vehicle cannot "
        "deliver; see Trace miss. The paper's Fig. 4."
        if _is_paper(sr)
        else "Efficiency of the motor and inverter over speed and torque with the torque envelope "
        "and the operating points of the first lap of each run.",
        _svg(fig),
    )


def _paper_map_point(sr: ScenarioResult) -> tuple[float, float, float] | None:
    if not sr.check:
        return None
    rows = {r["symbol"]: r for r in sr.check}
    try:
        n, t, eta = rows["n_m"]["paper"], rows["M_m"]["paper"], rows["eta_m"]["paper"]
    except KeyError:
        return None
    if n is None or t is None or eta is None:
        return None
    return float(n), float(t), float(eta)


class _TimeSeriesCanvas:
    """The time-series figure's frame (figure, five axes, their ticks), built once and
    redrawn for each run: only the data, limits and labels change between runs.

    Building a figure and its axes' ticks is about a third of drawing one; the
    cycles' figures share the layout, so each after the first saves that. A
    redrawn figure is the same drawing a fresh one would be (the tests compare
    their SVG text).
    """

    def __init__(self) -> None:
        self.fig = _new_figure(7.0, "ts", right=0.55, top=0.08, bottom=0.42, hspace=0.1)
        # not sharex: matplotlib then measures every sibling's tick labels for each
        # axis it draws (quadratic in panels); the same limits and hidden labels look the same
        self.axs = list(self.fig.subplots(4, 1, height_ratios=[1.0, 0.9, 1.0, 1.0]))
        for ax in self.axs[:-1]:
            ax.tick_params(labelbottom=False)
        d = self.axs[3]
        self.twin = d.twinx()
        self.twin.spines["right"].set_visible(True)
        self.twin.grid(False)
        self.axs[0].set_ylabel("speed [km/h]")
        self.axs[1].set_ylabel("shaft force F_S [kN]")
        self.axs[2].set_ylabel("power [kW]")
        d.set_ylabel("battery power P_B [kW]", color=PALETTE[3])
        self.twin.set_ylabel("SOC [%]")

    def clear(self) -> None:
        """Remove the previous run's lines and legends; autoscale again."""
        for ax in [*self.axs, self.twin]:
            for ln in list(ax.lines):
                ln.remove()
            if ax.legend_ is not None:
                ax.legend_.remove()
            ax.relim()
            ax.set_autoscale_on(True)

    def draw(self, sr: ScenarioResult, o: RunOutcome) -> str:
        self.clear()
        self.fig._evsim_salt = f"ts-{o.id}"  # type: ignore[attr-defined]
        s = _first_lap(o)
        t = s["time_s"]
        t0 = float(t[0] - s["dt_s"][0])
        a, b, c, d = self.axs
        # the vehicle wide and pale underneath, the target thin, dark and dashed on top:
        # where the car follows the cycle both stay visible
        a.plot(t, s["speed_mps"] * 3.6, color=PALETTE[5], lw=2.2, label="vehicle", zorder=2)
        a.plot(
            np.concatenate(([t0], t)),
            np.concatenate(([s["speed_target_mps"][0]], s["speed_target_mps"])) * 3.6,
            color="#222222",
            lw=0.7,
            ls=(0, (4.0, 2.0)),
            label="cycle (target)",
            zorder=3,
        )
        top = o.summary()["trace"]["top_speed_kmh"]
        if float(np.max(s["speed_target_mps"])) * 3.6 > top:
            a.axhline(top, color=PALETTE[1], lw=0.8, ls="--", label=f"top speed {top:.1f} km/h")
        a.autoscale_view()
        a.set_ylim(bottom=0.0)
        _headroom(a, 0.22)
        a.legend(loc="upper left", ncols=3)
        _flow(b, t, s["force_shaft_n"] / 1000.0, t0, color=PALETTE[2], lw=0.8)
        b.axhline(0.0, color="black", lw=0.4)
        _flow(
            c,
            t,
            s["shaft_power_w"] / 1000.0,
            t0,
            color=PALETTE[2],
            lw=0.8,
            label="shaft (wheels) P_S",
        )
        _flow(
            c,
            t,
            s["motor_elec_power_w"] / 1000.0,
            t0,
            color=PALETTE[1],
            lw=0.8,
            label="motor-inverter input (DC) P_m / eta_m",
        )
        c.axhline(0.0, color="black", lw=0.4)
        c.autoscale_view()
        _headroom(c, 0.22)
        c.legend(loc="upper left", ncols=2)
        _flow(
            d, t, s["battery_power_w"] / 1000.0, t0, color=PALETTE[3], lw=0.8, label="battery P_B"
        )
        d.axhline(0.0, color="black", lw=0.4)
        d.set_xlabel(f"time in the first lap [s]  (lap = {o.cycle.duration_s:g} s)")
        self.twin.plot(t, s["soc"] * 100.0, color="black", lw=1.0)
        for ax in [*self.axs, self.twin]:
            ax.autoscale_view()
        for ax in self.axs:
            ax.set_xlim(t0, float(t[-1]))
        return _svg(self.fig)


def fig_time_series(
    sr: ScenarioResult, o: RunOutcome, canvas: _TimeSeriesCanvas | None = None
) -> ReportFigure:
    """Speed, shaft force, powers, battery power and SOC of a run's first lap.

    ``canvas``: a frame to draw on (shared by the cycles of one report); a new one if None.
    """
    svg = (canvas or _TimeSeriesCanvas()).draw(sr, o)
    paper = PAPER_TIME_FIGS.get(o.cycle.name) if _is_paper(sr) else None
    what = (
        f"; evsim's version of the paper's {paper}"
        if paper
        else "; the paper shows these curves for NEDC and IDC only (Fig. 12-17)"
        if _is_paper(sr)
        else ""
    )
    return ReportFigure(
        f"ts-{slug(o.id)}",
        "figures",
        f"{o.spec.name or o.id}: speed, shaft force, powers, battery power and SOC (first lap)",
        f"First lap: {o.cycle.name}, {o.cycle.duration_s:g} s, {o.cycle.distance_m / 1000:.2f} km, "
        f"{o.result.laps:.2f} laps in the whole run{what}.{_more_runs(sr, o)}",
        svg,
    )


def _more_runs(sr: ScenarioResult, o: RunOutcome) -> str:
    """On the last time-series figure drawn, the cycle runs left without one."""
    runs = _cycle_runs(sr)
    if len(runs) <= MAX_RUN_FIGURES or o is not runs[MAX_RUN_FIGURES - 1]:
        return ""
    return (
        f" The report draws these curves for the first {MAX_RUN_FIGURES} of the "
        f"{len(runs)} cycle runs; the other {len(runs) - MAX_RUN_FIGURES} are in the tables, "
        "the SOC figure, the Parquet time series and the recording."
    )


def fig_soc(sr: ScenarioResult) -> ReportFigure | None:
    runs = [o for o in sr.runs if _has_series(o)]
    if not runs:
        return None
    n_leg = math.ceil((len(runs) + 2) / 4)
    fig = _new_figure(3.4 + 0.15 * n_leg, "soc", top=0.08, bottom=0.5 + 0.15 * n_leg)
    ax = fig.add_subplot()
    thr: set[float] = set()
    any_ref = False
    for o in runs:
        s = _series(o)
        col = run_colour(sr, o)
        x = np.concatenate(([0.0], s["distance_m"] / 1000.0))
        y = np.concatenate(([o.vehicle.battery.initial_soc], s["soc"])) * 100.0
        _line(ax, x, y, color=col, lw=1.1, label=_run_label(o))
        ref = (o.spec.reference or {}).get("range_km") or {}
        for th in o.result.thresholds:
            thr.add(th.soc)
            if th.distance_m is not None:
                ax.plot(th.distance_m / 1000.0, th.soc * 100.0, marker="o", ms=3.5, color=col)
            r = ref.get(th.label)
            if r is not None:
                any_ref = True
                ax.plot(float(r), th.soc * 100.0, marker="x", ms=6, mew=1.4, color=col)
    for v in sorted(thr):
        ax.axhline(v * 100.0, color="black", lw=0.5, ls=":")
    ax.plot([], [], ls="none", marker="o", ms=3.5, color="black", label="evsim range")
    if any_ref:  # a legend entry only for what is drawn
        ax.plot(
            [],
            [],
            ls="none",
            marker="x",
            ms=6,
            mew=1.4,
            color="black",
            label="paper's range" if _is_paper(sr) else "reference range",
        )
    ax.set_xlabel("distance [km]")
    ax.set_ylabel("state of charge SOC [%]")
    ax.set_ylim(-2, 102)
    ax.set_xlim(left=0)
    fig.legend(*_legend_entries(ax), loc="lower center", ncols=4, bbox_to_anchor=(0.5, 0.0))
    return ReportFigure(
        "soc-full",
        "figures",
        "State of charge over the whole run, every run",
        "SOC against distance over each full run (repeated laps until the last SOC threshold). "
        "Dots: where evsim crosses each threshold (its range)"
        + (
            "; crosses: the reference's range at the same threshold"
            + (" (Table II)" if _is_paper(sr) else "")
            if any_ref
            else ""
        )
        + f". Lines drawn with at most {MAX_POINTS} points (min/max decimation).",
        _svg(fig),
    )


def _variant_pair(sr: ScenarioResult, row: dict[str, Any]) -> tuple[RunOutcome, RunOutcome] | None:
    after = next((o for o in sr.variation_runs if o.id == row["variant_run"]), None)
    if after is None:
        return None
    path, rid = row["parameter"], row["run"]
    before = next(
        (
            o
            for o in sr.variation_runs
            if o.variant_of == rid and o.label == f"{path} = {row['from']:g}"
        ),
        None,
    )
    if before is None:
        before = sr.outcome(rid)
    if before.result.series is None or after.result.series is None:
        return None
    return before, after


def fig_gear_ratio(sr: ScenarioResult) -> ReportFigure | None:
    rows = [v for v in sr.variations if v["parameter"] == "drivetrain.gear_ratio"]
    pairs = [(v, p) for v in rows if (p := _variant_pair(sr, v)) is not None]
    if not pairs:
        return None
    ncol = len(pairs)
    fig = _new_figure(5.4, "gear", top=0.25, bottom=0.45, hspace=0.42, wspace=0.16)
    axs = fig.subplots(2, ncol, squeeze=False, height_ratios=[1.0, 1.25])
    t_lim = sr.vehicle.motor.torque_max_nm
    n_lim = sr.vehicle.motor.speed_max_rpm
    for _v, (b, a) in pairs:
        for o in (b, a):
            s = _first_lap(o)
            t_lim = max(t_lim, float(np.max(np.abs(s["motor_torque_nm"]))))
            n_lim = max(n_lim, float(np.max(s["motor_speed_rpm"])))
    t_lim = math.ceil(t_lim * 1.08 / 5.0) * 5.0
    n_lim = math.ceil(n_lim * 1.03 / 500.0) * 500.0
    for j, (v, (b, a)) in enumerate(pairs):
        top, bot = axs[0][j], axs[1][j]
        for o, val, col in ((b, v["from"], PALETTE[0]), (a, v["to"], PALETTE[1])):
            s = _series(o)
            x = np.concatenate(([0.0], s["distance_m"] / 1000.0))
            y = np.concatenate(([o.vehicle.battery.initial_soc], s["soc"])) * 100.0
            r80 = o.result.range_km.get("80")
            lab = f"i = {val:g}" + (f": {r80:.2f} km at 80 %" if r80 is not None else "")
            _line(top, x, y, color=col, lw=1.1, label=lab)
            f = _first_lap(o)
            moving = (f["mode"] != MODE_NAMES.index("standstill")) & (
                np.abs(f["motor_torque_nm"]) > 0
            )
            n, t = _unique_points(f["motor_speed_rpm"][moving], f["motor_torque_nm"][moving])
            bot.plot(
                n,
                t,
                ls="none",
                marker="o",
                ms=1.8,
                mew=0,
                alpha=0.6,
                color=col,
                label=f"i = {val:g}",
            )
        top.set_title(
            mpl_text(b.spec.name if b.variant_of is None else b.variant_of, MAX_LABEL), loc="left"
        )
        top.set_xlabel("distance [km]")
        top.set_ylabel("SOC [%]")
        top.set_ylim(-2, 102)
        top.set_xlim(left=0)
        top.legend(loc="upper right")
        _draw_map(bot, sr, t_lim, n_lim, filled=False)
        if j > 0:
            bot.set_ylabel("")
            top.set_ylabel("")
    cyc = [sr.outcome(v["run"]).cycle.name for v, _ in pairs]
    paper = [PAPER_GEAR_FIGS[c] for c in cyc if c in PAPER_GEAR_FIGS] if _is_paper(sr) else []
    return ReportFigure(
        "gear-ratio",
        "figures",
        "Effect of the gear ratio on SOC and on the motor's operating points",
        "Top: SOC against distance over the whole run for each gear ratio. Bottom: motor operating "
        "points of the first lap on the efficiency contours, in the same colours (same map, same "
        "envelope; the higher ratio moves the points to higher speed and lower torque)."
        + (f" The paper's {' and '.join(paper)}." if paper else ""),
        _svg(fig),
    )


def fig_energy(sr: ScenarioResult) -> ReportFigure | None:
    runs = [o for o in sr.runs if o.result.distance_m > 0]
    if not runs:
        return None
    km = [o.result.distance_m / 1000.0 for o in runs]
    per_km = {
        k: np.array([o.result.totals_j[k] / 3600.0 / d for o, d in zip(runs, km, strict=True)])
        for k in ENERGY_KINDS
    }
    total = np.sum(list(per_km.values()), axis=0)
    rec = np.array([o.result.recovered_j / 3600.0 / d for o, d in zip(runs, km, strict=True)])
    shown = [k for k in ENERGY_KINDS if np.max(np.abs(per_km[k])) > 1e-3 * np.max(np.abs(total))]
    names = [_run_label(o) for o in runs]
    n_leg = math.ceil((len(shown) + 1) / 4)
    fig = _new_figure(
        0.55 + 0.3 * len(runs) + 0.5 + 0.17 * n_leg,
        "energy",
        left=_label_width_in(names),
        right=0.2,
        top=0.08,
        bottom=0.5 + 0.17 * n_leg,
    )
    ax = fig.add_subplot()
    y = np.arange(len(runs))[::-1]
    pos = np.zeros(len(runs))
    neg = np.zeros(len(runs))
    for k in shown:
        val = per_km[k]
        left = np.where(val >= 0, pos, neg + val)
        ax.barh(
            y,
            np.abs(val),
            left=left,
            height=0.62,
            color=ENERGY_COLOURS[k],
            edgecolor="white",
            linewidth=0.4,
            label=ENERGY_LABELS[k],
        )
        pos = pos + np.where(val >= 0, val, 0.0)
        neg = neg + np.where(val < 0, val, 0.0)
    if np.any(rec > 0):
        ax.barh(
            y,
            -rec,
            left=neg,
            height=0.62,
            color="white",
            edgecolor=PALETTE[2],
            hatch="////",
            linewidth=0.6,
            label="recovered by recuperation (already netted)",
        )
    for yi, p, tot in zip(y, pos, total, strict=True):
        ax.text(p + 1.0, yi, f"{tot:.1f}", va="center", fontsize=7)
    ax.axvline(0.0, color="black", lw=0.6)
    ax.set_yticks(y, names)
    ax.set_xlabel(
        "energy from the cells per km [Wh/km]   (right of 0: where it goes; left: recovered)"
    )
    ax.set_xlim(right=float(np.max(pos)) * 1.08 + 2.0)
    ax.grid(axis="y", visible=False)
    fig.legend(
        *ax.get_legend_handles_labels(),
        loc="lower center",
        ncols=4,
        fontsize=6.8,
        bbox_to_anchor=(0.5, 0.0),
    )
    return ReportFigure(
        "energy-split",
        "figures",
        "Where the energy goes, per run",
        "Energy drawn from the cells per km over each full run, split by where it ends up "
        "(the engine's energy balance; numbers: the total). The hatched bar left of zero is the "
        "energy recuperation fed into the motor at its shaft (before the motor's and the pack's "
        "losses), already netted out of the stack on the right.",
        _svg(fig),
    )


def fig_table3(sr: ScenarioResult) -> ReportFigure | None:
    rows = [v for v in sr.variations if v["change_pct"] is not None]
    if not rows:
        return None
    # two lines per row (what changed; on which run) so that no label is cut
    labels = [
        mpl_text(f"{v['label']}: {v['from']:g} -> {v['to']:g}", MAX_LABEL)
        + "\n"
        + mpl_text(sr.outcome(v["run"]).spec.name or v["run"], MAX_LABEL)
        for v in rows
    ]
    lines = [ln for lab in labels for ln in lab.split("\n")]
    fig = _new_figure(
        0.95 + 0.36 * len(rows),
        "table3",
        left=_label_width_in(lines),
        right=0.2,
        top=0.08,
        bottom=0.75,
    )
    ax = fig.add_subplot()
    y = np.arange(len(rows))[::-1].astype(float)
    ev = np.array([v["change_pct"] for v in rows], float)
    pa = np.array(
        [np.nan if v["reference_change_pct"] is None else v["reference_change_pct"] for v in rows],
        float,
    )
    ax.barh(y + 0.18, ev, height=0.34, color=PALETTE[0], label="evsim")
    if np.any(np.isfinite(pa)):
        ax.barh(
            y - 0.18,
            np.nan_to_num(pa),
            height=0.34,
            color=PALETTE[4],
            label="paper" if _is_paper(sr) else "reference",
        )
    ax.axvline(0.0, color="black", lw=0.6)
    ax.set_yticks(y, labels)
    ax.set_xlabel("change of range at 80 % [%]")
    ax.grid(axis="y", visible=False)
    fig.legend(loc="lower center", ncols=2, bbox_to_anchor=(0.5, 0.0))
    return ReportFigure(
        "table3",
        "figures",
        "Table III at a glance: range change for one parameter changed"
        if _is_paper(sr)
        else "Range change for one parameter changed",
        "Relative change of the 80 % range when one parameter changes"
        + (
            ", evsim beside the paper."
            if _is_paper(sr) and np.any(np.isfinite(pa))
            else ", evsim beside the reference."
            if np.any(np.isfinite(pa))
            else "."
        ),
        _svg(fig),
    )


# --------------------------------------------------------------------------- studies


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x) if math.isfinite(float(x)) else None


def fig_tornado(name: str, key: str, items: Sequence[dict[str, Any]]) -> ReportFigure | None:
    """A study's tornado: each parameter's range at its low and high value around the base
    range, one panel per run, largest swing at the top (a sweep study's ``"tornado"`` rows:
    ``run``, ``parameter``, ``low``, ``high``, ``range_at_low_km``, ``range_at_high_km``,
    ``base_range_km``, ``swing_km``, ``threshold``); or bars of ``elasticity`` per
    ``parameter`` for a summary of that shape. None when nothing has a value.

    The report drew only the second shape, which evsim's own studies do not make: an oat,
    grid or random study had no tornado chart at all.
    """
    swings = [
        it
        for it in items
        if isinstance(it, dict)
        and any(
            _num(it.get(f"swing_{u}")) is not None and _num(it.get(base)) is not None
            for u, base in (("km", "base_range_km"), ("wh_per_km", "base_energy_wh_per_km"))
        )
    ]
    if swings:
        return _fig_range_tornado(name, key, swings)
    good = [
        (str(it.get("parameter")), e)
        for it in items
        if isinstance(it, dict) and (e := _num(it.get("elasticity"))) is not None
    ]
    if not good:
        return None
    good.sort(key=lambda p: abs(p[1]))
    names = [mpl_text(p, MAX_LABEL) for p, _ in good]
    fig = _new_figure(
        0.75 + 0.27 * len(good), f"tornado-{key}", left=_label_width_in(names), right=0.2, top=0.08
    )
    ax = fig.add_subplot()
    vals = np.array([e for _, e in good])
    ax.barh(
        np.arange(len(good)), vals, color=np.where(vals >= 0, PALETTE[0], PALETTE[1]), height=0.6
    )
    ax.set_yticks(np.arange(len(good)), names)
    ax.axvline(0.0, color="black", lw=0.6)
    ax.set_xlabel("elasticity of range to the parameter [% per %]")
    ax.grid(axis="y", visible=False)
    return ReportFigure(
        f"tornado-{key}",
        "studies",
        f"{name}: tornado chart",
        "Elasticity of the range to each parameter (relative change of range per relative change "
        "of the parameter), largest at the top; blue: more of the parameter gives more range.",
        _svg(fig),
    )


def _fig_range_tornado(name: str, key: str, rows: Sequence[dict[str, Any]]) -> ReportFigure:
    """:func:`fig_tornado` of a sweep study's rows: a panel per run."""
    runs = list(dict.fromkeys(str(r["run"]) for r in rows))

    def swing(r: dict[str, Any]) -> float:
        return abs(float(r.get("swing_km", r.get("swing_wh_per_km")) or 0.0))

    by_run = {rid: sorted((r for r in rows if str(r["run"]) == rid), key=swing) for rid in runs}
    labels = [mpl_text(str(r["parameter"]), MAX_LABEL) for rs in by_run.values() for r in rs]
    n = sum(len(rs) for rs in by_run.values())
    fig = _new_figure(
        0.55 * len(runs) + 0.27 * n + 0.3,
        f"tornado-{key}",
        left=_label_width_in(labels),
        right=0.2,
        top=0.25,
        hspace=0.45,
    )
    axes = fig.subplots(
        len(runs), 1, squeeze=False, gridspec_kw={"height_ratios": [len(by_run[r]) for r in runs]}
    )[:, 0]
    for ax, rid in zip(axes, runs, strict=True):
        rs = by_run[rid]
        energy = "swing_wh_per_km" in rs[0]  # a run without a range: its energy per km
        pre = "energy" if energy else "range"
        unit = "wh_per_km" if energy else "km"
        base = float(rs[0][f"base_{pre}_{unit}"])
        y = np.arange(len(rs))
        for side, colour, what, dy in (
            (f"{pre}_at_low_{unit}", PALETTE[1], "at the parameter's low value", 0.17),
            (f"{pre}_at_high_{unit}", PALETTE[0], "at its high value", -0.17),
        ):
            # side by side: both ends on one side of the base stay visible
            vals = np.array([float(r[side]) for r in rs])
            ax.barh(y + dy, vals - base, left=base, color=colour, height=0.34, label=what)
        ax.set_yticks(y, [mpl_text(str(r["parameter"]), MAX_LABEL) for r in rs])
        ax.axvline(base, color="black", lw=0.6)
        title = (
            f"{rid}: energy at the terminals [Wh/km] (no range), base {base:.1f} Wh/km"
            if energy
            else f"{rid}: range {rs[0]['threshold']} % [km], base {base:.1f} km"
        )
        ax.set_title(mpl_text(title, MAX_LABEL), fontsize=8, loc="left")
        ax.grid(axis="y", visible=False)
    axes[0].legend(loc="lower right", fontsize=7)
    return ReportFigure(
        f"tornado-{key}",
        "studies",
        f"{name}: tornado chart",
        "Range of each run at each parameter's low and high value (the study's values, or "
        "its distribution's 5 % and 95 % quantiles), from the base range (black line); the "
        "largest swing at the top. A run that reports no range (a logged trip, a stop "
        "before its threshold) is shown by its energy per km at the terminals.",
        _svg(fig),
    )


def _range_value(d: dict[str, Any]) -> tuple[str, float] | None:
    for k, v in d.items():
        if not k.startswith("range"):
            continue
        if (x := _num(v)) is not None:
            return k, x
        if isinstance(v, dict):
            for lab in ("80", "100"):
                if (x := _num(v.get(lab))) is not None:
                    return f"{k} at {lab} %", x
    return None


def range_table(summary: dict[str, Any]) -> tuple[str, list[dict[str, Any]]] | None:
    """The list of variants in a study summary that can be drawn as range vs parameter.

    A list of dicts (under any key) whose items give a parameter value
    (``value`` / ``parameter_value`` / ``to``) and a range (a ``range*`` number,
    or a ``range*`` dict with ``"80"``/``"100"``).
    """
    for key, val in summary.items():
        if key == "tornado" or not isinstance(val, list) or len(val) < 2:
            continue
        if all(isinstance(it, dict) for it in val):
            ok = [
                it
                for it in val
                if any(_num(it.get(k)) is not None for k in ("value", "parameter_value", "to"))
                and _range_value(it) is not None
            ]
            if len(ok) >= 2:
                return key, ok
    return None


def fig_range_vs_parameter(
    name: str, key: str, items: list[dict[str, Any]], default_param: str
) -> ReportFigure:
    groups: dict[tuple[str, str], list[tuple[float, float]]] = {}
    ylab = "range [km]"
    for it in items:
        xv = next(
            x for k in ("value", "parameter_value", "to") if (x := _num(it.get(k))) is not None
        )
        rv = _range_value(it)
        if rv is None:  # range_table() keeps only items with a range
            raise ValueError(f"study {name!r}: a variant without a range: {it}")
        ylab = f"{rv[0].replace('_km', '')} [km]"
        g = (str(it.get("parameter", default_param)), str(it.get("run", it.get("cycle", ""))))
        groups.setdefault(g, []).append((xv, rv[1]))
    params = sorted({p for p, _ in groups})
    nrow = math.ceil(len(params) / 2)
    fig = _new_figure(2.4 * nrow + 0.1, f"rvp-{key}", top=0.1, hspace=0.45, wspace=0.3)
    axs = fig.subplots(nrow, min(2, len(params)), squeeze=False)
    for i, p in enumerate(params):
        ax = axs[i // 2][i % 2]
        for k, ((pp, run), xy) in enumerate(sorted(groups.items())):
            if pp != p:
                continue
            xy.sort()
            xs, ys = zip(*xy, strict=True)
            ax.plot(
                xs, ys, marker="o", ms=3, color=PALETTE[k % len(PALETTE)], label=mpl_text(run or p)
            )
        ax.set_xlabel(mpl_text(p))
        ax.set_ylabel(mpl_text(ylab))
        if any(run for (pp, run) in groups if pp == p):
            ax.legend()
    for j in range(len(params), axs.size):
        axs.flat[j].set_visible(False)
    return ReportFigure(
        f"rvp-{key}",
        "studies",
        f"{name}: range against the varied parameter",
        "Range of each variant against the value of the parameter varied.",
        _svg(fig),
    )


def study_figures(name: str, key: str, summary: dict[str, Any]) -> list[ReportFigure]:
    out: list[ReportFigure] = []
    tor = summary.get("tornado")
    if isinstance(tor, list) and (f := fig_tornado(name, key, tor)) is not None:
        out.append(f)
    rt = range_table(summary)
    if rt is not None:
        out.append(
            fig_range_vs_parameter(
                name, f"{key}-{slug(rt[0])}", rt[1], str(summary.get("parameter", ""))
            )
        )
    return out


# --------------------------------------------------------------------------- all of them

# --------------------------------------------------------------------------- validation (logged trips)

#: Half-width of the parity plot's band [%]: simulated within +-4 % of measured energy.
VALIDATION_BAND_PCT = 4.0
#: Colours of the two sides in the trip traces.
SIMULATED_COLOUR = PALETTE[0]
MEASURED_COLOUR = PALETTE[1]
#: Marker colour per season (None: not known).
SEASON_COLOURS = {"summer": "#E69F00", "winter": "#56B4E9", None: "#555555"}
#: Marker per HVAC mode of the run.
HVAC_MARKERS = {"measured": "o", "model": "s", "none": "^"}


@dataclass(frozen=True)
class TripRow:
    """A run of a logged trip against its log, as ``results.json`` gives it."""

    outcome: RunOutcome
    run: str  #: the run's name (or id)
    trip: str  #: the trip (the cycle's name)
    season: str | None  #: from the trip set's index, when it says
    hvac: str  #: the HVAC load of the run: measured, model or none
    distance_km: float | None  #: measured distance
    energy_measured_wh: float | None
    energy_simulated_wh: float
    deviation_pct: float | None  #: simulated against measured energy
    soc_end_measured: float | None
    soc_end_simulated: float | None
    #: whether the end SOCs compare like for like (results.json's deviation_pct.soc_end):
    #: not for a run that repeated the log, nor one whose start SOC the scenario set
    soc_rated: bool = True

    @property
    def soc_end_diff_pts(self) -> float | None:
        """Simulated minus measured end SOC [SOC points, %]; None where not like for like."""
        if not self.soc_rated or self.soc_end_measured is None or self.soc_end_simulated is None:
            return None
        return (self.soc_end_simulated - self.soc_end_measured) * 100.0


def trip_season(o: RunOutcome) -> str | None:
    """The season of a logged trip, where its set's index (``trips.csv``, column
    ``season``) says: beside the trip file, or one folder up
    (:func:`evsim.inputs.trip_notes.trip_notes`). None when unknown.

    For the bundled sets the index is ``cycles/measured/<set>/trips.csv``
    (``tum_i3``: ``TripA*`` summer, ``TripB*`` winter). An index that cannot
    be read gives no season: a run that read its notes has already failed on
    it, and one told ``loads.trip_notes = 'ignore'`` is not held to it.
    """
    try:
        notes = trip_notes(o.cycle.source)
    except CycleError:
        return None
    return (notes.season or None) if notes is not None else None


def trip_labels(outcomes: Sequence[RunOutcome]) -> dict[str, str]:
    """Each logged trip's label by its source: its name (the file's stem), or, where two
    different files share one (a logger writing log.csv into dated folders), the name
    with as many of its folders as tell them apart ("day1/log", "day2/log")."""
    sources: dict[str, list[str]] = {}
    for o in outcomes:
        names = sources.setdefault(o.cycle.name, [])
        if str(o.cycle.source) not in names:
            names.append(str(o.cycle.source))
    out: dict[str, str] = {}
    for name, srcs in sources.items():
        if len(srcs) == 1:
            out[srcs[0]] = name
            continue
        parts = [Path(s).with_suffix("").parts for s in srcs]
        depth = next(
            (
                k
                for k in range(1, max(map(len, parts)) + 1)
                if len({p[-k:] for p in parts}) == len(parts)
            ),
            max(map(len, parts)),
        )
        for src, p in zip(srcs, parts, strict=True):
            out[src] = "/".join(p[-depth:])
    return out


def validation_rows(sr: ScenarioResult) -> list[TripRow]:
    """One row per run of a logged trip (``measured`` in results.json), in run order."""
    rows = []
    logged = [o for o in sr.runs if o.cycle.measured is not None]
    labels = trip_labels(logged)
    for o in sr.runs:
        if o.cycle.measured is None:
            continue
        s = o.summary()
        meas, sim, dev = s["measured"], s["simulated"], s["deviation_pct"]
        rows.append(
            TripRow(
                outcome=o,
                run=o.spec.name or o.id,
                trip=labels[str(o.cycle.source)],
                season=trip_season(o),
                hvac=str(sim["hvac"]),
                distance_km=meas["distance_km"],
                energy_measured_wh=meas["energy_wh"],
                energy_simulated_wh=sim["energy_wh"],
                deviation_pct=dev["energy_wh"],
                soc_end_measured=meas["soc_end"],
                soc_end_simulated=sim["soc_end"],
                soc_rated=dev["soc_end"] is not None,
            )
        )
    return rows


def worst_trip(rows: Sequence[TripRow]) -> TripRow | None:
    """The row with the largest |energy deviation| (the first of equals); None if none has one."""
    rated = [r for r in rows if r.deviation_pct is not None]
    return max(rated, key=lambda r: abs(r.deviation_pct or 0.0)) if rated else None


def _hvac_label(mode: str) -> str:
    return {"measured": "measured HVAC", "model": "HVAC model", "none": "no HVAC"}.get(
        mode, f"HVAC {mode}"
    )


def _framed_legend(target: Any, *args: Any, **kw: Any) -> Any:
    """A legend with a white frame (the report's other legends go without)."""
    leg = target.legend(*args, frameon=True, fancybox=False, framealpha=0.95, **kw)
    leg.get_frame().set_edgecolor("#999999")
    leg.get_frame().set_linewidth(0.5)
    return leg


def _marker_entries(ax: Axes) -> tuple[list[Any], list[str]]:
    """Legend entries whose markers show their face colour (the season), not the line colour."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    out = [
        Line2D(
            [],
            [],
            ls="none",
            marker=h.get_marker(),
            ms=5.0,
            mfc=h.get_markerfacecolor(),
            mec=h.get_markeredgecolor(),
            mew=h.get_markeredgewidth(),
        )
        if isinstance(h, Line2D) and h.get_linestyle() in ("None", "none", "")
        else h
        for h in handles
    ]
    return out, labels


def fig_validation_parity(rows: Sequence[TripRow]) -> ReportFigure | None:
    """Simulated against measured pack energy, one point per trip run, 1:1 line and +-4 % band."""
    # like for like only: a run that repeated its log has no deviation (and no point)
    pts = [r for r in rows if r.energy_measured_wh is not None and r.deviation_pct is not None]
    if not pts:
        return None
    x = np.array([r.energy_measured_wh for r in pts], dtype=float) / 1000.0
    y = np.array([r.energy_simulated_wh for r in pts], dtype=float) / 1000.0
    hi = float(max(x.max(), y.max(), 0.0)) * 1.08 or 1.0
    lo = min(0.0, float(min(x.min(), y.min())) * 1.08)
    fig = _new_figure(3.7, "val-parity", left=2.0, right=1.9, top=0.1, bottom=0.45)
    ax = fig.add_subplot()
    line = np.array([lo, hi])
    band = VALIDATION_BAND_PCT / 100.0
    ax.fill_between(
        line,
        line * (1 - band),
        line * (1 + band),
        color="#cccccc",
        alpha=0.45,
        lw=0,
        label=f"\u00b1{VALIDATION_BAND_PCT:g} %",
    )
    ax.plot(line, line, color="black", lw=0.8, label="1:1 (simulated = measured)")
    seen: set[tuple[str | None, str]] = set()
    for r, xi, yi in zip(pts, x, y, strict=True):
        k = (r.season, r.hvac)
        label = None
        if k not in seen:
            seen.add(k)
            label = ", ".join(s for s in (r.season, _hvac_label(r.hvac)) if s)
        ax.plot(
            xi,
            yi,
            ls="none",
            marker=HVAC_MARKERS.get(r.hvac, "D"),
            ms=5.0,
            mfc=SEASON_COLOURS.get(r.season, SEASON_COLOURS[None]),
            mec="black",
            mew=0.5,
            label=label,
        )
    w = worst_trip(pts)
    if w is not None and w.energy_measured_wh is not None:
        ax.annotate(
            mpl_text(f"{w.trip} ({w.deviation_pct:+.1f} %)", MAX_LABEL),
            (w.energy_measured_wh / 1000.0, w.energy_simulated_wh / 1000.0),
            xytext=(6, -10),
            textcoords="offset points",
            fontsize=6.8,
        )
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("measured pack energy [kWh]")
    ax.set_ylabel("simulated pack energy [kWh]")
    _framed_legend(ax, *_marker_entries(ax), loc="upper left")
    return ReportFigure(
        "val-parity",
        "validation",
        "Simulated against measured pack energy, every logged trip",
        "Energy at the battery terminals over each trip (discharge positive): the log's "
        "integral of U I against the simulation's. Points on the black line agree; the grey band "
        f"is \u00b1{VALIDATION_BAND_PCT:g} % of the measured energy. Colour: season (where the "
        "trip set's index says); marker: the run's HVAC load. The worst trip is labelled.",
        _svg(fig),
    )


def summary_groups(rows: Sequence[TripRow]) -> list[tuple[str, list[TripRow], bool]]:
    """The groups the validation summarises: ``(label, rows, is_total)``.

    Per HVAC mode (when the runs differ in it) all trips, then each season
    apart when the trips span more than one (a trip whose season is unknown
    goes to ``season unknown``); without seasons no split.
    """
    modes = list(dict.fromkeys(r.hvac for r in rows))
    out: list[tuple[str, list[TripRow], bool]] = []
    for m in modes:
        rs = [r for r in rows if r.hvac == m]
        prefix = f"{_hvac_label(m)}, " if len(modes) > 1 else ""
        out.append((f"{prefix}all trips", rs, True))
        seasons = list(dict.fromkeys(r.season for r in rs))
        if len(seasons) > 1:
            for se in seasons:
                label = f"{prefix}{se or 'season unknown'}"
                out.append((label, [r for r in rs if r.season == se], False))
    return out


def fig_validation_errors(rows: Sequence[TripRow]) -> ReportFigure | None:
    """The per-trip energy deviations as a strip, one row per group, with each group's mean."""
    rated = [r for r in rows if r.deviation_pct is not None]
    if not rated:
        return None
    every = summary_groups(rated)
    parts = [(g, rs) for g, rs, total in every if not total]
    groups = parts or [(g, rs) for g, rs, _ in every]  # by season where known
    labels = [mpl_text(g, MAX_LABEL) for g, _ in groups]
    n = len(groups)
    fig = _new_figure(
        1.15 + 0.42 * n, "val-errors", left=_label_width_in(labels), top=0.1, bottom=0.7
    )
    ax = fig.add_subplot()
    ax.axvspan(
        -VALIDATION_BAND_PCT,
        VALIDATION_BAND_PCT,
        color="#cccccc",
        alpha=0.45,
        lw=0,
        label=f"\u00b1{VALIDATION_BAND_PCT:g} %",
    )
    ax.axvline(0.0, color="black", lw=0.8)
    first = True
    for i, (_, rs) in enumerate(groups):
        d = np.array([r.deviation_pct for r in rs], dtype=float)
        # a deterministic spread: points of one row alternate above and below its line
        k = np.arange(len(d))
        dy = np.where(k % 2 == 0, 1, -1) * ((k + 1) // 2) * 0.06
        yy = n - 1 - i + np.clip(dy, -0.3, 0.3)
        colours = [SEASON_COLOURS.get(r.season, SEASON_COLOURS[None]) for r in rs]
        ax.scatter(d, yy, s=16, c=colours, edgecolors="black", linewidths=0.5, zorder=3)
        ax.plot(
            [d.mean()] * 2,
            [n - 1 - i - 0.35, n - 1 - i + 0.35],
            color="black",
            lw=1.6,
            label="mean" if first else None,
        )
        first = False
    for season in dict.fromkeys(r.season for r in rated):
        ax.scatter(
            [],
            [],
            s=16,
            c=SEASON_COLOURS.get(season, SEASON_COLOURS[None]),
            edgecolors="black",
            linewidths=0.5,
            label=f"trip, {season}" if season else "trip",
        )
    lim = max(
        float(np.max(np.abs([r.deviation_pct for r in rated]))) * 1.1, 2 * VALIDATION_BAND_PCT
    )
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_yticks(range(n), labels[::-1])
    ax.grid(axis="y", visible=False)
    ax.set_xlabel("simulated against measured pack energy [%]")
    _framed_legend(
        fig, *_legend_entries(ax), loc="lower center", ncols=4, bbox_to_anchor=(0.5, 0.0)
    )
    return ReportFigure(
        "val-errors",
        "validation",
        "The energy deviation of every trip",
        "Simulated against measured pack energy per trip [%], grouped as in the summary table "
        f"(season where known, HVAC load when the runs differ in it); bars: group means; grey: "
        f"\u00b1{VALIDATION_BAND_PCT:g} %.",
        _svg(fig),
    )


def fig_validation_worst(row: TripRow) -> ReportFigure:
    """Battery power and SOC of one trip, measured and simulated, over the whole trip."""
    o = row.outcome
    log = o.cycle.measured
    if log is None:
        raise ValueError(f"run {o.id!r} has no measured log")
    s = _series(o)
    t = s["time_s"]
    t0 = float(t[0] - s["dt_s"][0])
    fig = _new_figure(4.0, f"val-worst-{o.id}", top=0.1, bottom=0.45, hspace=0.12)
    a, b = fig.subplots(2, 1, sharex=True)
    _flow(
        a, t, s["battery_power_w"] / 1000.0, t0, color=SIMULATED_COLOUR, lw=0.8, label="simulated"
    )
    lt = log.time_s
    if "battery_power_mean_w" in log.columns:
        p = log.columns["battery_power_mean_w"]
        ok = np.isfinite(p)
        # the mean over [t, t + 1 s): held from each sample to the next
        xs = np.repeat(lt[ok], 2)[1:]
        ys = np.repeat(p[ok], 2)[:-1]
        _line(a, xs, ys / 1000.0, color=MEASURED_COLOUR, lw=0.8, label="measured")
    elif "battery_voltage_v" in log.columns and "battery_current_a" in log.columns:
        p = log.columns["battery_voltage_v"] * log.columns["battery_current_a"]
        ok = np.isfinite(p)
        _line(a, lt[ok], p[ok] / 1000.0, color=MEASURED_COLOUR, lw=0.8, label="measured")
    a.axhline(0.0, color="black", lw=0.4)
    a.set_ylabel("battery power [kW]")
    b.plot(
        np.concatenate(([t0], t)),
        np.concatenate(([o.vehicle.battery.initial_soc], s["soc"])) * 100.0,
        color=SIMULATED_COLOUR,
        lw=1.0,
        label="simulated",
    )
    if "soc_pct" in log.columns:
        soc = log.columns["soc_pct"]
        ok = np.isfinite(soc)
        _line(b, lt[ok], soc[ok], color=MEASURED_COLOUR, lw=1.0, label="measured")
    b.set_ylabel("SOC [%]")
    b.set_xlabel("time [s]")
    b.set_xlim(min(t0, 0.0), max(float(t[-1]), float(lt[-1])))
    _framed_legend(a, loc="upper right", ncols=2)
    _framed_legend(b, loc="upper right", ncols=2)
    dev = f"{row.deviation_pct:+.1f} %" if row.deviation_pct is not None else "n/a"
    return ReportFigure(
        f"val-worst-{slug(o.id)}",
        "validation",
        f"The worst trip, {row.trip} ({row.run}): battery power and SOC, measured and simulated",
        f"The trip whose simulated pack energy deviates most from the log's ({dev}). Battery "
        "power positive when the pack discharges; the measured power is the log's mean over "
        "each second, held over it; the simulated one is constant within each step. Lines drawn "
        f"with at most {MAX_POINTS} points (min/max decimation).",
        _svg(fig),
    )


def validation_figures(sr: ScenarioResult) -> list[ReportFigure]:
    """The validation section's figures (none when no run has a log)."""
    rows = validation_rows(sr)
    if not rows:
        return []
    out = [f for f in (fig_validation_parity(rows), fig_validation_errors(rows)) if f is not None]
    w = worst_trip(rows)
    if w is not None and _has_series(w.outcome):
        out.append(fig_validation_worst(w))
    return out


def scenario_figures(
    sr: ScenarioResult, timings: dict[str, float] | None = None
) -> list[ReportFigure]:
    """Every figure of the report for ``sr`` (studies' figures come from :func:`study_figures`)."""
    import time

    import matplotlib

    makers: list[tuple[str, Callable[[], ReportFigure | None]]] = [
        ("motor_map", lambda: fig_motor_map(sr)),
    ]
    canvas: list[_TimeSeriesCanvas] = []  # built on first use, under the report's rc

    def time_series(o: RunOutcome) -> ReportFigure:
        if not canvas:
            canvas.append(_TimeSeriesCanvas())
        return fig_time_series(sr, o, canvas[0])

    drawn = _cycle_runs(sr)
    for o in drawn[:MAX_RUN_FIGURES]:
        makers.append((f"ts:{o.id}", lambda o=o: time_series(o)))
    makers += [
        ("soc", lambda: fig_soc(sr)),
        ("gear", lambda: fig_gear_ratio(sr)),
        ("energy", lambda: fig_energy(sr)),
        ("table3", lambda: fig_table3(sr)),
    ]
    out: list[ReportFigure] = []
    with matplotlib.rc_context(_rc()):
        for name, make in makers:
            t = time.perf_counter()
            f = make()
            if timings is not None:
                timings[f"figure:{name}"] = time.perf_counter() - t
            if f is not None:
                out.append(f)
        t = time.perf_counter()
        val = validation_figures(sr)
        if val:  # logged trips only: other reports keep their timings as they were
            out += val
            if timings is not None:
                timings["figure:validation"] = time.perf_counter() - t
    return out


def with_rc(fn: Callable[[], Iterable[ReportFigure]]) -> list[ReportFigure]:
    """Run a figure maker under the report's matplotlib settings."""
    import matplotlib

    with matplotlib.rc_context(_rc()):
        return list(fn())
