"""A property of every network init accepts, whatever its units: the volume balance the
project reports (inflow = WWTP + CSO + other flooding + other outflow + stored at the end, none
of them negative) closes within SWMM's own continuity error, and the project's flooding total
equals SWMM's flow-routing "Flooding Loss" within 2 %.

Run on the shipped networks, on pystorms' networks that init accepts (gamma and epsilon are in
CFS; epsilon's 15 days cut to 3 to keep this lean) and on pyswmm's test models with a storage
unit that init accepts, each with the static controller (all open) on its default event.
``bench/units_sweep.py`` runs every controller on the full events.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from solver.plant import ParamError, RunParams
from solver.plant.simulation import run
from tests.solver.accepted_networks import CASES


@pytest.mark.parametrize("name", list(CASES))
def test_the_balance_closes_and_the_flooding_is_swmms(name: str, tmp_path: Path) -> None:
    describe, event = CASES[name]
    network = describe(tmp_path)
    result = run(RunParams(network=network, controller="static", event=event), tmp_path / "w")
    kpis = result.kpis
    mb = kpis.mass_balance()
    assert mb is not None and mb.inflow > 0
    # none negative (the report's volumes and the engine's differ by its rounding: 0.02 %)
    slack = 2e-4 * mb.inflow + 1.0
    parts = {
        "wwtp": mb.wwtp,
        "cso": mb.cso,
        "other_flooding": mb.other_flooding,
        "other_outflow": mb.other_outflow,
        "stored_end": mb.stored_end,
        "losses": mb.losses,
    }
    assert all(v >= -slack for v in parts.values()), parts
    # it closes as SWMM's own continuity does (within 0.05 points)
    assert abs(mb.residual_pct - mb.continuity_error_pct) <= 0.05, (mb.residual_pct, mb)
    # the flooding the project counts (outfall structures are outflow in SWMM's continuity)
    flooding = mb.cso - kpis.cso_to_outfalls + mb.other_flooding
    swmm = kpis.continuity["flooding_loss"]
    assert abs(flooding - swmm) <= 0.02 * swmm + slack, (flooding, swmm)


def test_a_network_without_controlled_tanks_runs_static_and_refuses_an_mpc(
    tmp_path: Path,
) -> None:
    """pyswmm's model_rain: its one tank drains through a conduit (uncontrolled), it has no
    inflow point the MPC could read: the static run works, an MPC is refused by name."""
    network = CASES["model_rain"][0](tmp_path)
    for name in ("mpc", "ccmpc"):
        with pytest.raises(ParamError, match="controller: network model_rain has no controlled"):
            run(RunParams(network=network, controller=name), tmp_path / "w")
