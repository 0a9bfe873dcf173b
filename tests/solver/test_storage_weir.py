"""Storage curves (:mod:`solver.network.curves`) and the weir outlet
(:class:`solver.network.outlets.Weir`)."""

from __future__ import annotations

import pytest

from solver.network import SIDEFLOW, Weir, constant, functional, tabular


def test_constant_area_is_exactly_volume_over_area() -> None:
    c = constant(1234.5)
    for v in (0.0, 1.0, 777.7, 5e4):
        assert c.depth(v) == v / 1234.5  # bit-identical to the constant-area code
    assert c.volume(2.0) == 2469.0 and c.constant_area == 1234.5


def test_tabular_volume_is_the_integral_and_depth_its_inverse() -> None:
    c = tabular([(0, 300), (1, 500), (2, 700), (3, 900)])
    assert c.volume(1.0) == pytest.approx(400.0)
    assert c.volume(3.0) == pytest.approx(400 + 600 + 800)
    assert c.volume(1.5) == pytest.approx(400 + 0.5 * (500 + 600) / 2)  # trapezoid
    for d in (0.0, 0.3, 1.0, 1.7, 2.99, 3.0):
        assert c.depth(c.volume(d)) == pytest.approx(d, abs=1e-9)
    assert c.depth(c.volume(3.0) + 900.0) == pytest.approx(4.0)  # constant area beyond the end
    assert c.constant_area is None and c.slope(c.volume(1.0)) == pytest.approx(1 / 500)


def test_functional_curve() -> None:
    c = functional(100.0, 1.0, 50.0)  # A = 100 d + 50
    assert c.volume(2.0) == pytest.approx(100 * 4 / 2 + 100)
    assert c.depth(c.volume(1.3)) == pytest.approx(1.3, abs=1e-9)
    assert functional(0.0, 2.0, 80.0).constant_area == 80.0


def test_a_tabular_curve_needs_positive_areas() -> None:
    with pytest.raises(ValueError, match="positive areas"):
        tabular([(0, 100), (1, 0)])


def test_weir_setting_lowers_the_opening_from_the_crown() -> None:
    w = Weir("W", height=2.0, width=0.5, cd=1.84, offset=0.5)
    assert w.flow(0.0, 3.0) == 0.0
    assert w.flow(1.0, 0.5) == 0.0  # water at the crest
    assert w.flow(1.0, 1.5) == pytest.approx(1.84 * 0.5 * 1.0**1.5)
    # setting 0.5: the crest at 0.5 + 1.0 m
    assert w.flow(0.5, 1.4) == 0.0
    assert w.flow(0.5, 2.0) == pytest.approx(1.84 * 0.5 * 0.5**1.5)
    # continuous at the crown (surcharged above it), increasing beyond
    below, above = w.flow(1.0, 2.5 - 1e-9), w.flow(1.0, 2.5 + 1e-9)
    assert above == pytest.approx(below) and w.flow(1.0, 3.0) > above
    assert w.knee == 2.5


def test_side_flow_weir_exponent() -> None:
    w = Weir("W", height=1.0, width=2.0, cd=1.5, kind=SIDEFLOW)
    assert w.flow(1.0, 0.8) == pytest.approx(1.5 * 2.0 * 0.8 ** (5 / 3))


@pytest.mark.parametrize("depth", [0.8, 1.7, 2.4, 3.2])
def test_weir_setting_for_flow_inverts_flow(depth: float) -> None:
    w = Weir("W", height=2.0, width=0.5, cd=1.84, offset=0.5)
    full = w.flow(1.0, depth)
    for frac in (0.1, 0.5, 0.9):
        s = w.setting_for_flow(frac * full, depth)
        assert 0.0 < s < 1.0 and w.flow(s, depth) == pytest.approx(frac * full, rel=1e-6)
    assert w.setting_for_flow(2 * full, depth) == 1.0 and w.setting_for_flow(0.0, depth) == 0.0
