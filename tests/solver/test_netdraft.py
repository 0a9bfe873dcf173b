"""Drafting a network description from any SWMM model (pystorms' models as the examples)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import pytest

from solver.network import check, draft_network, errors, measure_delays
from solver.swmm import InpParseError


def pystorms_models() -> list[str]:
    return sorted(
        p.name.removesuffix(".inp")
        for p in resources.files("pystorms.networks").iterdir()
        if p.name.endswith(".inp")
    )


def model_path(name: str) -> Path:
    return Path(str(resources.files("pystorms.networks") / f"{name}.inp"))


def shipped(name: str) -> dict:
    return tomllib.loads((resources.files("solver.network.shipped") / f"{name}.toml").read_text())


@pytest.mark.parametrize("name", pystorms_models())
def test_every_pystorms_model_drafts_a_valid_description_or_says_why_not(name, tmp_path):
    draft = draft_network(model_path(name), inp_spec=f"pystorms:{name}")
    done = draft.finish()
    if done.network is None:  # refused, each reason naming what of the model
        assert done.refusals and done.text == "" or done.refusals
        return
    tomllib.loads(done.text)  # always well-formed TOML
    out = tmp_path / f"{name}.toml"
    out.write_text(done.text, encoding="utf-8")
    assert errors(check(out)) == []
    summary = draft.summary(done.network)
    assert all(t.name in summary for t in draft.tanks)


def test_zeta_draft_matches_the_astlingen_description():
    draft = draft_network(model_path("zeta"), inp_spec="pystorms:zeta", name="astlingen")
    ref = shipped("astlingen")
    got = tomllib.loads(draft.to_toml())
    assert [t["name"] for t in got["tanks"]] == [t["name"] for t in ref["tanks"]]
    assert [t["orifice"] for t in got["tanks"]] == [t["orifice"] for t in ref["tanks"]]
    assert got["wwtp_outfall"] == ref["wwtp_outfall"]
    assert got["gauges"] == ref["gauges"] and got["event_series"] == ref["event_series"]
    assert [f["links"] for f in got["inflows"]] == [f["links"] for f in ref["inflows"]]
    assert [c["name"] for c in got["csos"]] == [c["name"] for c in ref["csos"]]
    assert {t.name: t.downstream for t in draft.tanks} == {
        "T1": "WWTP",
        "T2": "T1",
        "T3": "T1",
        "T4": "T1",
        "T5": "T1",
        "T6": "T3",
    }
    assert {t.name: round(t.volume) for t in draft.tanks} == {
        "T1": 700,
        "T2": 1000,
        "T3": 2600,
        "T4": 500,
        "T5": 500,
        "T6": 600,
    }
    # Delays: full-flow travel times (151-219 s) round to 1 step; the paper's are 1..3 steps.
    # The travel time is a lower bound of the paper's delay; they agree for T2 only.
    drafted = {t["name"]: t.get("delay") for t in got["tanks"]}
    paper = {t["name"]: t.get("delay") for t in ref["tanks"]}
    assert all(drafted[n] is not None and 1 <= drafted[n] <= paper[n] for n in paper if paper[n])
    assert [n for n in paper if paper[n] and drafted[n] == paper[n]] == ["T2"]
    # not inferable from the .inp: which outlets are operated and where overflows go
    assert sum(t.controlled for t in draft.tanks) == 6  # Astlingen operates 4 (V2, V3, V4, V6)
    assert {t["receiving"] for t in got["tanks"]} == {"flooding"}


def test_theta_draft():
    draft = draft_network(model_path("theta"), inp_spec="pystorms:theta")
    got = tomllib.loads(draft.to_toml())
    assert [(t["name"], t["orifice"], t["controlled"]) for t in got["tanks"]] == [
        ("P1", "1", True),
        ("P2", "2", True),
    ]
    assert got["wwtp_outfall"] == "O" and got["gauges"] == ["1"] and "event_series" not in got
    assert [(f["subcatchments"], f.get("links")) for f in got["inflows"]] == [
        (["SC1"], None),
        (["3"], None),
    ]
    assert [lim["link"] for lim in got["limits"]] == ["8"]  # the downstream flow limit's link
    assert all(t.downstream == "WWTP" and t.volume == pytest.approx(2000) for t in draft.tanks)
    done = draft.finish()
    assert done.network is not None and "TODO" in done.text
    assert "WWTP (TO CHECK): O" in draft.summary(done.network)


def test_theta_delays_measured_by_lagged_correlation(tmp_path):
    draft = draft_network(model_path("theta"))
    fits = {f.tank: f for f in measure_delays(draft, workdir=tmp_path)}
    assert set(fits) == {"P1", "P2"}
    for f in fits.values():
        assert f.downstream == "8" and f.corr_best > 0.9
        assert f.agrees  # both well under one 300 s step
    assert (tmp_path / "theta.inp").exists()  # SWMM ran on a copy, never next to the model


def test_broken_inp_gives_the_parser_message_with_its_line(tmp_path):
    lines = model_path("theta").read_text().splitlines()
    n = next(i for i, s in enumerate(lines) if s.startswith("9 ") and "P2J" in s)
    lines[n] = lines[n].replace("400", "four-hundred")
    broken = tmp_path / "broken.inp"
    broken.write_text("\n".join(lines) + "\n")
    with pytest.raises(InpParseError, match=rf"broken.inp:{n + 1}: \[CONDUITS\] length"):
        draft_network(broken)
    desc = tmp_path / "net.toml"
    desc.write_text(draft_network(model_path("theta"), inp_spec="broken.inp").to_toml())
    (p,) = errors(check(desc))
    assert p.path == "inp" and f"broken.inp:{n + 1}:" in p.message


def test_an_overflow_weirs_outfall_is_drafted_as_an_overflow_structure():
    data = Path(__file__).parent / "data"
    draft = draft_network(data / "weirtank.inp", inp_spec="weirtank.inp")
    assert draft.csos == [("CREEK", "OW1", "CREEK")]
    text = draft.to_toml()
    got = tomllib.loads(text)
    assert got["csos"] == [{"name": "CREEK", "label": "OW1", "receiving": "CREEK"}]
    assert set(got["receiving_waters"]) == {"flooding", "CREEK"}
    assert text.endswith("\n") and not text.endswith("\n\n")  # one final newline


def test_a_tank_drained_by_a_conduit_only_is_drafted_uncontrolled():
    data = Path(__file__).parent / "data"
    draft = draft_network(data / "pumptank.inp", inp_spec="pumptank.inp")
    t2 = next(t for t in draft.tanks if t.name == "T2")
    assert t2.outlet is None and not t2.controlled and draft.cannot == []
    assert "Manning flow of the one conduit" in draft.to_toml()
