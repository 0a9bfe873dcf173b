"""KPIs and report parsing: pure, no SWMM run."""

from __future__ import annotations

import math

import pytest

from solver.evaluation import (
    KPIs,
    compute_kpis,
    cso_percent_change,
    overflow_priority,
    percent_change,
    weighted_cost,
    wwtp_percent_change,
)
from solver.network import Network
from solver.swmm import ReportError, parse_report

# An excerpt of the .rpt SWMM 5.2.4 writes for the static oct2005 run (CMS units).
REPORT = """
  EPA STORM WATER MANAGEMENT MODEL - VERSION 5.2 (Build 5.2.4)

  WARNING 04: minimum elevation drop used for Conduit C99

  **************************        Volume         Depth
  Runoff Quantity Continuity     hectare-m            mm
  **************************     ---------       -------
  Total Precipitation ......        10.067        55.866
  Surface Runoff ...........        10.181        56.496
  Continuity Error (%) .....        -1.245


  **************************        Volume        Volume
  Flow Routing Continuity        hectare-m      10^6 ltr
  **************************     ---------     ---------
  Dry Weather Inflow .......         3.038        30.377
  Wet Weather Inflow .......        10.180       101.805
  Groundwater Inflow .......         0.000         0.000
  RDII Inflow ..............         0.000         0.000
  External Inflow ..........         0.000         0.000
  External Outflow .........         5.160        51.599
  Flooding Loss ............         8.047        80.476
  Evaporation Loss .........         0.000         0.000
  Exfiltration Loss ........         0.000         0.000
  Initial Stored Volume ....         0.000         0.000
  Final Stored Volume ......         0.045         0.449
  Continuity Error (%) .....        -0.259


  ***************************
  Time-Step Critical Elements
  ***************************
  Link C15 (12.53%)


  *********************
  Node Flooding Summary
  *********************

  Flooding refers to all water that overflows a node, whether it ponds or not.
  --------------------------------------------------------------------------
                                                             Total   Maximum
                                 Maximum   Time of Max       Flood    Ponded
                        Hours       Rate    Occurrence      Volume     Depth
  Node                 Flooded       CMS   days hr:min    10^6 ltr    Meters
  --------------------------------------------------------------------------
  J1                      0.04     0.274      1  04:45       0.018     5.000
  CSO7                    3.16     0.462      0  18:55       1.426     0.000
  T1                     19.53     6.741      1  04:49      26.874     0.000


  ***********************
  Outfall Loading Summary
  ***********************

  -----------------------------------------------------------
                         Flow       Avg       Max       Total
                         Freq      Flow      Flow      Volume
  Outfall Node           Pcnt       CMS       CMS    10^6 ltr
  -----------------------------------------------------------
  Out_to_WWTP           99.84     0.156     0.271      51.599
  -----------------------------------------------------------
  System                99.84     0.156     0.271      51.599
"""

LABELS = ["T1", "T2", "T3", "T4", "T5", "T6", "P7", "P8", "P9", "P10"]
NODES = ["T1", "T2", "T3", "T4", "T5", "T6", "CSO7", "CSO8", "CSO9", "CSO10"]


def test_parse_report_reads_continuity_flooding_and_outfalls() -> None:
    rep = parse_report(REPORT)
    c = rep.continuity
    assert c["dry_weather_inflow"] == pytest.approx(30377.0)
    assert c["wet_weather_inflow"] == pytest.approx(101805.0)
    assert c["external_outflow"] == pytest.approx(51599.0)
    assert c["flooding_loss"] == pytest.approx(80476.0)
    assert c["initial_stored_volume"] == 0.0
    assert c["final_stored_volume"] == pytest.approx(449.0)
    assert c["continuity_error_pct"] == pytest.approx(-0.259)
    assert rep.runoff_continuity_error_pct == pytest.approx(-1.245)
    assert rep.flooding == pytest.approx({"J1": 18.0, "CSO7": 1426.0, "T1": 26874.0})
    assert rep.outfalls == pytest.approx({"Out_to_WWTP": 51599.0})
    assert rep.warnings == ["WARNING 04: minimum elevation drop used for Conduit C99"]
    assert rep.errors == []


