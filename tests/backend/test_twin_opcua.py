"""The digital twin through the plant's protocol: ``ccmpc twin --via opcua ENDPOINT`` hosts an
OPC UA server with SWMM's tank volumes and its outlets' setpoints and feedback, ``ccmpc
gateway`` (on the service's clock) connects that server to a real ``ccmpc serve``, and the
KPIs equal ``ccmpc simulate``'s with the same controller within 1 %.

The event is a window of oct2005 (its first storm, 18:00 to 22:00 on the 19th: 48 control
steps) so the three processes finish in well under a minute: a copy of the Astlingen
description whose model's gauge series of oct2005 keep only that window. Not identical to the
closed loop for the same reasons as ``test_twin_e2e`` (the service plans each step from what it
stored); the levels reach it as volumes, exactly as read (OPC UA Double), stamped with the
model time by the twin (the gateway's ``timestamps = "source"``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from solver.network import load_network
from tests.backend.gateway_helpers import OUTLETS, TANKS, free_port
from tests.backend.served import Served

WINDOW = ("10/19/2005 18:00:00", "10/19/2005 22:00:00")  # rain, CSO: 48 steps
STEPS = 48
HORIZON = "12"
ROOT = Path(__file__).resolve().parents[2]


def _when(date: str, clock: str) -> tuple[int, int, int, int, int]:
    m, d, y = (int(x) for x in date.split("/"))
    hh, mm = (int(x) for x in clock.split(":")[:2])
    return (y, m, d, hh, mm)


def storm_network(tmp: Path) -> Path:
    """Astlingen with event oct2005 cut to :data:`WINDOW` (its gauges' rows outside dropped)."""
    net = load_network("astlingen")
    lo, hi = (_when(*w.split()) for w in WINDOW)
    lines = []
    for line in net.inp_path.read_text().splitlines():
        parts = line.split()
        ours = len(parts) >= 4 and re.fullmatch(r"oct2005raingage\d", parts[0])
        if ours and not lo <= _when(parts[1], parts[2]) <= hi:
            continue
        lines.append(line)
    (tmp / "storm.inp").write_text("\n".join(lines) + "\n")
    text = (resources.files("solver.network.shipped") / "astlingen.toml").read_text()
    text = text.replace('inp = "pystorms:zeta"', 'inp = "storm.inp"')
    (tmp / "storm.toml").write_text(text)
    storm = load_network(str(tmp / "storm.toml"))
    assert len(storm.event("oct2005").series) == 4
    return tmp / "storm.toml"


def gateway_toml(url: str, endpoint: str) -> str:
    tanks = "".join(
        f'[tanks.{t}]\nnode = "ns=2;s={t}.volume"\nquantity = "volume"\nunit = "m3"\n'
        for t in TANKS
    )
    outlets = "".join(
        f'[outlets.{o}]\nsetpoint = "ns=2;s={o}.setpoint"\nfeedback = "ns=2;s={o}.feedback"\n'
        for o in OUTLETS
    )
    return (
        'network = "astlingen"\nstate = "gw.db"\nsource = "twin-plc"\ntimestamps = "source"\n'
        f'[service]\nurl = "{url}"\nobserve_token_env = "GW_OBSERVE"\n'
        'operate_token_env = "GW_OPERATE"\nsettings_wait_s = 60\n'
        f'[opcua]\nendpoint = "{endpoint}"\ninterval_s = 0.05\nreconnect_s = 0.2\n'
        '[control]\nclock = "service"\nclock_poll_s = 0.02\nfeedback_wait_s = 10\n'
        + tanks
        + outlets
    )


def _tokens(db: Path) -> dict[str, str]:
    from backend.services.tokens import create_token
    from storage.db import make_engine, session_factory

    engine = make_engine(f"sqlite:///{db}")
    try:
        with session_factory(engine).begin() as s:
            return {
                scope: create_token(s, f"gw-{scope}" if scope != "write" else "twin", scope)[1]
                for scope in ("observe", "operate", "write")
            }
    finally:
        engine.dispose()


@pytest.mark.slow
def test_the_twin_through_opc_ua_and_the_gateway_gives_simulates_kpis(tmp_path: Path) -> None:
    network = storm_network(tmp_path)
    common = ["--network", str(network), "--event", "oct2005", "--controller", "ccmpc"]
    common += ["--horizon", HORIZON, "--gamma", "0.9"]
    sim = subprocess.Popen(  # beside the rest: the machine has more than one core
        [sys.executable, "-m", "backend.cli", "simulate", *common]
        + ["--workdir", str(tmp_path / "sim"), "--json", str(tmp_path / "sim.json")],
        cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.DEVNULL, stderr=(tmp_path / "sim.log").open("wb"),
    )  # fmt: skip
    config = (
        f'networks = ["{network}"]\n[operations]\nenabled = true\nnetwork = "astlingen"\n'
        f'controller = "ccmpc"\ngamma = 0.9\nhorizon = {HORIZON}\nclock = "replay"\n'
        "tick_s = 0.02\ngrace_s = 120\n"
    )
    svc = Served(tmp_path, None, workers=0, config=config)
    svc.start()
    tokens = _tokens(svc.db)  # in its database, which the service reads at every request
    token, observe, operate = tokens["write"], tokens["observe"], tokens["operate"]
    endpoint = f"opc.tcp://127.0.0.1:{free_port()}/twin/"
    (tmp_path / "gateway.toml").write_text(gateway_toml(svc.url, endpoint))
    env = dict(os.environ, PYTHONPATH=str(ROOT), GW_OBSERVE=observe, GW_OPERATE=operate)
    twin_log, gw_log = (tmp_path / "twin.log").open("wb"), (tmp_path / "gw.log").open("wb")
    twin = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "twin", "--server", svc.url, "--token", token]
        + [*common, "--workdir", str(tmp_path / "twin"), "--json", str(tmp_path / "twin.json")]
        + ["--via", "opcua", endpoint],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=twin_log,
    )  # fmt: skip
    gateway = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "gateway", "--config", "gateway.toml"],
        cwd=tmp_path, env=env, stdout=gw_log, stderr=gw_log,
    )  # fmt: skip
    try:
        twin.communicate(timeout=300)
        assert twin.returncode == 0, (tmp_path / "twin.log").read_text()[-3000:]
        assert sim.wait(300) == 0, (tmp_path / "sim.log").read_text()[-3000:]
    finally:
        for proc in (twin, gateway, sim):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
        svc.stop()
    log = (tmp_path / "twin.log").read_text()
    assert f"serving OPC UA at {endpoint}" in log and "ns=2;s=T1.volume" in log
    want = json.loads((tmp_path / "sim.json").read_text())
    got = json.loads((tmp_path / "twin.json").read_text())
    assert want["kpis"]["total"] > 100  # the window spills: the comparison says something
    for kpi in ("total", "wwtp"):
        assert got["kpis"][kpi] == pytest.approx(want["kpis"][kpi], rel=0.01), kpi
    tw = got["params"]["twin"]
    assert tw["via"] == "opcua" and tw["endpoint"] == endpoint
    # every step's setpoints written by the gateway in time, none held by the "PLC"
    assert tw["steps"] == STEPS and tw["fresh_steps"] == STEPS, (log[-3000:], tw)
    assert tw["undelivered"] == 0 and not tw["rejected"]
    assert tw["sent"].get("observations", 0) == 0  # the levels went through the gateway
    # the service's side: every step planned from the gateway's volumes, one applied record
    # of the gateway per step, with the feedback the twin wrote (what SWMM applied)
    steps = svc.rows("SELECT time, source FROM operation_steps ORDER BY time")
    assert len(steps) == STEPS and {s for _, s in steps} == {"plan"}, steps
    sent = svc.rows(
        "SELECT count(DISTINCT time), min(sent_by), max(sent_by) FROM observations "
        "WHERE quantity = 'volume'"
    )
    assert sent == [(STEPS, "gw-observe", "gw-observe")]
    applied = svc.rows("SELECT by, note FROM applied_settings")
    assert len(applied) >= STEPS - 1  # the last one may still be on its way at the end
    assert all(by == "token:gw-operate" and "twin-plc" in note for by, note in applied)


