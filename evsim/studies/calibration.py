"""Calibration: fit free parameters within bounds to reference results, and say what the data can tell.

The problem
-----------
*Cases* are runs (a vehicle, an input, settings), each optionally with some
parameters set (``{"drivetrain.gear_ratio": 10.5}``: a row of the paper's
Table III). *Targets* are reference values of a case's results: a range at
a SOC threshold or an energy per km. *Free parameters* are parameter paths
with bounds. With model values ``y_i(x)`` and references ``t_i``, the fit
minimises

.. math:: \\tfrac12 \\sum_i \\left(w_i\\, r_i(x)\\right)^2,\\qquad
          r_i = y_i/t_i - 1\\ \\text{(relative)}\\quad\\text{or}\\quad r_i = y_i - t_i

by :func:`scipy.optimize.least_squares` (trust-region reflective, bounds).
Every evaluation of all cases at a set of points is one call of
:func:`evsim.sim.batch.run_batch` per case, so the Jacobian (forward differences,
one point per free parameter) costs one batch per case.

Identifiability
---------------
At the solution, ``J`` (residuals by parameter, in units of each parameter's
bound width, so columns are comparable) gives: its singular values and
condition number (a large condition number: some combination of parameters
hardly changes any residual); the approximate covariance
``s^2 (J^T J)^{-1}`` with ``s^2 = SSR/(m - n)`` and from it standard errors
(none with as many targets as parameters, or fewer: no residual is left)
and the correlation matrix (|corr| near 1: the data cannot tell the two
apart); the least-determined direction (the right singular vector of the
smallest singular value); and parameters that ended on a bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from evsim.errors import InputError
from evsim.inputs.motor_maps import is_map_name
from evsim.inputs.parameters import all_parameter_paths
from evsim.inputs.vehicle import VEHICLE_SPEC, apply_overrides, load_vehicle_data
from evsim.model.components import Vehicle
from evsim.sim.batch import run_batch
from evsim.sim.engine import RunSettings, Trace, threshold_label

Array = NDArray[np.float64]

QUANTITIES = ("range_km", "energy_wh_per_km", "energy_cell_wh_per_km")


@dataclass(frozen=True)
class FreeParameter:
    """A parameter to fit: its path, bounds and start value."""

    path: str
    low: float
    high: float
    initial: float

    def __post_init__(self) -> None:
        if not (self.low < self.high):
            raise InputError(
                "bounds not increasing",
                key=self.path,
                value=(self.low, self.high),
                expected="low < high",
            )
        if not (self.low <= self.initial <= self.high):
            raise InputError(
                "start value outside the bounds",
                key=self.path,
                value=self.initial,
                expected=f"a value in [{self.low:g}, {self.high:g}]",
            )


@dataclass(frozen=True)
class Case:
    """A run to evaluate: vehicle, input, settings, and parameters set for this case only."""

    key: str
    vehicle: Vehicle
    trace: Trace
    settings: RunSettings
    fixed: Mapping[str, float] = field(default_factory=dict)
    label: str = ""


@dataclass(frozen=True)
class Target:
    """A reference value of one case's result.

    ``quantity`` is ``"range_km"`` (with ``threshold``, e.g. ``"80"``),
    ``"energy_wh_per_km"`` (terminals) or ``"energy_cell_wh_per_km"``.
    """

    case: str
    quantity: str
    value: float
    threshold: str | None = None
    weight: float = 1.0
    label: str = ""
    source: str = ""

    @property
    def column(self) -> str:
        if self.quantity == "range_km":
            return f"range_{self.threshold}_km"
        return self.quantity

    @property
    def name(self) -> str:
        what = f"range {self.threshold} %" if self.quantity == "range_km" else self.quantity
        return f"{self.label or self.case}: {what}"


@dataclass
class CalibrationResult:
    """What a fit found. ``residuals`` has one row per target."""

    free: list[FreeParameter]
    values: dict[str, float]
    residuals: pl.DataFrame
    cost_initial: float
    cost: float
    evaluations: int
    success: bool
    message: str
    identifiability: dict[str, Any]
    jacobian: Array
    residual_kind: str

    def summary(self) -> dict[str, Any]:
        return {
            "parameters": [
                {
                    "path": p.path,
                    "initial": p.initial,
                    "fitted": self.values[p.path],
                    "low": p.low,
                    "high": p.high,
                    "at_bound": self.values[p.path] in (p.low, p.high)
                    or p.path in self.identifiability.get("at_bounds", []),
                    "standard_error": self.identifiability["standard_errors"].get(p.path),
                }
                for p in self.free
            ],
            "residual_kind": self.residual_kind,
            "cost_initial": self.cost_initial,
            "cost": self.cost,
            "rms_residual_pct": _rms_pct(self.residuals),
            "max_abs_residual_pct": float(
                np.max(np.abs(self.residuals["residual_pct"].to_numpy()), initial=0.0)
            ),
            "evaluations": self.evaluations,
            "success": self.success,
            "message": self.message,
            "targets": self.residuals.to_dicts(),
            "identifiability": self.identifiability,
        }


def _rms_pct(res: pl.DataFrame) -> float:
    r = res["residual_pct"].to_numpy()
    return float(np.sqrt(np.mean(r * r))) if r.size else 0.0


class Evaluator:
    """Model values of every target at many parameter points: one batch per case."""

    def __init__(
        self,
        cases: Sequence[Case],
        free: Sequence[FreeParameter],
        targets: Sequence[Target],
        *,
        workers: int | None = 1,
        scheduler: Any = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.cases = {c.key: c for c in cases}
        self.free = list(free)
        self.targets = list(targets)
        self.workers = workers
        self.scheduler = scheduler
        self.log = log
        self.points = 0
        for t in self.targets:
            if t.case not in self.cases:
                raise InputError(
                    "target of an unknown case",
                    key=t.name,
                    value=t.case,
                    expected=f"one of {', '.join(self.cases)}",
                )
            if t.quantity not in QUANTITIES:
                raise InputError(
                    "unknown quantity",
                    key=t.name,
                    value=t.quantity,
                    expected=f"one of {', '.join(QUANTITIES)}",
                )
            if t.quantity == "range_km":
                labels = {_label(s) for s in self.cases[t.case].settings.soc_thresholds}
                if t.threshold not in labels:
                    raise InputError(
                        "the case does not stop at that threshold",
                        key=t.name,
                        value=t.threshold,
                        expected=f"one of {', '.join(sorted(labels))}",
                    )
        for c in cases:
            clash = set(c.fixed) & {p.path for p in free}
            if clash:
                raise InputError(
                    "a case sets a free parameter",
                    key=c.key,
                    value=sorted(clash),
                    expected="cases that set only parameters that are not fitted",
                )

    def values(self, x: Array) -> Array:
        """Model values, shape ``(n_points, n_targets)``, for points ``x`` of shape ``(n_points, n_free)``."""

        x = np.atleast_2d(np.asarray(x, dtype=float))
        npt = x.shape[0]
        self.points += npt
        out = np.full((npt, len(self.targets)), np.nan)
        by_case: dict[str, list[int]] = {}
        for i, t in enumerate(self.targets):
            by_case.setdefault(t.case, []).append(i)
        for key, idx in by_case.items():
            c = self.cases[key]
            table: dict[str, Array] = {p.path: x[:, j] for j, p in enumerate(self.free)}
            for path, val in c.fixed.items():
                table[path] = np.full(npt, float(val))
            df = run_batch(
                table,
                c.trace,
                c.settings,
                vehicle=c.vehicle,
                workers=self.workers,
                scheduler=self.scheduler,
                progress=False,
                label=f"calibration {key}",
                bounds=all_parameter_paths(),
            )
            for i in idx:
                col = df[self.targets[i].column].to_numpy()
                out[:, i] = np.asarray(col, dtype=float)
        return out


def _label(soc: float) -> str:

    return threshold_label(soc)


def residual_vector(model: Array, targets: Sequence[Target], kind: str) -> Array:
    ref = np.array([t.value for t in targets])
    w = np.array([t.weight for t in targets])
    r = model / ref - 1.0 if kind == "relative" else model - ref
    # an unreached threshold is a large, finite residual (keeps the solver inside)
    return np.where(np.isfinite(r), r, 10.0) * w


def calibrate(
    cases: Sequence[Case],
    free: Sequence[FreeParameter],
    targets: Sequence[Target],
    *,
    residual: str = "relative",
    workers: int | None = 1,
    scheduler: Any = None,
    max_evaluations: int = 200,
    xtol: float = 1e-6,
    log: Callable[[str], None] | None = None,
    loss: str = "linear",
    loss_scale: float = 1.0,
) -> CalibrationResult:
    """Fit ``free`` to ``targets`` by bounded least squares; see the module docstring.

    ``xtol`` is the solver's step tolerance in bound widths (1e-6: the
    parameters to about a millionth of their range; the cost is then within
    1e-3 of its floor for the paper's problem). ``loss`` and ``loss_scale`` are
    :func:`scipy.optimize.least_squares`' robust loss and its scale (in the
    residuals' units, a fraction for relative residuals): ``"soft_l1"`` weighs a
    target whose residual is well beyond the scale less than its square, so one
    faulty measurement does not pull every parameter (``"linear"``: plain least
    squares, the default).

    Returns a :class:`CalibrationResult`: fitted values, each target's
    residual before and after, the cost, and the identifiability analysis.
    """
    _check_problem(free, targets, residual)
    ev = Evaluator(cases, free, targets, workers=workers, scheduler=scheduler, log=log)
    pb = _ScaledProblem(ev, free, targets, residual)
    u0 = pb.to_unit(np.array([p.initial for p in free]))
    r0 = pb.fun(u0)
    cost0 = 0.5 * float(r0 @ r0)
    say = log or (lambda s: None)
    say(
        f"  calibration: {len(free)} free parameter(s), {len(targets)} target(s), start cost {cost0:.4g}"
    )
    sol = pb.solve(u0, xtol, max_evaluations, loss, loss_scale)
    x = pb.fitted_values(sol.x)
    u_fin = pb.to_unit(x)
    r_fin = pb.fun(u_fin)
    m_fin = pb.model_at(u_fin)[0]
    m_ini = pb.model_at(u0)[0]
    j_u = pb.jac(u_fin)
    ident = identifiability(j_u, x, free, r_fin)
    res_df = _residual_table(targets, m_ini, m_fin)
    cost = 0.5 * float(r_fin @ r_fin)
    say(
        f"  calibration: cost {cost0:.4g} -> {cost:.4g} after {sol.nfev} evaluations "
        f"({ev.points} model points); rms residual {_rms_pct(res_df):.2f} %"
    )
    return CalibrationResult(
        free=list(free),
        values={p.path: float(v) for p, v in zip(free, x, strict=True)},
        residuals=res_df,
        cost_initial=cost0,
        cost=cost,
        evaluations=int(sol.nfev),
        success=bool(sol.success),
        message=str(sol.message),
        identifiability=ident,
        jacobian=j_u,
        residual_kind=residual,
    )


def _check_problem(free: Sequence[FreeParameter], targets: Sequence[Target], residual: str) -> None:
    """Reject a fit with nothing to fit, nothing to fit to, or an unknown residual kind."""
    if not free:
        raise InputError("nothing to fit", key="parameters", expected="at least one free parameter")
    if not targets:
        raise InputError("nothing to fit to", key="targets", expected="at least one target")
    if residual not in ("relative", "absolute"):
        raise InputError(
            "unknown residual kind", key="residual", value=residual, expected="relative or absolute"
        )


class _ScaledProblem:
    """The least-squares problem in ``u = (x - lo)/width`` in [0, 1]: columns of one scale.

    Residuals are cached by point, so the solver's calls of the residuals at
    a point whose Jacobian it has asked for cost nothing.
    """

    #: forward-difference step in u; the model is smooth to round-off (1e-13) at this scale
    h = 1e-6

    def __init__(
        self, ev: Evaluator, free: Sequence[FreeParameter], targets: Sequence[Target], residual: str
    ) -> None:
        self.ev = ev
        self.targets = targets
        self.residual = residual
        self.lo = np.array([p.low for p in free])
        self.hi = np.array([p.high for p in free])
        self.width = self.hi - self.lo
        self.cache: dict[bytes, Array] = {}

    def to_unit(self, x: Array) -> Array:
        """Parameter values [their units] as ``u`` in [0, 1]."""
        return (x - self.lo) / self.width

    def model_at(self, us: Array) -> Array:
        """Model values of every target at each row of ``us``."""
        xs = self.lo + np.atleast_2d(us) * self.width
        return self.ev.values(xs)

    def fun(self, u: Array) -> Array:
        """The weighted residuals at ``u`` (cached)."""
        key = np.asarray(u, dtype=float).tobytes()
        if key not in self.cache:
            self.cache[key] = residual_vector(self.model_at(u)[0], self.targets, self.residual)
        return self.cache[key]

    def jac(self, u: Array) -> Array:
        """Forward-difference Jacobian of the residuals in ``u`` (stepping back at the upper bound).

        All points, ``u`` and one per free parameter, are one evaluation.
        """
        h = self.h
        u = np.asarray(u, dtype=float)
        steps = np.where(u + h <= 1.0, h, -h)
        pts = np.vstack([u, u + np.diag(steps)])
        res = np.array(
            [residual_vector(row, self.targets, self.residual) for row in self.model_at(pts)]
        )
        self.cache[u.tobytes()] = res[0]
        return ((res[1:] - res[0]) / steps[:, None]).T

    def solve(
        self, u0: Array, xtol: float, max_evaluations: int, loss: str = "linear", scale: float = 1.0
    ) -> Any:
        """:func:`scipy.optimize.least_squares` from ``u0`` (trust-region reflective, bounds [0, 1])."""
        from scipy.optimize import least_squares

        return least_squares(
            self.fun,
            u0,
            jac=self.jac,
            bounds=(np.zeros_like(u0), np.ones_like(u0)),
            method="trf",
            x_scale=1.0,
            ftol=1e-10,
            xtol=xtol,
            gtol=1e-10,
            max_nfev=max_evaluations,
            loss=loss,
            f_scale=scale,
        )

    def fitted_values(self, u_sol: Array) -> Array:
        """The solution's parameter values; values the solver left a hair inside a bound snap to it."""
        lo, hi, width = self.lo, self.hi, self.width
        u = np.clip(u_sol, 0.0, 1.0)
        x = lo + u * width
        return np.where(u < 1e-9, lo, np.where(u > 1 - 1e-9, hi, x))