def test_parse_report_errors_and_missing_sections() -> None:
    rep = parse_report("\n  ERROR 209: undefined object JXX at line 161 of [CONDUIT] section:\n")
    assert rep.errors and "ERROR 209" in rep.errors[0]
    with pytest.raises(ReportError, match="Flow Routing Continuity"):
        parse_report("nothing here")
    no_flood = REPORT.replace("Node Flooding Summary", "Something Else")
    assert parse_report(no_flood).flooding == {}


def test_compute_kpis_sums_by_receiving_water(network: Network) -> None:
    flooding = {node: float(10 * (i + 1)) for i, node in enumerate(NODES)}
    flooding.update({"J15": 5.0, "J1": 0.0})
    k = compute_kpis(network, flooding, wwtp=1000.0, continuity={"continuity_error_pct": 0.1})
    assert list(k.cso) == LABELS
    assert k.cso["P7"] == 70.0 and k.cso["P10"] == 100.0
    # river = T1..T5, CSO8, CSO10; creek = T6, CSO7, CSO9
    assert k.river == pytest.approx(10 + 20 + 30 + 40 + 50 + 80 + 100)
    assert k.creek == pytest.approx(60 + 70 + 90)
    assert k.total == pytest.approx(k.river + k.creek)
    assert k.other_flooding == {"J15": 5.0}  # J1 did not flood
    assert k.flooding == pytest.approx(k.total + 5.0)
    assert k.wwtp == 1000.0
    assert k.weighted_cost == pytest.approx(weighted_cost(network, k.cso, 1000.0))


def test_weighted_cost_uses_the_mpc_weights(network: Network) -> None:
    cso = dict.fromkeys(LABELS, 0.0)
    assert weighted_cost(network, cso, 100.0) == pytest.approx(-100.0)  # wwtp_flow = -1
    cso["T6"] = 2.0  # 2 per m3 of any overflow
    assert weighted_cost(network, cso, 0.0) == pytest.approx(2.0 * 2.0)
    assert overflow_priority(network, cso) == pytest.approx(2.0 * 10000)  # W_T6
    cso = dict.fromkeys(LABELS, 0.0) | {"P8": 3.0}  # pipe CSO: no tank priority
    assert weighted_cost(network, cso, 0.0) == pytest.approx(6.0)
    assert overflow_priority(network, cso) == 0.0
    with pytest.raises(ValueError, match="missing"):
        weighted_cost(network, {"T1": 1.0}, 0.0)


def test_percent_change_sign_conventions() -> None:
    assert cso_percent_change(80.0, 100.0) == pytest.approx(20.0)  # less overflow: positive
    assert cso_percent_change(120.0, 100.0) == pytest.approx(-20.0)
    assert percent_change(80.0, 100.0) == cso_percent_change(80.0, 100.0)
    assert wwtp_percent_change(110.0, 100.0) == pytest.approx(10.0)  # more to the plant: positive
    assert wwtp_percent_change(90.0, 100.0) == pytest.approx(-10.0)
    assert cso_percent_change(0.0, 0.0) == 0.0
    assert math.isnan(cso_percent_change(1.0, 0.0))


def test_kpis_round_trip(network: Network) -> None:
    k = compute_kpis(network, dict.fromkeys(NODES, 1.5) | {"J15": 2.0}, 7.0, {"x": 1.0})
    again = KPIs.from_dict(k.to_dict())
    assert again == k
    minimal = KPIs.from_dict({"cso": {"T1": 1}, "river": 1, "creek": 0, "total": 1, "wwtp": 2})
    assert minimal.other_flooding == {} and minimal.continuity == {}
