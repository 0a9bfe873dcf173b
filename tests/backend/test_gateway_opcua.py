"""``ccmpc gateway`` on the real protocols: an asyncua server plays the plant (levels in cm, a
setpoint and a feedback node per outlet), the service's app is served by uvicorn on a replay
clock with its operations loop running, and the gateway talks to both as it would in a plant.

- levels arrive as observations (converted: cm to m), the service plans the step from them,
  its settings reach the setpoint nodes and an applied record with the feedback appears;
- the service stopped: the readings stay queued on disk, the settings are held until their
  ``valid_until``, past it the network's safe rule (learnt from the service) is written; the
  service back: every reading is delivered, in order, and the applied log has the hold and the
  safe rule;
- a stuck actuator and a setpoint that cannot be written are reported in the applied record;
- Basic256Sha256, signed and signed and encrypted, with the gateway's own certificate;
- ``ccmpc gateway`` in its own process: one step on the wall clock; a write token refused; a
  kill -9 while the service is down loses no reading (the state file), the restart delivers
  them in order;
- a real ``ccmpc serve`` killed with SIGKILL: the gateway holds, writes the safe rule past
  ``valid_until`` and resumes with the service's settings once it is back.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from backend.gateway.config import GatewayConfig, parse_config
from backend.gateway.loop import Gateway, StepReport
from backend.gateway.opcua import OpcUaPlant
from backend.gateway.queue import DiskQueue
from backend.gateway.rules import FRESH, HELD, LOCAL_FALLBACK, SERVICE_FALLBACK
from backend.gateway.service import ServiceClient
from tests.backend.conftest import forecast_bytes
from tests.backend.gateway_helpers import OUTLETS, TANKS, Service, UaPlant, certificate, ua_plant

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)  # a step boundary
DT = timedelta(seconds=300)
LATE = timedelta(seconds=2)  # the gateway's step runs this long after the boundary
#: astlingen's base case: the safe rule the service publishes
SAFE = {"V2": 0.2366, "V3": 0.6508, "V4": 0.3523, "V6": 0.4303}


@pytest.fixture(scope="module")
def plant(tmp_path_factory: pytest.TempPathFactory) -> Iterator[UaPlant]:
    yield from ua_plant(tmp_path_factory.mktemp("opcua-server"))


@pytest.fixture
def service(tmp_path: Path, plant: UaPlant) -> Iterator[Service]:
    plant.reset()
    svc = Service(tmp_path, grace_s=290.0)  # a step waits for the gateway's levels
    svc.start(T0 + LATE)
    svc.forecast(T0)
    try:
        yield svc
    finally:
        svc.stop()


class Clock:
    def __init__(self, t: datetime) -> None:
        self.t = t

    def __call__(self) -> datetime:
        return self.t


def config(
    plant: UaPlant,
    svc: Service,
    monkeypatch: pytest.MonkeyPatch,
    opcua: dict[str, Any] | None = None,
    wait_s: float = 30.0,
    **outlet_nodes: str,
) -> GatewayConfig:
    monkeypatch.setenv("GW_OBSERVE", svc.tokens["observe"])
    monkeypatch.setenv("GW_OPERATE", svc.tokens["operate"])
    return parse_config(
        {
            "network": "astlingen",
            "source": "plc-1",
            "service": {
                "url": svc.url,
                "observe_token_env": "GW_OBSERVE",
                "operate_token_env": "GW_OPERATE",
                "timeout_s": 2,
                "connect_timeout_s": 0.5,
                "settings_wait_s": wait_s,  # it returns once the step is planned
            },
            "opcua": {"endpoint": plant.endpoint, "interval_s": 0.05, "reconnect_s": 0.2}
            | (opcua or {}),
            "control": {"feedback_wait_s": 1.0},
            "tanks": {
                t: {"node": plant.node(f"{t}.level"), "unit": "cm", "quantity": "depth"}
                for t in TANKS
            },
            "outlets": {
                o: {
                    "setpoint": outlet_nodes.get(o, plant.node(f"{o}.setpoint")),
                    "feedback": plant.node(f"{o}.feedback"),
                }
                for o in OUTLETS
            },
        }
    )


class Run:
    """A gateway on the test's clock, its log and health lines kept."""

    def __init__(self, cfg: GatewayConfig, state: Path, clock: Clock) -> None:
        self.logs: list[str] = []
        self.lines: list[str] = []
        self.queue = DiskQueue(state)
        self.plant = OpcUaPlant(cfg, self.logs.append)
        self.client = ServiceClient(cfg.service, cfg.network)
        self.gw = Gateway(
            cfg,
            self.plant,
            self.client,
            self.queue,
            now=clock,
            log=self.logs.append,
            health=self.lines.append,
        )

    async def close(self) -> None:
        await self.plant.close()
        await self.client.close()
        self.queue.close()


