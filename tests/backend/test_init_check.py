"""``network init`` and ``network check`` are one model (issue 26).

On every SWMM model within the tests' reach (the shipped networks' sources, the test models,
pyswmm's test models with a storage unit, pystorms' CMS networks, and synthetic ones), either
init refuses it (exit 2, every reason naming the model's element, nothing written), or check
accepts init's draft as written (exit 0) and reports the very volumes, depths, areas, outflows
and limits init printed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from backend.cli import app
from tests.solver.chained_models import (
    pump_into_dead_end,
    pumptank_chained,
    pyswmm_model,
    relabelled_cms,
    weirtank_chained,
)

runner = CliRunner()
DATA = Path(__file__).resolve().parents[1] / "solver" / "data"
#: a tank's numbers as both commands print them (Tank.figures)
FIGURES = re.compile(
    r"^\s+(\S+)\s+([\d.]+) m3, depth ([\d.]+) m, area ([\d.]+(?:\.\.[\d.]+)?) m2,"
    r" max outflow ([\d.]+) m3/s$"
)
LIMIT = re.compile(r"^\s+limit: link (\S+) <= (\S+) m3/s")
#: how a refusal names what of the model it is about
ELEMENT = re.compile(r"tank \S+:|\[OPTIONS\] FLOW_UNITS|\[STORAGE\]|inflow of \S+|\.inp:\d+:")


#: model -> what must happen: "ok" (check accepts the draft) or a text the refusal names
MODELS: dict[str, str] = {
    "pystorms:theta": "ok",
    "pystorms:zeta": "ok",  # Astlingen's model
    "weirtank": "ok",
    "pumptank": "ok",
    "chained": "ok",
    "pumpchained": "ok",
    "deadend": "tank SU1: no link leaves it (filled by pump P1)",
    "model_constantinflow_constanteffluent": "ok",  # no rain gauge
    "model_rain": "ok",  # a MaxFlow-less limit on an uncontrolled tank's conduit
    "gamma_cms": "ok",  # the tank of 1,048,170 (init) and 942,563 (check)
    "epsilon_cms": "ok",  # weirs after a conduit; inflow w8 measured at weir ISD009
    "pystorms:gamma": "ok",  # CFS, read in SI
    "pystorms:epsilon": "ok",  # CFS, read in SI
    "pystorms:alpha": "no [STORAGE] nodes",
    "pystorms:beta": "tank ST0: orifice R0: only rectangular orifices are supported",
    "pystorms:delta": "tank basin_C: no orifice, weir or pump leaves it",
    "model_storage_pump": "tank SU1: no link leaves it (filled by pump P1)",  # CFS
    "model_storage_pump_MGD": "tank SU1: no link leaves it (filled by pump P1)",  # MGD
    "model_full_features": "model_full_features.inp:",
    "model_bad_input_1": "model_bad_input_1.inp:",
}


def model_of(name: str, tmp_path: Path) -> str:
    if name.startswith("pystorms:"):
        return name
    if name in ("weirtank", "pumptank"):
        return str(DATA / f"{name}.inp")
    if name == "chained":
        return str(weirtank_chained(tmp_path))
    if name == "pumpchained":
        return str(pumptank_chained(tmp_path))
    if name.endswith("_cms"):
        return str(relabelled_cms(name.removesuffix("_cms"), tmp_path))
    if name == "deadend":
        return str(pump_into_dead_end(tmp_path))
    return str(pyswmm_model(name))


def numbers(stdout: str) -> tuple[dict[str, tuple[str, ...]], dict[str, str]]:
    tanks = {m.group(1): m.groups()[1:] for ln in stdout.splitlines() if (m := FIGURES.match(ln))}
    limits = {m.group(1): m.group(2) for ln in stdout.splitlines() if (m := LIMIT.match(ln))}
    return tanks, limits


@pytest.mark.parametrize("name", list(MODELS))
def test_init_then_check_agree_or_init_refuses_naming_the_element(name, tmp_path):
    model = model_of(name, tmp_path)
    out = tmp_path / "net.toml"
    init = runner.invoke(app, ["network", "init", model, "--out", str(out)])
    expected = MODELS[name]
    if init.exit_code != 0:
        assert expected != "ok", init.output
        assert init.exit_code == 2 and not out.exists(), init.output
        reasons = [ln for ln in init.stderr.splitlines() if ln.startswith("Error:")]
        assert reasons and all(ELEMENT.search(r) for r in reasons[:-1] or reasons), reasons
        if expected is not None:
            assert expected in init.stderr
        return
    assert expected in ("ok", None), init.output
    check = runner.invoke(app, ["network", "check", str(out)])
    assert check.exit_code == 0, check.output
    drafted, drafted_limits = numbers(init.stdout)
    checked, checked_limits = numbers(check.stdout)
    text = out.read_text()
    tanks = re.findall(r'^\[\[tanks\]\]\nname = "([^"]+)"', text, re.MULTILINE)
    assert set(drafted) == set(tanks) and drafted == checked
    assert drafted_limits == checked_limits
    for tank, (volume, depth, area, flow) in drafted.items():  # the file's comments too
        comment = f"{volume} m3, depth {depth} m, area {area} m2, max outflow {flow} m3/s"
        assert re.search(rf'^name = "{re.escape(tank)}" .*{re.escape(comment)}', text, re.M)


def test_a_chained_weir_and_orifice_are_the_tanks_outlets(tmp_path):
    """The structures after a conduit are the outlets (not the overflow weir beside the
    conduit), and the tank is full at that overflow weir's crest (2.6 m, as weirtank's T1)."""
    out = tmp_path / "net.toml"
    init = runner.invoke(
        app, ["network", "init", str(weirtank_chained(tmp_path)), "--out", str(out)]
    )
    assert init.exit_code == 0, init.output
    assert "transverse weir W1 after conduits C4 (controlled) -> T2" in init.stdout
    assert "side orifice O2 after conduits C3 (controlled) -> WWTP" in init.stdout
    assert numbers(init.stdout)[0]["T1"][:2] == ("1456.0", "2.600")
    assert "controlled outlets: O2, W1" in init.stdout


def test_init_refuses_a_pump_into_a_dead_end_and_writes_nothing(tmp_path):
    out = tmp_path / "net.toml"
    res = runner.invoke(
        app, ["network", "init", str(pump_into_dead_end(tmp_path)), "--out", str(out)]
    )
    assert res.exit_code == 2 and not out.exists()
    assert "deadend.inp: tank SU1: no link leaves it (filled by pump P1)" in res.stderr
    assert "nothing written" in res.stderr


def test_init_drafts_a_us_model_in_si(tmp_path):
    """pystorms' gamma is in CFS: its tank 1 of 942,563 ft3 (the issue's) is 26,690 m3 at a
    depth of 10 ft (3.048 m), and the draft says the model was converted."""
    out = tmp_path / "net.toml"
    res = runner.invoke(app, ["network", "init", "pystorms:gamma", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "gamma: 11 tanks from gamma.inp (in CFS, read in SI)" in res.stdout
    assert numbers(res.stdout)[0]["1"][:2] == ("26690.4", "3.048")
    assert "# The model is in CFS (lengths in ft, areas in ft2, volumes in ft3, flows in cfs)" in (
        out.read_text()
    )


def test_check_lists_every_problem_of_a_description_in_one_run_on_stdout(tmp_path):
    """Schema, model names and what the builder refuses, together: nothing waits for a second
    run (the builder used to raise at its first refusal, and only once the schema passed)."""
    text = (DATA / "weirtank.toml").read_text()
    for old, new in (
        ('inp = "weirtank.inp"', f'inp = "{(DATA / "weirtank.inp").as_posix()}"'),
        ("dt = 300 ", "dt = -5  "),  # schema
        ('gauges = ["G1"]', 'gauges = ["G9"]'),  # a name the model does not have
        (
            'orifice = "W1"                  # weir TRANSVERSE\ncontrolled = true',
            'orifice = "W1"\ncontrolled = false',
        ),
        ('subcatchments = ["S2"]', 'links = ["C2"]'),  # drains to the plant, not to a tank
        ('link = "C2"', 'link = "C1"'),  # carries T1's outflow, now uncontrolled
    ):
        assert old in text, old
        text = text.replace(old, new, 1)
    desc = tmp_path / "bad.toml"
    desc.write_text(text)
    lines = text.splitlines()

    def line(needle: str) -> int:
        return next(i for i, s in enumerate(lines, start=1) if needle in s)

    res = runner.invoke(app, ["network", "check", str(desc)])
    assert res.exit_code == 2
    errors = [ln for ln in res.stdout.splitlines() if ": error: " in ln]
    want = {
        "dt": line("dt = -5"),
        "gauges[0]": line('gauges = ["G9"]'),
        "inflows[0]": line('name = "w1"') - 1,  # the table's line
        "limits[0].link": line('link = "C1"'),
    }
    for key, n in want.items():
        assert any(f"error: line {n}: {key}:" in e for e in errors), (key, errors)
    assert len(errors) == len(want), errors
    assert (
        "drain to one tank (C2 -> WWTP)" in res.stdout and "carries the outflow of T1" in res.stdout
    )
    assert f"{len(want)} problem(s)" in res.stderr


def test_a_tank_with_a_schema_error_is_still_followed_from_its_outlet(tmp_path):
    """T1's ``controlled`` is not a boolean and its outlet OW1 drains to the creek: both in one
    run (the builder takes the tank as far as its name and outlet are valid)."""
    text = (DATA / "weirtank.toml").read_text()
    old = 'orifice = "W1"                  # weir TRANSVERSE\ncontrolled = true'
    assert old in text
    text = text.replace(old, 'orifice = "OW1"\ncontrolled = "yes"').replace(
        'inp = "weirtank.inp"', f'inp = "{(DATA / "weirtank.inp").as_posix()}"'
    )
    desc = tmp_path / "bad.toml"
    desc.write_text(text)
    res = runner.invoke(app, ["network", "check", str(desc)])
    assert res.exit_code == 2
    errors = [ln.split(": error: ", 1)[1] for ln in res.stdout.splitlines() if ": error: " in ln]
    assert any("tanks[1].controlled: Input should be a valid boolean" in e for e in errors)
    assert any(
        "tanks[1].orifice: drains to outfall 'CREEK', not the treatment plant 'WWTP'" in e
        for e in errors
    ), errors
