"""An orifice, weir or pump reached from the tank through a conduit, against SWMM.

The internal model takes the structure at the tank's water level (the conduit backs the water
up to it) and caps it by the conduit's Manning flow at the tank's depth
(:class:`solver.network.Chained`). On the chained test models (tests/solver/chained_models.py),
fully open (the pump at speed 0.6), its flow at SWMM's tank depth is SWMM's flow within 2 % on
the falling limb above 0.6 m (measured: 0.08 % for W1, 0.8 % for O2; on the rise the conduits'
inertia adds a lag); below it SWMM's flow through T2's 10 m conduit swings from step to step,
and the model passes the same volume within 5 % (measured 3.7 %).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.network import Chained, load_network
from tests.solver.chained_models import pumptank_chained, weirtank_chained

runner = CliRunner()


@pytest.mark.parametrize(
    ("make", "settings"),
    [(weirtank_chained, {"W1": 1.0, "O2": 1.0}), (pumptank_chained, {"P1": 0.6})],
)
def test_chained_outlets_pass_swmms_flow(make, settings, tmp_path: Path) -> None:
    from pyswmm import Links, Nodes, Simulation

    inp = make(tmp_path)
    desc = tmp_path / "net.toml"
    assert runner.invoke(app, ["network", "init", str(inp), "--out", str(desc)]).exit_code == 0
    net = load_network(str(desc))
    tanks = {t.orifice.name: t for t in net.controlled}
    assert set(tanks) == set(settings) and all(
        isinstance(t.orifice, Chained) for t in tanks.values()
    )
    run = tmp_path / "run" / inp.name
    run.parent.mkdir()
    shutil.copy(inp, run)
    rows: dict[str, list[tuple[float, float, float]]] = {name: [] for name in settings}
    with Simulation(str(run)) as sim:
        nodes, links = Nodes(sim), Links(sim)
        for _ in sim:
            for name, s in settings.items():
                links[name].target_setting = s
                t = tanks[name]
                depth = nodes[t.name].depth
                rows[name].append((depth, links[name].flow, t.orifice.flow(s, depth)))
    for name, r in rows.items():
        a = np.array(r)
        after = a[int(np.argmax(a[:, 0])) :]  # from the deepest point on: the falling limb
        wet = after[after[:, 1] > 0.1 * a[:, 1].max()]
        assert len(wet) > 100, name
        deep = wet[wet[:, 0] > 0.6]
        err = np.abs(deep[:, 2] - deep[:, 1]) / deep[:, 1]
        assert len(deep) > 100 and err.max() < 0.02, (name, float(err.max()))
        # below 0.6 m SWMM's flow through the short conduit swings by some 20 % from one
        # routing step to the next: the model holds its mean
        low = wet[wet[:, 0] <= 0.6]
        if len(low):
            drift = abs(low[:, 2].sum() - low[:, 1].sum()) / low[:, 1].sum()
            assert drift < 0.05, (name, drift)