def _setpoints(plant: UaPlant) -> dict[str, float]:
    return {o: round(plant.get(f"{o}.setpoint"), 6) for o in OUTLETS}


def _approx(d: dict[str, float]) -> Any:
    return pytest.approx(d, abs=1e-6)


def test_levels_in_settings_out_and_the_applied_record(
    plant: UaPlant, service: Service, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = config(plant, service, monkeypatch)
    clock = Clock(T0 + LATE)
    for i, t in enumerate(TANKS):
        plant.set(f"{t}.level", 50.0 + 10 * i)  # cm

    async def scenario() -> StepReport:
        run = Run(cfg, tmp_path / "gw.db", clock)
        try:
            await run.gw.start()
            return await run.gw.step()
        finally:
            await run.close()

    report = asyncio.run(scenario())
    assert report.kind == FRESH, report
    latest = service.get("/observations/latest", quantity="depth")["items"]
    got = {o["sensor"]: o["value"] for o in latest}
    assert got == _approx({t: 0.5 + 0.1 * i for i, t in enumerate(TANKS)})  # cm -> m
    current = service.get("/operations/current")
    assert current["source"] == "plan" and current["time"].startswith("2005-10-19T06:00")
    assert _setpoints(plant) == _approx(current["settings"])
    applied = service.get("/operations/history")["applied"]["items"]
    assert len(applied) == 1
    assert applied[0]["settings"] == _approx(current["settings"])  # the feedback followed
    assert applied[0]["by"] == "token:gw-operate" and "plc-1" in applied[0]["note"]
    assert report.queued_readings == 0 and report.queued_applied == 0
    assert report.levels_sent >= 6 and report.written == 4
    assert "levels sent" in report.line() and "settings written 4" in report.line()


def test_service_away_queue_holds_then_safe_rule_then_delivers_in_order(
    plant: UaPlant, service: Service, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = config(plant, service, monkeypatch)
    clock = Clock(T0 + LATE)
    reports: list[StepReport] = []

    async def step(t: datetime, level_cm: float) -> StepReport:
        clock.t = t + LATE
        if service.server is not None:
            service.at(clock.t)  # the service's clock shows the gateway's time
        for tank in TANKS:
            plant.set(f"{tank}.level", level_cm)
        await asyncio.sleep(0.2)  # the data changes reach the gateway
        report = await run.gw.step()
        reports.append(report)
        return report

    run: Run

    async def scenario() -> None:
        nonlocal run
        run = Run(cfg, tmp_path / "gw.db", clock)
        try:
            await run.gw.start()
            first = await step(T0, 100)
            assert first.kind == FRESH
            plan = dict(first.applied["settings"])
            await asyncio.to_thread(service.stop)  # the event loop serves the OPC UA client
            held = await step(T0 + DT, 110)  # the plan is valid until T0 + 2 dt
            assert held.kind == HELD and _setpoints(plant) == _approx(plan)
            assert held.queued_readings >= 6 and held.queued_applied == 1
            fallback = await step(T0 + 2 * DT, 120)
            assert fallback.kind == LOCAL_FALLBACK
            assert _setpoints(plant) == _approx(SAFE)  # learnt from the service at the start
            assert fallback.queued_readings >= 12 and fallback.queued_applied == 2
            assert any("SAFE RULE" in m for m in run.logs), run.logs
            await asyncio.to_thread(service.start, T0 + 3 * DT + LATE)
            back = await step(T0 + 3 * DT, 130)
            assert back.kind == FRESH, run.logs
            assert back.queued_readings == 0 and back.queued_applied == 0
        finally:
            await run.close()

    asyncio.run(scenario())
    for tank in TANKS:
        rows = service.rows(
            "SELECT time, value FROM observations WHERE sensor = ? AND quantity = 'depth' "
            "ORDER BY id",
            tank,
        )
        times = [r[0] for r in rows]
        assert times == sorted(times), tank  # delivered in the order they were read
        by_step = {round(v, 6) for _, v in rows}
        assert {1.0, 1.1, 1.2, 1.3} <= by_step, (tank, rows)  # none lost while away
    applied = service.get("/operations/history")["applied"]["items"]
    notes = [a["note"] for a in sorted(applied, key=lambda a: a["time"])]
    assert len(notes) == 4, notes
    assert "held" in notes[1]
    assert "gateway safe rule" in notes[2]
    safe = sorted(applied, key=lambda a: a["time"])[2]["settings"]
    assert safe == _approx(SAFE)
    assert [r.line() for r in reports] and all("queue" in line for line in run.lines)


def test_failed_write_and_stuck_actuator_are_reported(
    plant: UaPlant, service: Service, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = config(plant, service, monkeypatch, V6=plant.node("V6.locked"))
    plant.stuck.add("V3")
    plant.set("V3.feedback", 0.05)
    clock = Clock(T0 + LATE)

    async def scenario() -> StepReport:
        run = Run(cfg, tmp_path / "gw.db", clock)
        try:
            await run.gw.start()
            return await run.gw.step()
        finally:
            await run.close()

    report = asyncio.run(scenario())
    assert report.failed == ["V6"]
    assert set(report.off) == {"V3"} or set(report.off) == {"V3", "V6"}
    (applied,) = service.get("/operations/history")["applied"]["items"]
    assert applied["settings"]["V3"] == pytest.approx(0.05)
    note = applied["note"]
    assert "V6: writing" in note and "failed" in note
    assert "V3: feedback 0.05" in note and "difference" in note
    assert "write failed: V6" in report.line() and "off setpoint: V3" in report.line()
    # the service compares the record with the settings in force: an alarm for the stuck V3
    current = service.get("/operations/current")["settings"]
    off = {f"applied_off:{o}" for o, v in applied["settings"].items() if abs(v - current[o]) > 0.05}
    alarms = service.get("/alarms", rule="applied_off")["items"]
    assert "applied_off:V3" in off
    assert {a["key"] for a in alarms if a["state"] == "raised"} == off
    # and the gateway's own judgement, structured: one problem per outlet, each an alarm
    problems = {p["outlet"]: p for p in applied["problems"]}
    assert set(problems) == {"V3", "V6"}
    v3, v6 = problems["V3"], problems["V6"]
    assert v3["kind"] == "feedback_off" and v3["feedback"] == pytest.approx(0.05)
    assert v3["setpoint"] == pytest.approx(current["V3"]) and v3["tolerance"] == 0.02
    assert v3["difference"] == pytest.approx(0.05 - current["V3"])
    assert v6["kind"] == "write_failed" and v6["setpoint"] == pytest.approx(current["V6"])
    assert "BadNotWritable" in v6["detail"] or "Bad" in v6["detail"], v6
    faults = {a["key"]: a for a in service.get("/alarms", rule="actuator_fault")["items"]}
    assert set(faults) == {"actuator_fault:V3", "actuator_fault:V6"}
    assert faults["actuator_fault:V6"]["severity"] == "critical"
    assert faults["actuator_fault:V3"]["severity"] == "warning"
    assert "could not be written" in faults["actuator_fault:V6"]["message"]


@pytest.mark.parametrize("mode", ["Sign", "SignAndEncrypt"])
def test_a_secured_connection_basic256sha256(
    plant: UaPlant,
    service: Service,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    mode: str,
) -> None:
    """The gateway's own certificate and key, Basic256Sha256 signed (and encrypted): the
    same step as unsecured."""
    from asyncua import ua

    der, pem = certificate(tmp_path, "gateway", "urn:ccmpc:gateway", server=False)
    secured = {"security": "Basic256Sha256", "mode": mode, "certificate": str(der)}
    cfg = config(plant, service, monkeypatch, secured | {"private_key": str(pem)})
    clock = Clock(T0 + LATE)

    async def scenario() -> tuple[StepReport, str]:
        run = Run(cfg, tmp_path / "gw.db", clock)
        try:
            await run.gw.start()
            report = await run.gw.step()
            policy = run.plant.client.security_policy
            assert policy.URI.endswith("#Basic256Sha256")
            return report, ua.MessageSecurityMode(policy.Mode).name
        finally:
            await run.close()

    report, used = asyncio.run(scenario())
    assert used == mode
    assert report.kind == FRESH and report.written == 4 and not report.failed
    assert _setpoints(plant) == _approx(service.get("/operations/current")["settings"])


def _toml(plant: UaPlant, svc: Service) -> str:
    tanks = "".join(
        f'[tanks.{t}]\nnode = "{plant.node(t + ".level")}"\nunit = "cm"\n' for t in TANKS
    )
    outlets = "".join(
        f'[outlets.{o}]\nsetpoint = "{plant.node(o + ".setpoint")}"\n'
        f'feedback = "{plant.node(o + ".feedback")}"\n'
        for o in OUTLETS
    )
    return (
        'network = "astlingen"\nstate = "gw.db"\nsource = "cli-gw"\n'
        f'[service]\nurl = "{svc.url}"\nobserve_token_env = "GW_OBSERVE"\n'
        'operate_token_env = "GW_OPERATE"\nsettings_wait_s = 60\n'
        f'[opcua]\nendpoint = "{plant.endpoint}"\ninterval_s = 0.1\n'
        "[control]\nfeedback_wait_s = 2\n" + tanks + outlets
    )


def test_the_command_runs_steps_on_the_wall_clock_and_refuses_a_write_token(
    plant: UaPlant, service: Service, tmp_path: Path
) -> None:
    """``ccmpc gateway --config gateway.toml --steps 1`` in its own process: one step on the
    wall clock (the service's replay clock runs at wall time), its health line on stdout and
    its applied record in the service's log; the same with a write token as either token: exit
    1 (in this process)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    wall = datetime.now(UTC)
    if 300 - wall.timestamp() % 300 < 25:  # do not cross a step boundary during the test
        time.sleep(300 - wall.timestamp() % 300 + 1)
        wall = datetime.now(UTC)
    start = datetime.fromtimestamp(wall.timestamp() // 300 * 300, UTC)
    service.forecast(start)
    service.app.state.clock.set(datetime.now(UTC), 1.0)
    (tmp_path / "gateway.toml").write_text(_toml(plant, service))
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(root), GW_OBSERVE=service.tokens["observe"])

    def gateway(operate: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "backend.cli", "gateway", "--config", "gateway.toml"]
            + ["--steps", "1"],
            cwd=tmp_path,
            env=env | {"GW_OPERATE": operate},
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )

    done = gateway(service.tokens["operate"])
    assert done.returncode == 0, done.stderr
    (line,) = done.stdout.splitlines()
    assert "settings written 4 (fresh: step" in line and "queue 0 readings 0 applied" in line
    (applied,) = service.get("/operations/history")["applied"]["items"]
    assert applied["by"] == "token:gw-operate" and "cli-gw" in applied["note"]
    assert (tmp_path / "gw.db").is_file()  # the state file beside the config
    # without --steps it runs until SIGTERM (docker stop), then exits 0
    forever = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "gateway", "--config", "gateway.toml"],
        cwd=tmp_path,
        env=env | {"GW_OPERATE": service.tokens["operate"]},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert forever.stdout is not None
        assert "settings written 4" in forever.stdout.readline()  # its first step
        forever.send_signal(signal.SIGTERM)
        _, err = forever.communicate(timeout=30)
    finally:
        if forever.poll() is None:
            forever.kill()
    assert forever.returncode == 0 and "gateway: stopped" in err
    from typer.testing import CliRunner

    import backend.cli as cli

    tokens = service.tokens
    os.environ["GW_OBSERVE"], os.environ["GW_OPERATE"] = tokens["observe"], tokens["write"]
    try:
        refused = CliRunner().invoke(
            cli.app, ["gateway", "--config", str(tmp_path / "gateway.toml"), "--steps", "1"]
        )
    finally:
        del os.environ["GW_OBSERVE"], os.environ["GW_OPERATE"]
    assert refused.exit_code == 1, refused.output
    assert "service.operate_token_env: the token's scope is 'write'" in refused.output
    os.environ["GW_OBSERVE"], os.environ["GW_OPERATE"] = tokens["write"], tokens["operate"]
    try:
        refused = CliRunner().invoke(
            cli.app, ["gateway", "--config", str(tmp_path / "gateway.toml"), "--steps", "1"]
        )
    finally:
        del os.environ["GW_OBSERVE"], os.environ["GW_OPERATE"]
    assert refused.exit_code == 1, refused.output
    assert "service.observe_token_env: the token's scope is 'write'" in refused.output


def test_kill_9_of_the_gateway_loses_no_reading(
    plant: UaPlant, service: Service, tmp_path: Path
) -> None:
    """The gateway runs (its own process) while the service is down: the levels it reads wait
    in its state file; kill -9; started again with the service back, it delivers every one."""
    import os
    import signal
    import sqlite3
    import subprocess
    import sys
    import time

    wall = datetime.now(UTC)
    if 300 - wall.timestamp() % 300 < 25:  # do not cross a step boundary during the test
        time.sleep(300 - wall.timestamp() % 300 + 1)
    start = datetime.fromtimestamp(datetime.now(UTC).timestamp() // 300 * 300, UTC)
    service.forecast(start)
    (tmp_path / "gateway.toml").write_text(
        _toml(plant, service).replace("[control]\n", "[control]\nstep_s = 300\n")
    )
    service.stop()
    root = Path(__file__).resolve().parents[2]
    env = dict(
        os.environ,
        PYTHONPATH=str(root),
        GW_OBSERVE=service.tokens["observe"],
        GW_OPERATE=service.tokens["operate"],
    )
    args = [sys.executable, "-m", "backend.cli", "gateway", "--config", "gateway.toml"]
    state = tmp_path / "gw.db"

    def queued() -> list[tuple[str, float]]:
        if not state.is_file():
            return []
        try:
            with sqlite3.connect(state) as con:
                return con.execute("SELECT sensor, value FROM readings ORDER BY id").fetchall()
        except sqlite3.OperationalError:  # the gateway is creating it
            return []

    log = (tmp_path / "gw.log").open("wb")
    proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=log, stderr=log)
    try:
        deadline = time.monotonic() + 60
        while not any(s == "T1" for s, _ in queued()):  # the first step's sample
            assert time.monotonic() < deadline and proc.poll() is None, (
                tmp_path / "gw.log"
            ).read_text()
            time.sleep(0.1)
        for cm in (210.0, 220.0, 230.0):  # data changes, each on the disk as it comes
            plant.set("T1.level", cm)
            deadline = time.monotonic() + 30  # within a second on an idle machine
            while (cm, "T1") not in {(v, s) for s, v in queued()}:  # in its unit, cm
                assert time.monotonic() < deadline, queued()
                time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    before = queued()
    changes = [v for s, v in before if s == "T1" and v in (210.0, 220.0, 230.0)]
    assert list(dict.fromkeys(changes)) == [210.0, 220.0, 230.0]  # a step may sample one again
    service.start(datetime.now(UTC))
    service.app.state.clock.set(datetime.now(UTC), 1.0)
    done = subprocess.run(
        [*args, "--steps", "1"], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "queue 0 readings 0 applied" in done.stdout
    rows = service.rows("SELECT value FROM observations WHERE sensor = 'T1' ORDER BY id")
    values = [round(v, 6) for (v,) in rows]
    changes = [v for v in values if v in (2.1, 2.2, 2.3)]  # a step's sample may repeat one
    assert list(dict.fromkeys(changes)) == [2.1, 2.2, 2.3]  # every one, in order
    assert len(rows) >= len([s for s, _ in before if s == "T1"])
    applied = service.get("/operations/history")["applied"]["items"]
    assert any("gateway safe rule" in a["note"] for a in applied)  # the step while away


def _tokens(db: Path) -> dict[str, str]:
    from backend.services.tokens import create_token
    from storage.db import make_engine, session_factory

    engine = make_engine(f"sqlite:///{db}")
    try:
        with session_factory(engine).begin() as s:
            return {scope: create_token(s, f"gw-{scope}", scope)[1] for scope in SCOPES}
    finally:
        engine.dispose()


SCOPES = ("observe", "operate", "write")


def test_kill_9_of_the_service_the_gateway_holds_then_safe_rule_then_resumes(
    plant: UaPlant, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real ``ccmpc serve`` process killed with SIGKILL between two steps and started again
    on its database: the gateway holds the plan, then writes the safe rule, and once the
    service is back delivers what it queued and takes the service's settings again; the
    service's steps show the gap."""
    import httpx

    from tests.backend.served import Served

    plant.reset()
    config_text = (
        '[operations]\nenabled = true\nclock = "replay"\nhorizon = 6\ngrace_s = 290\n'
        'tick_s = 0.05\ncontroller = "ccmpc"\n'
    )
    svc = Served(tmp_path, None, workers=0, config=config_text)
    svc.start()
    tokens = _tokens(svc.db)  # in its database, which the service reads at every request
    write = tokens["write"]
    h = {"Authorization": f"Bearer {write}"}

    def at(t: datetime) -> None:
        r = httpx.put(
            f"{svc.url}/api/v1/clock", json={"time": t.isoformat(), "speed": 1e-9}, headers=h
        )
        assert r.status_code == 200, r.text

    class Fake:  # what config() needs of a service
        url = svc.url

    fake: Any = Fake()
    fake.tokens = tokens
    cfg = config(plant, fake, monkeypatch)
    clock = Clock(T0 + LATE)
    try:
        at(T0 + LATE)
        files = {"file": ("fc.csv", forecast_bytes(steps=48, ref=T0), "text/csv")}
        assert (
            httpx.post(
                f"{svc.url}/api/v1/forecasts", files=files, headers=h, timeout=30
            ).status_code
            == 201
        )

        async def scenario() -> list[StepReport]:
            run = Run(cfg, tmp_path / "gw.db", clock)
            out = []
            try:
                await run.gw.start()
                for k in range(4):
                    clock.t = T0 + k * DT + LATE
                    # in a thread: the gateway's event loop, frozen for the service's start,
                    # would starve the asyncua client (its 1 s health probe times out and it
                    # drops the connection)
                    if k == 1:
                        await asyncio.to_thread(svc.kill)
                    if k == 3:
                        await asyncio.to_thread(svc.start)
                    if k in (0, 3):
                        await asyncio.to_thread(at, clock.t)
                    out.append(await run.gw.step())
            finally:
                await run.close()
            return out

        # bounded: a step that hung would otherwise hang the test run (seen once under load,
        # before the gateway bounded its asyncua calls itself: backend.gateway.opcua.bounded)
        kinds = [r.kind for r in asyncio.run(asyncio.wait_for(scenario(), 240))]
        assert kinds == [FRESH, HELD, LOCAL_FALLBACK, FRESH]
        steps = svc.rows("SELECT time FROM operation_steps ORDER BY time")
        assert [s[0][:16] for s in steps] == ["2005-10-19 06:00", "2005-10-19 06:15"]  # the gap
        applied = svc.rows("SELECT time, note FROM applied_settings ORDER BY time")
        assert len(applied) == 4 and "gateway safe rule" in applied[2][1]
        t1 = svc.rows("SELECT count(DISTINCT time) FROM observations WHERE sensor = 'T1'")
        assert t1[0][0] >= 4  # a reading of every step, none lost
    finally:
        svc.stop()


def test_polled_levels_and_a_reading_the_service_refuses(
    plant: UaPlant, service: Service, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``levels = "poll"``: every level read each interval. A reading above
    its tank's full depth makes the service refuse the whole batch (422): the gateway sends the
    readings one by one, drops only the refused one (logged) and the step goes on."""
    cfg = config(plant, service, monkeypatch, {"levels": "poll", "interval_s": 0.05}, 3.0)
    for t in TANKS:
        plant.set(f"{t}.level", 120.0)
    plant.set("T1.level", 900.0)  # 9 m: T1 is 5 m deep
    clock = Clock(T0 + LATE)

    async def scenario() -> tuple[StepReport, list[str]]:
        run = Run(cfg, tmp_path / "gw.db", clock)
        try:
            await run.gw.start()
            for _ in range(100):  # polled, not pushed: several reads of every tank
                if run.queue.sizes()[0] >= 3 * len(TANKS):
                    break
                await asyncio.sleep(0.02)
            assert run.queue.sizes()[0] >= 3 * len(TANKS)
            return await run.gw.step(), run.logs
        finally:
            await run.close()

    report, logs = asyncio.run(scenario())
    latest = {o["sensor"]: o["value"] for o in service.get("/observations/latest")["items"]}
    assert latest == _approx({t: 1.2 for t in TANKS[1:]})  # T1 refused, the others stored
    # the step went on: the service, still waiting for T1 within its grace, publishes the
    # safe rule (no step yet), and the gateway writes it
    assert report.kind == SERVICE_FALLBACK and report.written == 4
    refused = [m for m in logs if "refused" in m]
    assert refused and all(m.startswith("the service refused T1 900 cm") for m in refused)
    assert all(m.endswith("dropped") for m in refused)
