"""A side orifice's setting for a flow (the MPC's plan to setting): the closed-form root that
speeds the bisection up leaves its result unchanged to the last bit."""

from __future__ import annotations

import numpy as np
import pytest

from solver.network import Network, Orifice


def bisection(o: Orifice, flow: float, y: float, a_top: float) -> float:
    """The setting by 40 halvings of [0, a_top], every one comparing the flow (the definition)."""
    lo, hi = 0.0, a_top
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if o._submerged(mid, y) < flow:
            lo = mid
        else:
            hi = mid
    return min(1.0, 0.5 * (lo + hi) / o.height)


@pytest.mark.parametrize("height", [0.3, 0.5, 1.2])
def test_setting_gives_the_flow_back_from_tiny_to_full_flows(height: float) -> None:
    o = Orifice("V", height=height, width=1.3, cd=0.62, offset=0.1)
    rng = np.random.default_rng(11)
    for _ in range(3000):
        depth = o.offset + rng.uniform(1e-4, 3.0)
        y = depth - o.offset
        full = min(o.flow(1.0, depth), o._submerged(min(o.height, y), y))
        flow = rng.uniform(0.0, 1.0) ** 6 * full  # down to 1e-12 of the full flow
        if flow <= 0.0:
            continue
        s = o.setting_for_flow(flow, depth)
        assert 0.0 < s <= 1.0
        assert s == bisection(o, flow, y, min(o.height, y))  # bit for bit
        if flow > 1e-3 * full:
            assert o.flow(s, depth) == pytest.approx(flow, rel=1e-9)
        root = o._opening(flow, y, min(o.height, y))  # the closed form on its own
        assert o._submerged(root, y) == pytest.approx(flow, rel=1e-12)


def test_out_of_reach_and_empty(network: Network) -> None:
    o = network.controlled[0].orifice
    assert isinstance(o, Orifice)
    depth = o.offset + 2.0 * o.height
    assert o.setting_for_flow(2.0 * o.flow(1.0, depth), depth) == 1.0
    assert o.setting_for_flow(0.0, depth) == 0.0
    assert o.setting_for_flow(0.1, o.offset) == 0.0
