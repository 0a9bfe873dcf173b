"""Do no harm: on every accepted network with a controlled tank, drafted or finished, the MPC
and the CC-MPC put no more volume over a description's flow limit than all open does, and spill
no more than all open (within SWMM's continuity error of the run) but for the water all open
sends over a limit: a limit is a hard constraint, and what the plant cannot take is stored or
spills (pumptank: all open puts 579 m3 over the plant's 0.12 m3/s, the MPC 17 m3 and floods
about 300 m3 more).

The networks are those of the balance property (tests/solver/accepted_networks.py): the test
networks of tests/solver/data, and pystorms' and pyswmm's models as ``ccmpc network init``
drafts them, TODOs left as drafted. Astlingen and theta have their own tests of this
(docs/results.md, tests/solver/test_store_weight.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from solver.evaluation import volume_over_limits
from solver.network import load_network
from solver.plant import RunParams, SimulationResult
from solver.plant.simulation import run
from tests.solver.accepted_networks import CASES

NETWORKS = ["weirtank", "pumptank", "gamma", "epsilon", "model_constantinflow_constanteffluent"]


def tolerance(result: SimulationResult) -> float:
    """SWMM's flow-routing continuity error of the run times its inflow volume (m3)."""
    balance = result.kpis.mass_balance()
    assert balance is not None and result.kpis.continuity is not None
    return abs(result.kpis.continuity["continuity_error_pct"]) / 100.0 * balance.inflow


def over_limits(network: str, result: SimulationResult) -> float:
    """The volume (m3) the controlled outlets crossing each flow limit pass above its max_flow
    (the mean flows over each step, summed over the limits)."""
    return volume_over_limits(load_network(network), result.traces)


@pytest.mark.slow
@pytest.mark.parametrize("name", NETWORKS)
def test_the_mpcs_do_no_harm(name: str, tmp_path: Path) -> None:
    describe, event = CASES[name]
    network = describe(tmp_path)
    work = tmp_path / "w"
    static = run(RunParams(network=network, controller="static", event=event), work)
    static_over = over_limits(network, static)
    for controller in ("mpc", "ccmpc"):
        r = run(RunParams(network=network, controller=controller, event=event), work)
        over = over_limits(network, r)
        assert over <= static_over + 1.0, (controller, over, static_over)
        spill = r.kpis.total_spill
        allowed = static.kpis.total_spill + tolerance(r) + static_over - over
        assert spill <= allowed, (controller, spill, static.kpis.total_spill, static_over, over)