def _residual_table(targets: Sequence[Target], m_ini: Array, m_fin: Array) -> pl.DataFrame:
    """Each target's reference, model values at the start and the fit, and relative residuals [%]."""
    rows = []
    for i, t in enumerate(targets):
        rows.append(
            {
                "target": t.name,
                "case": t.case,
                "quantity": t.quantity,
                "threshold": t.threshold,
                "reference": t.value,
                "initial": float(m_ini[i]),
                "fitted": float(m_fin[i]),
                "residual_initial_pct": float((m_ini[i] / t.value - 1.0) * 100.0),
                "residual_pct": float((m_fin[i] / t.value - 1.0) * 100.0),
                "weight": t.weight,
                "source": t.source,
            }
        )
    return pl.DataFrame(rows)


def identifiability(
    j_u: Array,
    x: Array,
    free: Sequence[FreeParameter],
    residuals: Array,
    *,
    corr_limit: float = 0.95,
) -> dict[str, Any]:
    """What the targets can and cannot tell about the free parameters.

    Parameters
    ----------
    j_u : Jacobian of the (weighted) residuals by the parameters in units of
        their bound widths, shape (m targets, n parameters)
    x : fitted values
    free : the parameters (names, bounds)
    residuals : weighted residuals at the fit
    corr_limit : |correlation| from which two parameters count as not told apart

    Returns
    -------
    A JSON-able dict: ``singular_values``, ``condition_number``,
    ``rank`` (singular values above 1e-8 of the largest), ``standard_errors``
    (by path, in the parameter's unit; None where undetermined),
    ``correlation`` (matrix, by path), ``confounded`` (pairs with
    |corr| >= corr_limit), ``weakest_direction`` (path -> component of the
    least-determined combination), ``insensitive`` (parameters no target
    depends on), ``at_bounds``.
    """
    names = [p.path for p in free]
    width = np.array([p.high - p.low for p in free])
    m, n = j_u.shape
    s = np.linalg.svd(j_u, compute_uv=False) if j_u.size else np.zeros(0)
    _, _, vt = np.linalg.svd(j_u, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    rank = int(np.sum(s > 1e-8 * smax)) if smax > 0 else 0
    cond = float(s[0] / s[-1]) if s.size and s[-1] > 0 else math.inf
    dof = max(m - n, 1)
    s2 = float(residuals @ residuals) / dof
    jtj = j_u.T @ j_u
    col = np.sqrt(np.diag(jtj))
    insensitive = [
        names[i] for i in range(n) if col[i] <= 1e-10 * max(col.max(initial=0.0), 1e-300)
    ]
    se: dict[str, float | None] = {}
    corr = np.full((n, n), np.nan)
    try:
        if rank < n:
            raise np.linalg.LinAlgError
        cov_u = np.linalg.inv(jtj) * s2
        sd_u = np.sqrt(np.clip(np.diag(cov_u), 0.0, None))
        for i in range(n):
            # no residual left to estimate s^2 from (m <= n): no standard error (a probe's
            # one target for one parameter quoted 1.32e4 kg, from s^2 of a fit on a bound)
            se[names[i]] = float(sd_u[i] * width[i]) if m > n else None
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov_u / np.outer(sd_u, sd_u)
    except np.linalg.LinAlgError:
        # rank deficient: correlation from the pseudo-inverse
        cov_u = np.linalg.pinv(jtj) * s2
        sd_u = np.sqrt(np.clip(np.diag(cov_u), 0.0, None))
        for i in range(n):
            se[names[i]] = None
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov_u / np.outer(sd_u, sd_u)
    confounded = []
    for i in range(n):
        for k in range(i + 1, n):
            c = corr[i, k]
            if np.isfinite(c) and abs(c) >= corr_limit:
                confounded.append({"a": names[i], "b": names[k], "correlation": float(c)})
    weakest = {names[i]: float(vt[-1, i]) for i in range(n)} if vt.size else {}
    at_bounds = [
        p.path
        for p, v in zip(free, x, strict=True)
        if math.isclose(v, p.low, rel_tol=0, abs_tol=1e-9 * (p.high - p.low))
        or math.isclose(v, p.high, rel_tol=0, abs_tol=1e-9 * (p.high - p.low))
    ]
    return {
        "singular_values": [float(v) for v in s],
        "condition_number": cond,
        "rank": rank,
        "n_parameters": n,
        "n_targets": m,
        "residual_variance": s2,
        "standard_errors": se,
        "correlation": {
            names[i]: {
                names[k]: (float(corr[i, k]) if np.isfinite(corr[i, k]) else None) for k in range(n)
            }
            for i in range(n)
        },
        "confounded": confounded,
        "weakest_direction": weakest,
        "insensitive": insensitive,
        "at_bounds": at_bounds,
    }


def describe_identifiability(ident: dict[str, Any]) -> list[str]:
    """Plain-language lines about what the data cannot tell apart."""
    lines = [
        f"condition number {ident['condition_number']:.3g}, rank {ident['rank']} of {ident['n_parameters']} "
        f"(singular values {', '.join(f'{v:.3g}' for v in ident['singular_values'])})"
    ]
    if ident["n_targets"] <= ident["n_parameters"]:
        lines.append(
            f"{ident['n_targets']} target(s) for {ident['n_parameters']} parameter(s): no "
            "residual is left to estimate the standard errors from"
        )
    for p in ident["insensitive"]:
        lines.append(f"no target depends on {p}: it is not identifiable from these data")
    for c in ident["confounded"]:
        lines.append(
            f"{c['a']} and {c['b']} are confounded (correlation {c['correlation']:+.3f}): the targets cannot tell them apart"
        )
    w = ident["weakest_direction"]
    if w and ident["condition_number"] > 1e3:
        comb = " ".join(
            f"{v:+.2f} {k}"
            for k, v in sorted(w.items(), key=lambda kv: -abs(kv[1]))
            if abs(v) > 0.1
        )
        lines.append(f"least determined combination (in bound widths): {comb}")
    for p in ident["at_bounds"]:
        lines.append(f"{p} ended on a bound: the data push it further than allowed")
    return lines


# --------------------------------------------------------------------------- the calibrated vehicle file


def vehicle_toml(
    base_file: Path,
    values: Mapping[str, Any],
    *,
    name: str | None = None,
    description: str | None = None,
    header: str = "",
    comments: Mapping[str, str] | None = None,
    sources: Mapping[str, str] | None = None,
    out_dir: Path | None = None,
) -> str:
    """A vehicle file: ``base_file`` with ``values`` set, each key commented with its source.

    A relative motor map path is rewritten relative to ``out_dir`` (the folder
    the file will be written to), so the new file finds the same map.
    """

    data = load_vehicle_data(base_file)
    data = apply_overrides(data, dict(values), file=str(base_file), key_prefix="calibrated")
    if name is not None:
        data["name"] = name
    if description is not None:
        data["description"] = description
    src = dict(data.get("sources") or {})
    src.update(sources or {})
    com = {**src, **(comments or {})}
    mp = data["motor"].get("map")
    # a bundled map's name ("e2o_asm") is no path: it stays a name wherever the file goes
    if mp is not None and not is_map_name(mp) and not Path(mp).is_absolute():
        full = (base_file.parent / mp).resolve()
        if out_dir is not None:
            import os

            data["motor"]["map"] = os.path.relpath(full, out_dir.resolve())
        else:
            data["motor"]["map"] = str(full)
    lines: list[str] = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    lines.append(f"name = {_toml_value(data['name'])}")
    if data.get("description"):
        lines.append(f"description = {_toml_value(data['description'])}")
    for sec, node in VEHICLE_SPEC.fields.items():
        if sec in ("name", "description", "sources"):
            continue
        table = data.get(sec)
        if not isinstance(table, dict):
            continue
        lines.append("")
        lines.append(f"[{sec}]")
        nested: list[tuple[str, dict[str, Any]]] = []
        for key in getattr(node, "fields", {}):
            val = table.get(key)
            if isinstance(val, dict):
                nested.append((key, val))
                continue
            if val is None:
                continue
            path = f"{sec}.{key}"
            lines.append(_kv(key, val, com.get(path)))
        for key, sub in nested:
            lines.append("")
            lines.append(f"[{sec}.{key}]")
            for k2, v2 in sub.items():
                if v2 is None:
                    continue
                lines.append(_kv(k2, v2, com.get(f"{sec}.{key}.{k2}")))
    lines.append("")
    lines.append("[sources]")
    for k, v in src.items():
        lines.append(f"{_toml_value(k)} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def _kv(key: str, val: Any, comment: str | None) -> str:
    s = f"{key} = {_toml_value(val)}"
    if comment:
        s = f"{s:<40} # {comment}"
    return s


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        r = repr(v)
        return r if ("." in r or "e" in r or "inf" in r) else r + ".0"
    s = str(v).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{s}"'
