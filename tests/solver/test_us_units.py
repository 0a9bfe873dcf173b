"""A SWMM model in any flow units is read and run in SI, converted once at the boundary
(solver/swmm/units.py): SWMM reads every length of a CFS, GPM or MGD model in ft, every area in
ft2, every volume in ft3 (and a model without FLOW_UNITS in CFS), a weir's coefficient for ft
and cfs, and gives the flows of an LPS model in L/s.

The US twins of the SI test models (tests/solver/us_models.py, written with their own
constants) are the same networks: built, they are the same tanks and outlets, and run, the
same volumes within SWMM's own rounding (its ft-to-m factors, 0.552 for sqrt(0.3048))."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from solver.formats.observations import UNITS as OBS_UNITS
from solver.formats.resampling import INFLOW_UNITS, RAIN_UNITS, convert
from solver.network import Network, check, load_network
from solver.plant import RunParams
from solver.plant.simulation import run
from solver.swmm import ModelUnits, flow_units_of, read_inp, read_sections, si_sections
from solver.swmm.units import UNITS, accepted, factor
from tests.solver.us_models import us_twin

DATA = Path(__file__).parent / "data"
#: the volume KPIs compared (m3)
VOLUMES = ("total", "wwtp", "creek", "cso_to_outfalls")


def _twin(tmp_path: Path, name: str, flow_units: str) -> Path:
    us_twin(DATA / f"{name}.inp", tmp_path / f"{name}.inp", flow_units)
    shutil.copy(DATA / f"{name}.toml", tmp_path / f"{name}.toml")
    return tmp_path / f"{name}.toml"


def _same_tanks(a: Network, b: Network) -> None:
    for ta, tb in zip(a.tanks, b.tanks, strict=True):
        assert ta.name == tb.name
        assert tb.max_depth == pytest.approx(ta.max_depth, rel=1e-6)
        assert tb.area == pytest.approx(ta.area, rel=1e-6)
        assert tb.max_volume == pytest.approx(ta.max_volume, rel=1e-6)
        for frac in (0.3, 1.0):  # the outlet's flow fully open, part full and full
            qa = ta.orifice.flow(1.0, frac * ta.max_depth)
            assert tb.orifice.flow(1.0, frac * tb.max_depth) == pytest.approx(qa, rel=1e-6)
    for la, lb in zip(a.limits, b.limits, strict=True):
        assert lb.max_flow == pytest.approx(la.max_flow, rel=1e-6)


@pytest.mark.parametrize(
    ("name", "flow_units", "controller"),
    [
        ("weirtank", "CFS", "static"),  # a weir (its coefficient: sqrt(ft)), a side orifice
        ("weirtank", "GPM", "mpc"),
        ("pumptank", "MGD", "static"),  # a PUMP4 curve in MGD, FUNCTIONAL storage
        ("pumptank", "CFS", "mpc"),
    ],
)
def test_a_us_twin_is_the_same_network_in_si(
    tmp_path: Path, name: str, flow_units: str, controller: str
) -> None:
    desc = _twin(tmp_path, name, flow_units)
    assert not [p for p in check(desc) if p.severity.name == "ERROR"]
    si, us = load_network(str(DATA / f"{name}.toml")), load_network(str(desc))
    _same_tanks(si, us)
    a = run(RunParams(network=str(DATA / f"{name}.toml"), controller=controller), tmp_path / "si")
    b = run(RunParams(network=str(desc), controller=controller), tmp_path / "us")
    ka, kb = a.kpis.to_dict(), b.kpis.to_dict()
    for key in VOLUMES:
        if key in ka:
            assert kb[key] == pytest.approx(ka[key], rel=1e-3, abs=0.5), key
    # the tanks' volumes and the outlets' flows as the controller saw them, step by step
    names = [k for k in a.traces if k.startswith(("V_", "realized_")) and "mean" not in k]
    assert len(names) == len(si.tanks) + len([t for t in si.tanks if t.controlled])
    for trace in names:
        peak = float(abs(a.traces[trace]).max())
        assert abs(b.traces[trace] - a.traces[trace]).max() <= 2e-3 * peak + 1e-6, trace


def test_an_lps_model_reads_its_flows_in_m3_per_s(tmp_path: Path) -> None:
    """theta with FLOW_UNITS LPS is the same model (its inputs carry no flow): SWMM answers in
    L/s, the project reads m3/s."""
    src = Path(load_network("theta").inp_path)
    text = src.read_text()
    lps = text.replace("FLOW_UNITS           CMS", "FLOW_UNITS           LPS")
    assert lps != text
    (tmp_path / "theta.inp").write_text(lps)
    shipped = Path(__file__).resolve().parents[2] / "solver/network/shipped/theta.toml"
    toml = shipped.read_text().replace('inp = "pystorms:theta"', 'inp = "theta.inp"')
    (tmp_path / "theta.toml").write_text(toml)
    a = run(RunParams(network="theta", controller="static"), tmp_path / "cms")
    b = run(RunParams(network=str(tmp_path / "theta.toml"), controller="static"), tmp_path / "l")
    assert b.kpis.wwtp == pytest.approx(a.kpis.wwtp, rel=1e-6)
    for trace in ("realized_1", "realized_2", "V_P1", "V_P2"):  # read as L/s: 1000 times more
        assert abs(b.traces[trace] - a.traces[trace]).max() < 5e-4 * float(a.traces[trace].max())


def test_the_factors() -> None:
    us = ModelUnits("CFS")
    assert us.us and us.factor("length") == 0.3048 and us.unit("volume") == "ft3"
    assert us.to_si(1.0, "volume") == pytest.approx(0.028316846592)
    assert ModelUnits("MGD").to_si(1.0, "flow") == pytest.approx(0.0438126364)
    assert ModelUnits("GPM").to_si(1.0, "flow") == pytest.approx(6.30901964e-5)
    assert ModelUnits("MLD").to_si(86.4, "flow") == pytest.approx(1.0)
    assert (
        ModelUnits("LPS").factor("length") == 1.0 and ModelUnits("LPS").to_si(1.0, "flow") == 1e-3
    )
    # a weir's 3.33 (ft^0.5/s) is SWMM's SI 1.84 (m^0.5/s)
    assert us.to_si(3.33, "weir_coefficient") == pytest.approx(1.8385, abs=1e-4)
    assert us.to_si(1.0, "rain") == 25.4 and us.to_si(1.0, "catchment_area") == pytest.approx(
        0.40468564224
    )
    assert ModelUnits("CMS").identity and not ModelUnits("LPS").identity
    with pytest.raises(ValueError, match="unknown FLOW_UNITS 'CUMECS'"):
        ModelUnits("CUMECS")
    assert math.isclose(UNITS["Mgal"][1], 3785.411784)


def test_the_inp_rows_in_si(tmp_path: Path) -> None:
    """A FUNCTIONAL storage A = a d^b + c in ft: a scales by ft^(2-b), c by ft2; TABULAR
    curves by ft and ft2; pump curves' flows by the flow unit, PUMP1's x by ft3."""
    sections = {
        "OPTIONS": [["FLOW_UNITS", "CFS"]],
        "STORAGE": [["S", "10", "8", "0", "FUNCTIONAL", "2", "0.5", "100", "0"]],
        "CURVES": [
            ["C", "Storage", "0", "100"],
            ["C", "2", "200"],
            ["P", "Pump1", "100", "1"],
        ],
        "WEIRS": [["W", "S", "J", "TRANSVERSE", "1", "3.33", "NO", "0", "0"]],
        "XSECTIONS": [["W", "RECT_OPEN", "2", "4", "0", "0"], ["X", "CUSTOM", "2", "SHAPE1"]],
    }
    si = si_sections(sections)
    ft = 0.3048
    row = si["STORAGE"][0]
    assert [float(x) for x in row[1:4]] == pytest.approx([10 * ft, 8 * ft, 0.0])
    d = 3.0  # m: the area there in m2 equals the ft formula's at d / ft, times ft2
    a, b, c = (float(x) for x in row[5:8])
    assert a * d**b + c == pytest.approx((2 * (d / ft) ** 0.5 + 100) * ft**2)
    assert [float(x) for x in si["CURVES"][1][1:]] == pytest.approx([2 * ft, 200 * ft**2])
    assert [float(x) for x in si["CURVES"][2][2:]] == pytest.approx([100 * ft**3, ft**3])
    assert float(si["WEIRS"][0][5]) == pytest.approx(3.33 * ft**0.5)
    assert si["XSECTIONS"][1][3] == "SHAPE1"
    assert sections["STORAGE"][0][1] == "10"  # the rows read are not changed
    cms = {"OPTIONS": [["FLOW_UNITS", "CMS"]], "STORAGE": sections["STORAGE"]}
    assert si_sections(cms) is cms  # a CMS model passes as it is


def test_unknown_flow_units_are_refused_and_none_is_cfs(tmp_path: Path) -> None:
    inp = us_twin(DATA / "weirtank.inp", tmp_path / "weirtank.inp", "CFS")
    shutil.copy(DATA / "weirtank.toml", tmp_path / "weirtank.toml")
    text = inp.read_text()
    inp.write_text(text.replace("FLOW_UNITS  CFS", "FLOW_UNITS  CUMECS"))
    [unit] = [p for p in check(tmp_path / "weirtank.toml") if p.path == "inp"]
    assert "weirtank.inp:6: [OPTIONS] FLOW_UNITS: unknown FLOW_UNITS 'CUMECS'" in unit.message
    assert "SWMM knows CFS, GPM, MGD, CMS, LPS, MLD" in unit.message
    inp.write_text(text.replace("FLOW_UNITS  CFS", ""))
    assert flow_units_of(read_sections(inp)) == "CFS"  # SWMM 5's default
    assert read_inp(inp).us_units
    assert not [p for p in check(tmp_path / "weirtank.toml") if p.severity.name == "ERROR"]


def test_uploads_accept_us_units() -> None:
    assert factor("ft", "length") == 0.3048 and factor("IN", "length") == 0.0254
    assert factor("cfs", "flow") == pytest.approx(0.028316846592)
    assert factor("mgd", "flow") == pytest.approx(0.0438126364)
    assert factor("in/h", "rain") == 25.4 and factor("gal", "volume") == pytest.approx(
        3.785e-3, rel=1e-3
    )
    assert factor("ft", "flow") is None
    assert list(accepted("flow"))[0] == "m3/s"
    # the tables observations and forecasts read
    assert OBS_UNITS["depth"][1]["ft"] == 0.3048 and OBS_UNITS["volume"][1]["gal"] == 3.785411784e-3
    assert OBS_UNITS["flow"][1]["MGD"] == pytest.approx(0.0438126364)
    assert OBS_UNITS["rain"] == ("mm/h", {"mm/h": 1.0, "mm/hr": 1.0, "in/h": 25.4, "in/hr": 25.4})
    cfs = convert(np.array([1.0, 2.0]), "CFS", INFLOW_UNITS, 300.0)
    assert cfs is not None and cfs.tolist() == pytest.approx([0.028316846592, 0.056633693184])
    inches = convert(np.array([0.1]), "in", RAIN_UNITS, 300.0)  # 0.1 in in 5 minutes
    assert inches is not None and inches[0] == pytest.approx(30.48)


def test_display_units_us_show_ft3_and_cfs_and_store_si(tmp_path: Path) -> None:
    """``display_units = "us"``: the report tables (what simulate prints) in ft3 and cfs, the
    API's network in SI with its display units beside; the KPIs stay m3."""
    from backend.api.serializers import network_out

    desc = _twin(tmp_path, "weirtank", "CFS")
    text = desc.read_text().replace('name = "weirtank"', 'name = "weirtank"\ndisplay_units = "us"')
    desc.write_text(text)
    net = load_network(str(desc))
    assert net.display_units == "us"
    params = RunParams(network=str(desc), controller="static")
    result = run(params, tmp_path / "w")
    report = result.report(params)
    md = report.to_markdown()
    assert "**CSO volume (ft3)**" in md and "**Volume balance (ft3)**" in md and "(m3)" not in md
    assert "spilling: > 0.0353 cfs" in md
    ft3 = 0.3048**3
    assert report.wwtp.value("WWTP Vol.", 0) == pytest.approx(result.kpis.wwtp / ft3)
    assert report.table("balance").value("Residual %", 0) == pytest.approx(
        result.kpis.accounting()["residual_pct"]
    )
    out = network_out(net)
    assert (
        out["units"]["volume"] == "m3" and out["tanks"][0]["max_volume"] == net.tanks[0].max_volume
    )
    assert out["display_units"] == "us"
    assert out["display"]["volume"] == {"unit": "ft3", "per_unit": pytest.approx(ft3)}
    assert out["display"]["flow"]["unit"] == "cfs" and out["display"]["length"]["unit"] == "ft"
    si = network_out(load_network("theta"))
    assert si["display_units"] == "si" and si["display"]["volume"] == {
        "unit": "m3",
        "per_unit": 1.0,
    }
    desc.write_text(text.replace('display_units = "us"', 'display_units = "imperial"'))
    [bad] = [p for p in check(desc) if p.path == "display_units"]
    assert bad.message == "unknown display units, got 'imperial'" and bad.allowed == '"si" or "us"'


def test_the_twin_reads_depths_and_rain_in_si(tmp_path: Path) -> None:
    """What the digital twin's sensors show (SWMM's node depth and gauge intensity, read
    straight from the engine) of the CFS twin is the SI model's: m and mm/h."""
    from solver.plant import Plant

    desc = _twin(tmp_path, "weirtank", "CFS")
    readings = []
    for toml in (DATA / "weirtank.toml", desc):
        net = load_network(str(toml))
        with Plant(net, "model", tmp_path / net.inp_path.stem) as plant:
            for _ in range(8):  # 40 minutes into the storm
                plant.advance()
            readings.append(plant.observe())
    si, us = readings
    assert si.rain["G1"] > 10.0 and us.rain["G1"] == pytest.approx(si.rain["G1"], rel=1e-6)
    for tank in ("T1", "T2"):
        assert si.depth[tank] > 0.1
        assert us.depth[tank] == pytest.approx(si.depth[tank], rel=2e-3)
        assert us.volume[tank] == pytest.approx(si.volume[tank], rel=2e-3)
