"""``tank_variance_maps`` gives the tank rows of ``stacked``'s squared sensitivities exactly,
without its dense blocks."""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import build_model, stacked, tank_variance_maps
from solver.network import load_network


@pytest.mark.parametrize("horizon,steps", [(24, None), (96, [29, 35, 95]), (5, [4, 0, 2])])
def test_the_maps_are_those_of_the_stacked_prediction(horizon, steps):
    model = build_model(load_network("astlingen"))
    nt, nx = model.nt, model.nx
    ks = list(range(horizon)) if steps is None else steps
    rows = np.concatenate([np.arange(k * nx, k * nx + nt) for k in ks])
    pred = stacked(model, horizon)
    sx2, sw2 = tank_variance_maps(model, horizon, steps)
    np.testing.assert_array_equal(sx2, pred.Sx2[rows])
    np.testing.assert_array_equal(sw2.toarray(), pred.Sw2[rows].toarray())
    assert sw2.nnz == np.count_nonzero(pred.Sw2[rows].toarray())
    rng = np.random.default_rng(0)
    v = rng.uniform(0.0, 1.0, horizon * model.nw)
    np.testing.assert_array_equal(sw2 @ v, pred.Sw2[rows] @ v)  # the same sums, bit for bit


def test_a_step_outside_the_horizon_is_refused():
    model = build_model(load_network("astlingen"))
    with pytest.raises(ValueError, match="steps must lie in"):
        tank_variance_maps(model, 4, [4])