@pytest.mark.parametrize(
    ("via", "message"),
    [
        (["mqtt", "tcp://127.0.0.1:1883"], "the protocol must be opcua, got 'mqtt'"),
        (["opcua", "http://127.0.0.1:4840"], "ENDPOINT must be opc.tcp://host:port[/path]"),
        (["opcua", "opc.tcp://127.0.0.1/twin"], "ENDPOINT needs a port"),
    ],
)
def test_via_names_what_is_wrong_before_anything_runs(via: list[str], message: str) -> None:
    from typer.testing import CliRunner

    import backend.cli as cli

    args = ["twin", "--server", "http://127.0.0.1:9", "--token", "t", "--via", *via]
    result = CliRunner().invoke(cli.app, args)
    assert result.exit_code == 2, result.output
    assert "--via" in result.output and message in " ".join(result.output.split())


def test_the_twins_server_on_a_port_in_use_is_a_clear_error() -> None:
    """The twin cannot serve its OPC UA server: it says where, and nothing runs."""
    import socket

    from backend.cli.twin_opcua import TwinServer, TwinServerError

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"opc.tcp://127.0.0.1:{busy.getsockname()[1]}/twin/"
        server = TwinServer(endpoint, load_network("astlingen"), lambda m: None)
        with pytest.raises(TwinServerError, match=f"cannot serve {re.escape(endpoint)}"):
            server.start()
        server.stop()
