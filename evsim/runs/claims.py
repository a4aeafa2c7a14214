"""The paper's qualitative claims (PAPER.md), each checked against evsim's numbers.

Each claim reports the paper's numbers, evsim's, the criterion, and whether
it holds. A claim whose runs or variations are missing from the scenario is
reported as not checkable rather than silently dropped.

Each claim also says whose it is (``source``): ``"paper"`` for what the paper
states, ``"evsim"`` for evsim's own inference about the paper (today one: which
Japanese cycle the paper ran, which the paper never names). The report and the
summary count the two apart, so an inference that fails under a preset is not
read as the paper being wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from evsim.runs.results import ScenarioResult


def _var(sr: ScenarioResult, param: str, run: str) -> dict[str, Any] | None:
    for v in sr.variations:
        if v["parameter"] == param and v["run"] == run:
            return v
    return None


def _rng(sr: ScenarioResult, rid: str, label: str = "80") -> float | None:
    for o in sr.runs:
        if o.id == rid:
            return o.result.range_km.get(label)
    return None


#: Whose claim it is: the paper's own statement, or evsim's inference about the paper.
SOURCES = ("paper", "evsim")


def _claim(
    claim: str,
    paper: str,
    evsim: str,
    criterion: str,
    holds: bool | None,
    source: str = "paper",
) -> dict[str, Any]:
    if source not in SOURCES:  # a programming slip in this module, not an input error
        raise ValueError(f"claim source {source!r}: expected one of {SOURCES}")
    return {
        "claim": claim,
        "paper": paper,
        "evsim": evsim,
        "criterion": criterion,
        "holds": holds,
        "source": source,
    }


def check_claims(sr: ScenarioResult) -> list[dict[str, Any]]:
    """The claims the scenario's runs and variations can check, in PAPER.md's order.

    Each carries ``source``: ``"paper"`` (the paper states it) or ``"evsim"``
    (evsim's own inference about the paper).
    """
    out: list[dict[str, Any]] = []
    for check in _CHECKS:
        out.extend(check(sr))
    return out


def _idc_beats_nedc(sr: ScenarioResult) -> list[dict[str, Any]]:
    """IDC's range beats NEDC's, with the energy split that says why (recuperation, mean speed, drag)."""
    nedc, idc = _rng(sr, "nedc"), _rng(sr, "idc")
    if not (nedc and idc):
        return []
    o_n, o_i = sr.outcome("nedc"), sr.outcome("idc")
    rec = {o.id: o.result.recovered_j / max(o.result.traction_j, 1e-9) * 100 for o in (o_n, o_i)}
    vmean = {o.id: o.cycle.mean_speed_mps * 3.6 for o in (o_n, o_i)}
    aero = {
        o.id: o.result.totals_j["aero"] / 3600 / (o.result.distance_m / 1000) for o in (o_n, o_i)
    }
    return [
        _claim(
            "IDC range beats NEDC (the paper credits recuperation)",
            "82.92 vs 64.04 km at 80 %",
            f"{idc:.2f} vs {nedc:.2f} km; recovered/traction {rec['idc']:.0f} % vs {rec['nedc']:.0f} %; "
            f"mean speed {vmean['idc']:.1f} vs {vmean['nedc']:.1f} km/h; drag {aero['idc']:.1f} vs {aero['nedc']:.1f} Wh/km",
            "range(IDC) > range(NEDC); the energy split says how much is recuperation and how much lower drag",
            idc > nedc,
        )
    ]


def _table_ii_order(sr: ScenarioResult) -> list[dict[str, Any]]:
    """Table II's ordering of the 80 % ranges: IDC > Japanese > NEDC."""
    nedc, idc, jap = _rng(sr, "nedc"), _rng(sr, "idc"), _rng(sr, "japanese")
    if not (nedc and idc and jap):
        return []
    return [
        _claim(
            "Ordering of Table II: IDC > Japanese > NEDC",
            "82.92 > 76.27 > 64.04 km",
            f"{idc:.2f} > {jap:.2f} > {nedc:.2f} km",
            "strict ordering at 80 %",
            idc > jap > nedc,
        )
    ]


def _japanese_is_jc08(sr: ScenarioResult) -> list[dict[str, Any]]:
    """Which Japanese cycle the paper ran: JC08 or the 10-15 mode (evsim's inference).

    The paper does not name its Japanese cycle. Absolute ranges carry evsim's
    cycle-independent offsets (map, recuperation), so compare two ratios that
    depend on the cycle's shape: the range relative to NEDC's, and the 100 % /
    80 % range ratio (the lap structure at the threshold).
    """
    nedc, jap, j1015 = _rng(sr, "nedc"), _rng(sr, "japanese"), _rng(sr, "japanese_1015")
    jap100, j1015_100 = _rng(sr, "japanese", "100"), _rng(sr, "japanese_1015", "100")
    if not (nedc and jap and j1015 and jap100 and j1015_100):
        return []
    p_nedc, p_full = 76.27 / 64.04, 95.11 / 76.27

    def miss(r80: float, r100: float) -> float:
        return (r80 / nedc / p_nedc - 1) ** 2 + (r100 / r80 / p_full - 1) ** 2

    m_jc08, m_1015 = miss(jap, jap100), miss(j1015, j1015_100)
    return [
        _claim(
            "The paper's 'Japanese driving cycle' is JC08 rather than the 10-15 mode (evsim's inference; the paper does not say)",
            f"Japanese / NEDC at 80 %: {p_nedc:.3f}; Japanese 100 % / 80 %: {p_full:.4f}",
            f"JC08: {jap / nedc:.3f} and {jap100 / jap:.4f}; 10-15: {j1015 / nedc:.3f} and {j1015_100 / j1015:.4f}; "
            + ("JC08 fits closer" if m_jc08 < m_1015 else "the 10-15 mode fits closer")
            + f" (absolute 80 %: JC08 {jap:.2f} km, 10-15 {j1015:.2f} km, paper 76.27 km)",
            "sum of squared relative misses of both ratios; fails = the 10-15 mode fits the paper closer",
            m_jc08 < m_1015,
            source="evsim",
        )
    ]


def _gear_ratio(sr: ScenarioResult) -> list[dict[str, Any]]:
    """A higher gear ratio improves range, more on IDC than on NEDC (Table III)."""
    g_n, g_i = _var(sr, "drivetrain.gear_ratio", "nedc"), _var(sr, "drivetrain.gear_ratio", "idc")
    if not (g_n and g_i):
        return []
    dn, di = g_n["change_pct"], g_i["change_pct"]
    return [
        _claim(
            "A higher gear ratio (8.59 -> 10.5) improves range, more on IDC than on NEDC",
            "NEDC +1.1 %, IDC +5.6 %",
            f"NEDC {dn:+.1f} %, IDC {di:+.1f} %",
            "both changes > 0 and IDC's > NEDC's",
            dn > 0 and di > 0 and di > dn,
        )
    ]


def _slope(sr: ScenarioResult) -> list[dict[str, Any]]:
    """A 2 % slope cuts range by more than a fifth on both cycles (Table III)."""
    s_n, s_i = _var(sr, "road.slope_pct", "nedc"), _var(sr, "road.slope_pct", "idc")
    if not (s_n and s_i):
        return []
    return [
        _claim(
            "A 2 % slope cuts range drastically",
            "NEDC -34.8 %, IDC -37.8 %",
            f"NEDC {s_n['change_pct']:+.1f} %, IDC {s_i['change_pct']:+.1f} %",
            "range falls by more than 20 % on both",
            s_n["change_pct"] < -20 and s_i["change_pct"] < -20,
        )
    ]


def _less_drag(sr: ScenarioResult) -> list[dict[str, Any]]:
    """A lower drag coefficient and a smaller frontal area each raise range on both cycles (Table III)."""
    out: list[dict[str, Any]] = []
    for param, what, paper in (
        ("vehicle.drag_coefficient", "lower c_w (0.3 -> 0.26)", "NEDC +5.6 %, IDC +1.1 %"),
        ("vehicle.frontal_area_m2", "smaller A (2.36 -> 2.25 m^2)", "NEDC +1.2 %, IDC +0.3 %"),
    ):
        a, b = _var(sr, param, "nedc"), _var(sr, param, "idc")
        if a and b:
            out.append(
                _claim(
                    f"A {what} raises range",
                    paper,
                    f"NEDC {a['change_pct']:+.1f} %, IDC {b['change_pct']:+.1f} %",
                    "both changes > 0",
                    a["change_pct"] > 0 and b["change_pct"] > 0,
                )
            )
    return out


def _mass(sr: ScenarioResult) -> list[dict[str, Any]]:
    """More mass lowers range on both cycles (Table III)."""
    m_n, m_i = _var(sr, "vehicle.mass_kg", "nedc"), _var(sr, "vehicle.mass_kg", "idc")
    if not (m_n and m_i):
        return []
    return [
        _claim(
            "More mass (1000 -> 1140 kg) lowers range",
            "NEDC -7.5 %, IDC -10.0 %",
            f"NEDC {m_n['change_pct']:+.1f} %, IDC {m_i['change_pct']:+.1f} %",
            "both changes < 0",
            m_n["change_pct"] < 0 and m_i["change_pct"] < 0,
        )
    ]


def _maker_range(sr: ScenarioResult) -> list[dict[str, Any]]:
    """The maker's 120 km lies within the span of evsim's 100 % ranges."""
    full = {o.id: o.result.range_km.get("100") for o in sr.runs if o.result.range_km.get("100")}
    if not full:
        return []
    lo, hi = min(full.values()), max(full.values())
    return [
        _claim(
            "Results are 'in close proximity' to the maker's 120 km range",
            "79.9-128.5 km at 100 % against 120 km claimed",
            f"{lo:.1f}-{hi:.1f} km at 100 % over {len(full)} inputs",
            "the maker's 120 km lies within evsim's span of 100 % ranges (the claim is not sharper than that)",
            lo <= 120.0 <= hi,
        )
    ]


#: The claims in PAPER.md's order; each returns its claim, or nothing when the scenario lacks its runs.
_CHECKS: tuple[Callable[[ScenarioResult], list[dict[str, Any]]], ...] = (
    _idc_beats_nedc,
    _table_ii_order,
    _japanese_is_jc08,
    _gear_ratio,
    _slope,
    _less_drag,
    _mass,
    _maker_range,
)
