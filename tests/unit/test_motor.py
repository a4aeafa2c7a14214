"""Motor + inverter: map lookup, torque/power envelope, electrical power, loss model, the e2o map.

Tolerances: ``HAND`` 1e-12 relative (same formula typed out, rounding only);
the e2o map's published point within 0.003 absolute (issue 2's calibration band).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evsim.errors import InputError, MapError
from evsim.inputs.motor_maps import read_map_csv, write_map_csv
from evsim.model.components import EfficiencyMap, LossModel, Motor
from evsim.physics import motor as mot
from evsim.physics.equation import elementwise

HAND = 1e-12
X = np.array([0.0, 1.0, 3.0, 6.0])  # deliberately uneven grid
Y = np.array([0.0, 2.0, 5.0])
XX, YY = np.meshgrid(X, Y, indexing="ij")


# --------------------------------------------------------------------------- bilinear lookup


def lookup(x, y, table, xq, yq, uniform=(False, False)):  # type: ignore[no-untyped-def]
    """``map_efficiency`` on the grid (X, Y) at every point of ``xq`` x ``yq`` (broadcast)."""
    su, tu = uniform
    return elementwise(
        lambda a, b: mot.map_efficiency(x, y, table, su, tu, a, b), xq, yq, outputs=2
    )


def test_axis_position_finds_the_cell_and_the_fraction():
    assert not mot.is_uniform(X)
    # X = 0, 1, 3, 6: 2.5 lies in cell 1 (1..3), half way
    assert mot.axis_position(X, False, 2.5) == (1, 0.75, False)
    assert mot.axis_position(X, False, 3.0) == (2, 0.0, False)  # a node starts its cell
    assert mot.axis_position(X, False, 6.0) == (2, 1.0, False)  # the top edge is inside
    # outside: clamped to the edge, fraction 0 or 1, flagged; never extrapolated
    assert mot.axis_position(X, False, -1.0) == (0, 0.0, True)
    assert mot.axis_position(X, False, 10.0) == (2, 1.0, True)
    # a uniform axis finds the same cell by arithmetic (the fraction to rounding, 1e-14)
    u = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    assert mot.is_uniform(u)
    for x in (-0.3, 0.0, 0.2, 0.5, 1.26, 2.0, 2.4):
        i_fast, f_fast, out_fast = mot.axis_position(u, True, x)
        i_search, f_search, out_search = mot.axis_position(u, False, x)
        assert (i_fast, out_fast) == (i_search, out_search)
        assert f_fast == pytest.approx(f_search, abs=1e-14)


def test_bilinear_is_exact_on_a_plane_scalar_and_array():
    plane = 2.0 + 0.5 * XX - 0.3 * YY
    rng = np.random.default_rng(7)
    xq = rng.uniform(0.0, 6.0, 200)
    yq = rng.uniform(0.0, 5.0, 200)
    got, outside = lookup(X, Y, plane, xq, yq)
    np.testing.assert_allclose(got, 2.0 + 0.5 * xq - 0.3 * yq, rtol=HAND, atol=1e-13)
    assert not outside.any()
    val, out1 = mot.map_efficiency(X, Y, plane, False, False, 2.5, 4.0)
    assert float(val) == pytest.approx(2.0 + 1.25 - 1.2, rel=HAND)
    assert not bool(out1)


def test_bilinear_is_exact_on_a_bilinear_function_and_broadcasts():
    f = 1.0 + XX + YY + XX * YY  # bilinear in each cell: reproduced exactly
    xq = np.array([[0.5], [2.0], [5.9]])  # (3, 1) x (4,) -> (3, 4)
    yq = np.array([0.0, 1.0, 3.3, 5.0])
    got, outside = lookup(X, Y, f, xq, yq)
    assert got.shape == (3, 4)
    assert outside.shape == (3, 4)
    np.testing.assert_allclose(got, 1.0 + xq + yq + xq * yq, rtol=HAND)
    # grid nodes return the table value itself
    node, _ = mot.map_efficiency(X, Y, f, False, False, X[2], Y[1])
    assert float(node) == f[2, 1]


def test_bilinear_outside_the_grid_clamps_to_the_edge_and_flags():
    # the lookup reads |n| and |T|, so to reach below the grid's lower edges
    # this test shifts the grid to start at 1 (speed) and 1 (torque)
    xs, ys = X + 1.0, Y + 1.0
    plane = 2.0 + 0.5 * (XX + 1.0) - 0.3 * (YY + 1.0)
    xq = np.array([0.5, 10.0, 3.0, 3.0, 7.0, 1.0, 10.0])
    yq = np.array([2.0, 2.0, 0.0, 9.0, 6.0, 1.0, 9.0])
    got, outside = lookup(xs, ys, plane, xq, yq)
    # documented behaviour: the value at the nearest edge point, never an extrapolation
    xc, yc = np.clip(xq, 1.0, 7.0), np.clip(yq, 1.0, 6.0)
    np.testing.assert_allclose(got, 2.0 + 0.5 * xc - 0.3 * yc, rtol=HAND)
    # points on the edge itself are inside
    np.testing.assert_array_equal(outside, [True, True, True, True, False, False, True])


def test_map_efficiency_reads_the_magnitudes():
    eta = 0.7 + 0.01 * XX + 0.02 * YY
    a, _ = lookup(X, Y, eta, np.array([2.0, -2.0, 2.0]), np.array([3.0, 3.0, -3.0]))
    assert a[0] == a[1] == a[2]
    # -10 rpm reads the map at 10 rpm: beyond the top edge, so clamped and flagged
    e, out = mot.map_efficiency(X, Y, eta, False, False, -10.0, 1.0)
    assert e == pytest.approx(0.7 + 0.06 + 0.02, rel=HAND)
    assert out


# --------------------------------------------------------------------------- envelope


T0, P_MAX, N_MAX = 53.0, 19015.0, 6746.0
N_BASE = 30.0 * P_MAX / (math.pi * T0)  # 3426.0 rpm


def test_envelope_constant_torque_then_constant_power_then_zero():
    assert math.isclose(N_BASE, 3426.0, abs_tol=0.5)
    n = np.array([0.0, 1000.0, N_BASE, 5000.0, N_MAX, N_MAX + 1.0, 9000.0])
    t = elementwise(mot.max_torque_nm, n, T0, P_MAX, N_MAX)
    omega = n * math.pi / 30.0
    expected = [53.0, 53.0, 53.0, P_MAX / omega[3], P_MAX / omega[4], 0.0, 0.0]
    np.testing.assert_allclose(t, expected, rtol=1e-12)
    assert t[4] == pytest.approx(26.92, abs=0.01)  # 19015 W / 706.4 rad/s at the speed limit
    # scalar and negative speed (reverse, or recuperation bookkeeping): magnitude used
    assert float(mot.max_torque_nm(-5000.0, T0, P_MAX, N_MAX)) == pytest.approx(expected[3])


def test_motor_component_envelope_and_base_speed(e2o):
    m = e2o.motor
    assert m.base_speed_rpm == pytest.approx(N_BASE, rel=HAND)
    np.testing.assert_allclose(
        m.max_torque_nm([0.0, 3000.0, 6000.0, 7000.0]),
        [53.0, 53.0, P_MAX / (6000.0 * math.pi / 30.0), 0.0],
        rtol=1e-12,
    )


# --------------------------------------------------------------------------- electrical power


def test_electrical_power_both_directions():
    p = elementwise(
        mot.electrical_power_w, np.array([3222.0, 0.0, -4000.0]), np.array([0.854, 0.9, 0.8])
    )
    np.testing.assert_allclose(p, [3222.0 / 0.854, 0.0, -4000.0 * 0.8], rtol=HAND)
    assert float(mot.electrical_power_w(1000.0, 0.5)) == pytest.approx(2000.0, rel=HAND)
    # an efficiency of 0 that reaches the equation prices motoring at the 0.1 % floor (the
    # dearest a machine can be, never lossless, issue 16), recuperation as 0
    assert mot.EFFICIENCY_FLOOR == 0.001
    assert float(mot.electrical_power_w(1000.0, 0.0)) == pytest.approx(1.0e6, rel=HAND)
    assert float(mot.electrical_power_w(-1000.0, 0.0)) == 0.0


# --------------------------------------------------------------------------- loss model

COEF = {
    "copper_w_per_nm2": 1.0,
    "iron_w_per_radps": 0.5,
    "windage_w_per_radps3": 1e-6,
    "constant_w": 100.0,
    "base_speed_rpm": 3000.0,
}
#: the same coefficients in the order of induction_drive_loss_w's parameters
COEF_ARGS = tuple(
    COEF[k]
    for k in (
        "copper_w_per_nm2",
        "iron_w_per_radps",
        "windage_w_per_radps3",
        "constant_w",
        "base_speed_rpm",
    )
)


def hand_loss(t: float, n: float) -> float:
    w = n * math.pi / 30.0
    weak = max(1.0, n / 3000.0)
    return 1.0 * (t * weak) ** 2 + 0.5 * w + 1e-6 * w**3 + 100.0


def test_loss_model_below_and_above_base_speed():
    # below base speed: 400 + 104.72 + 9.19 + 100 = 613.9 W; above (field weakening x2): 1062.2 W
    assert float(mot.induction_drive_loss_w(20.0, 2000.0, *COEF_ARGS)) == pytest.approx(
        hand_loss(20.0, 2000.0), rel=HAND
    )
    assert hand_loss(20.0, 2000.0) == pytest.approx(613.91, abs=0.01)
    t = np.array([0.0, 20.0, 10.0, -10.0])
    n = np.array([0.0, 2000.0, 6000.0, -6000.0])
    got = elementwise(mot.induction_drive_loss_w, t, n, *COEF_ARGS)
    np.testing.assert_allclose(got, [hand_loss(abs(a), abs(b)) for a, b in zip(t, n, strict=True)])
    assert got[0] == 100.0  # only the constant at rest
    assert got[2] == got[3]


def test_efficiency_from_loss():
    t = np.array([20.0, 0.0, 10.0])
    n = np.array([2000.0, 2000.0, 0.0])
    loss = elementwise(mot.induction_drive_loss_w, t, n, *COEF_ARGS)
    eta = elementwise(mot.efficiency_from_loss, t, n, loss)
    p = 20.0 * 2000.0 * math.pi / 30.0  # 4188.8 W
    assert eta[0] == pytest.approx(p / (p + hand_loss(20.0, 2000.0)), rel=HAND)
    assert eta[1] == 0.0
    assert eta[2] == 0.0


def test_loss_model_component_tabulates_onto_evsims_grid():
    lm = LossModel(**COEF)
    emap = lm.to_map(6000.0, 50.0, source="test")
    assert emap.speed_rpm[0] == 0.0
    assert emap.speed_rpm[-1] == 6000.0
    assert np.allclose(np.diff(emap.speed_rpm), 100.0)
    assert emap.torque_nm[-1] == 50.0
    assert np.allclose(np.diff(emap.torque_nm), 0.5)
    assert emap.efficiency.shape == (61, 101)
    i, j = 20, 40  # 2000 rpm, 20 N m
    assert emap.efficiency[i, j] == pytest.approx(float(lm.efficiency(20.0, 2000.0)), rel=HAND)
    m = Motor(53.0, 19015.0, 6746.0, loss_model=lm)
    eta, out = m.efficiency(2000.0, 20.0)
    assert float(eta) == pytest.approx(float(lm.efficiency(20.0, 2000.0)), rel=HAND)
    assert not out.any()


def test_constant_efficiency_motor_and_missing_efficiency():
    m = Motor(53.0, 19015.0, 6746.0, constant_efficiency=0.9)
    eta, out = m.efficiency(np.array([0.0, 4000.0, 9000.0]), 10.0)
    np.testing.assert_array_equal(eta, [0.9, 0.9, 0.9])
    assert not out.any()
    with pytest.raises(ValueError, match="neither"):
        Motor(53.0, 19015.0, 6746.0).efficiency(1000.0, 10.0)


def test_separate_regen_map_is_used_only_when_recuperating():
    mot_eta = np.full((2, 2), 0.9)
    reg_eta = np.full((2, 2), 0.7)
    emap = EfficiencyMap(np.array([0.0, 1000.0]), np.array([0.0, 10.0]), mot_eta, reg_eta)
    m = Motor(10.0, 1000.0, 1000.0, efficiency_map=emap)
    eta, _ = m.efficiency(np.array([500.0, 500.0]), np.array([5.0, 5.0]), regen=[False, True])
    np.testing.assert_array_equal(eta, [0.9, 0.7])


# --------------------------------------------------------------------------- the bundled e2o map


def test_e2o_map_gives_the_papers_point(e2o):
    eta, outside = e2o.motor.efficiency(4166.0, 7.4)
    # Issue 2: 0.854 +/- 0.003 at (7.4 N m, 4166 rpm), the paper's one published point
    assert float(eta) == pytest.approx(0.854, abs=0.003)
    assert not bool(outside)
    # recuperation reads the same map at |T| (the paper's choice; e2o has no regen table)
    eta_r, _ = e2o.motor.efficiency(4166.0, -7.4, regen=True)
    assert float(eta_r) == float(eta)


def test_e2o_map_at_table_ii_81_kmh_point_and_plausible_shape(e2o):
    # Table II's 81 km/h rows imply about 0.880 at (12.0 N m, 6746 rpm) (PAPER.md)
    eta81, _ = e2o.motor.efficiency(6746.0, 12.0)
    assert float(eta81) == pytest.approx(0.880, abs=0.003)
    emap = e2o.motor.efficiency_map
    assert np.all((emap.efficiency >= 0.0) & (emap.efficiency <= 1.0))
    n, t = np.meshgrid(emap.speed_rpm, emap.torque_nm, indexing="ij")
    inside = (n > 0) & (t > 0) & (t <= e2o.motor.max_torque_nm(n))
    peak = float(emap.efficiency[inside].max())
    # a 2015-era induction motor + inverter: peak around 0.85-0.95, never near 1
    assert 0.85 < peak < 0.95
    # the grid reaches past the envelope so the 'ignore' policy can price flagged demands
    assert emap.speed_rpm[-1] > e2o.motor.speed_max_rpm
    assert emap.torque_nm[-1] > e2o.motor.torque_max_nm


def test_map_csv_round_trip_and_errors(tmp_path, e2o):
    small = replace(
        e2o.motor.efficiency_map,
        speed_rpm=np.array([0.0, 1000.0, 2000.0]),
        torque_nm=np.array([0.0, 10.0]),
        efficiency=np.array([[0.0, 0.0], [0.5, 0.8], [0.6, 0.85]]),
    )
    p = tmp_path / "m.csv"
    write_map_csv(p, small, comment="test map")
    back = read_map_csv(p)
    np.testing.assert_array_equal(back.speed_rpm, small.speed_rpm)
    np.testing.assert_array_equal(back.torque_nm, small.torque_nm)
    np.testing.assert_allclose(back.efficiency, small.efficiency, atol=5e-6)  # written to 5 places
    bad = tmp_path / "bad.csv"
    bad.write_text("speed_rpm,torque_nm,efficiency\n0,0,0\n0,1,0.5\n1,0,0.5\n1,1,1.2\n")
    with pytest.raises(MapError, match="outside") as e:
        read_map_csv(bad)
    assert isinstance(e.value, InputError)
    assert "bad.csv" in str(e.value)
    holey = tmp_path / "holey.csv"
    holey.write_text("speed_rpm,torque_nm,efficiency\n0,0,0\n0,1,0.5\n1,0,0.5\n")
    with pytest.raises(MapError, match="rectangular"):
        read_map_csv(holey)


def test_an_unchanged_map_file_is_read_once_and_a_changed_one_again(tmp_path):
    import os

    p = tmp_path / "m.csv"
    p.write_text("speed_rpm,torque_nm,efficiency\n0,0,0.5\n0,1,0.5\n1,0,0.5\n1,1,0.9\n")
    a = read_map_csv(p)
    assert read_map_csv(p) is a
    p.write_text("speed_rpm,torque_nm,efficiency\n0,0,0.5\n0,1,0.5\n1,0,0.5\n1,1,0.8\n")
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # even within the clock's tick
    b = read_map_csv(p)
    assert b is not a
    assert b.efficiency[1, 1] == 0.8


def test_uniform_axes_are_found_once_and_give_the_searched_result(e2o):
    m = e2o.motor.efficiency_map
    assert m.uniform == (True, True)
    n = np.array([0.0, 1234.5, 6000.0, 9000.0])
    t = np.array([0.0, 7.4, 52.9, 60.0])
    fast = lookup(m.speed_rpm, m.torque_nm, m.efficiency, n, t, m.uniform)
    searched = lookup(m.speed_rpm, m.torque_nm, m.efficiency, n, t, (False, False))
    np.testing.assert_allclose(fast[0], searched[0], rtol=1e-14)
    np.testing.assert_array_equal(fast[1], searched[1])


@pytest.mark.parametrize("name", ["e2o_asm", "bmw_i3_psm"])
def test_the_fast_map_reader_reads_what_the_checked_one_reads(name):
    """The array reader (issue 15) and the row-by-row one agree on every bundled map, row for row."""
    from evsim.inputs.motor_maps import _checked_rows, _data_lines, _fast_rows
    from evsim.resources import data_dir

    p = data_dir("motors") / f"{name}.csv"
    text = p.read_text(encoding="utf-8")
    values = _fast_rows(text)
    assert values is not None
    rows = _checked_rows(p, text)
    assert _data_lines(text).tolist() == [r[0] for r in rows]
    np.testing.assert_array_equal(values, np.array([r[1:] for r in rows]))
    crlf = text.replace("\n", "\r\n")  # as a spreadsheet on Windows saves it
    np.testing.assert_array_equal(_fast_rows(crlf), values)


@pytest.mark.parametrize(
    "bad",
    [
        "1_0,5,0.9",
        "١,5,0.9",
        "10,5",
        "10,5,nan",
        "-1,5,0.9",
        "10,5,1.2",
        "10,x,0.9",
        "10,5,0.9 # a comment after the data",
        "10,5,0.9\x0c",  # a form feed: a line break to str.splitlines, not to numpy
        "10,5,0.9\r20,5,0.9",  # a lone carriage return: the same
        "10,5,0.9,1",
        "10,,0.9",
    ],
)
def test_the_fast_map_reader_leaves_every_fault_to_the_checked_one(bad):
    """Any row the checked reader would refuse makes the fast one step aside (None)."""
    from evsim.inputs.motor_maps import _fast_rows

    text = "# a comment with ü and _\nspeed_rpm,torque_nm,efficiency\n0,0,0.5\n" + bad + "\n"
    assert _fast_rows(text) is None
    assert _fast_rows(text.replace(bad, "10,5,0.9")) is not None


_MAP_CHARS = " \t#\n\r\x0b\x0c\x1c\x1d\x1e,x1._ü"


@given(st.text(alphabet=_MAP_CHARS, max_size=60))
@settings(max_examples=600, deadline=None)
def test_the_map_readers_text_scans_are_the_regular_expressions_they_replace(text):
    """The fast reader finds comments from each ``#`` and breaks with ``str.count`` (issue
    15: 20 ms less a map); on any text they say what the regular expressions said."""
    import re

    from evsim.inputs.motor_maps import _blank_comments, _other_breaks

    assert _blank_comments(text) == re.sub(r"(?m)^[ \t]*#[^\n]*", "", text)
    assert _other_breaks(text) == bool(re.search(r"[\x0b\x0c\x1c\x1d\x1e]|\r(?!\n)", text))


def test_a_duplicate_point_names_its_own_row_with_recuperation_rows_before_it(tmp_path):
    """The row named is the repeat's line in the file, also when negative-torque rows
    (the recuperation map) come first and the motoring rows are a subset of the file."""
    rows = [
        "speed_rpm,torque_nm,efficiency",
        *(f"{n},{t},0.8" for n in (0, 1000) for t in (-10, -5)),  # lines 2-5
        *(f"{n},{t},0.9" for n in (0, 1000) for t in (5, 10)),  # lines 6-9
        "1000,5,0.7",  # line 10: (1000, 5) again
    ]
    p = tmp_path / "dup.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(MapError, match="duplicate grid point") as e:
        read_map_csv(p)
    assert "row 10" in str(e.value)
    assert "(1000.0, 5.0)" in str(e.value)


def test_a_recuperation_map_shares_the_motoring_maps_0_nm_row(tmp_path):
    """BUG (probe): a map with a 0 N m row (as measured maps and the bundled ones start)
    could hold no recuperation rows at all: the 0 N m row counted as motoring only, so the
    mirrored grid lacked it and was refused. The row is both quadrants' edge: the
    recuperation grid takes it, and reads the map's own negative rows elsewhere."""
    p = tmp_path / "map.csv"
    p.write_text(
        "speed_rpm,torque_nm,efficiency\n"
        + "".join(
            f"{n},{t},{e}\n"
            for n in (0, 12000)
            for t, e in (
                (-250, 0.7),
                (-100, 0.75),
                (0, 0.8 if n == 0 else 0.9),
                (100, 0.85),
                (250, 0.88),
            )
        ),
        encoding="utf-8",
    )
    m = read_map_csv(p)
    np.testing.assert_array_equal(m.torque_nm, [0.0, 100.0, 250.0])
    np.testing.assert_array_equal(m.efficiency, [[0.8, 0.85, 0.88], [0.9, 0.85, 0.88]])
    np.testing.assert_array_equal(m.regen_efficiency, [[0.8, 0.75, 0.7], [0.9, 0.75, 0.7]])
    eta, _ = m.lookup(6000.0, 175.0, regen=True)
    assert float(eta) == pytest.approx(0.725, rel=1e-12)  # between the regen rows, not motoring
