"""The gateway's parts without a plant: its configuration (every problem named by its key),
the disk queue across a restart, the decision between the settings in force, the settings held
and the safe rule, and where the safe rule comes from; the package talks to the service over
its REST API only."""

from __future__ import annotations

import asyncio
import contextlib
import copy
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from backend.gateway.config import GatewayConfigError, load_config, parse_config
from backend.gateway.queue import DiskQueue, Reading
from backend.gateway.rules import (
    FRESH,
    HELD,
    LOCAL_FALLBACK,
    SERVICE_FALLBACK,
    Held,
    decide,
    safe_rule_from,
)

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
BASE: dict[str, Any] = {
    "network": "astlingen",
    "service": {"url": "http://ccmpc:8000", "observe_token_env": "OBS", "operate_token_env": "OPS"},
    "opcua": {"endpoint": "opc.tcp://plc:4840"},
    "tanks": {"T1": {"node": "ns=2;s=T1.Level", "unit": "cm"}},
    "outlets": {"V2": {"setpoint": "ns=2;s=V2.Sp", "feedback": "ns=2;s=V2.Pos", "scale": 100}},
}


@pytest.fixture(autouse=True)
def tokens(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OBS", "ccmpc_observe")
    monkeypatch.setenv("OPS", "ccmpc_operate")


def _problem(change: Any) -> str:
    data = copy.deepcopy(BASE)
    change(data)
    with pytest.raises(GatewayConfigError) as err:
        parse_config(data)
    return str(err.value)


def test_a_good_config_and_its_conversions() -> None:
    cfg = parse_config(copy.deepcopy(BASE))
    assert cfg.protocol == "opcua" and cfg.service.observe_token == "ccmpc_observe"
    assert cfg.tanks["T1"].value(123.0) == 123.0 and cfg.tanks["T1"].unit == "cm"
    v2 = cfg.outlets["V2"]
    assert v2.plant_value(0.25) == 25.0 and v2.setting_of(25.0) == 0.25
    assert cfg.tolerance("V2") == cfg.control.tolerance
    assert "ccmpc_operate" not in repr(cfg)  # the tokens are secrets


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["tanks"]["T1"].update(unit=" "), "tanks.T1.unit: empty"),
        (lambda d: d["tanks"]["T1"].update(topic="a/b"), "tanks.T1.topic: not used with OPC UA"),
        (lambda d: d["tanks"]["T1"].pop("node"), "tanks.T1.node: missing (OPC UA)"),
        (lambda d: d["tanks"]["T1"].update(scale=0), "tanks.T1: scale must be finite and not 0"),
        (lambda d: d["service"].update(operate_token_env="NOPE"), "service.operate_token_env"),
        (lambda d: d["service"].update(url="ftp://x"), "service.url: must be http"),
        (lambda d: d.update(mqtt={"host": "broker"}), "give exactly one of [opcua] or [mqtt]"),
        (lambda d: d.pop("opcua"), "give exactly one of [opcua] or [mqtt]"),
        (lambda d: d["opcua"].update(security="Basic256Sha256"), "opcua.certificate: security"),
        (lambda d: d["opcua"].update(security="Basic128"), "opcua.security: Input should be"),
        (lambda d: d["opcua"].update(mode="Encrypt"), "opcua.mode: Input should be"),
        (lambda d: d["opcua"].update(password_env="OBS"), "opcua.password_env: a password needs"),
        (lambda d: d["opcua"].update(endpoint="http://plc"), "opcua.endpoint: must be opc.tcp"),
        (lambda d: d["opcua"].update(secrity="None"), "opcua.secrity: unknown key"),
        (lambda d: d["outlets"]["V2"].update(tolerance=2), "outlets.V2.tolerance: Input should"),
        (lambda d: d["outlets"]["V2"].pop("setpoint"), "outlets.V2.setpoint: Field required"),
        (lambda d: d.pop("network"), "network: Field required"),
    ],
)
def test_every_bad_key_is_named(change: Any, message: str) -> None:
    assert message in _problem(change)


@pytest.mark.parametrize(
    ("quantity", "unit", "ok"),
    [
        ("depth", "ft", True),
        ("depth", "in", True),
        ("depth", "CM", True),  # matched case-insensitively, as the service matches
        ("volume", "ft3", True),
        ("volume", "gal", True),
        ("volume", "Mgal", True),
        ("depth", "ft3", False),
        ("volume", "cfs", False),
        ("depth", "furlong", False),
    ],
)
def test_tank_units_are_those_the_service_accepts(
    tmp_path: Path, quantity: str, unit: str, ok: bool
) -> None:
    """The gateway checks a tank's unit against the service's own list (GET /networks/{name}
    ``observation_units``, from solver.swmm.units) when it starts, and sends it on."""
    from backend.api.serializers import network_out
    from backend.gateway.loop import Gateway, GatewayError
    from solver.network import load_network

    data = copy.deepcopy(BASE)
    data["tanks"]["T1"].update(quantity=quantity, unit=unit)
    cfg = parse_config(data)
    gw = Gateway(cfg, plant=None, service=None, queue=DiskQueue(tmp_path / "gw.db"))  # type: ignore[arg-type]
    body = network_out(load_network("astlingen"))
    assert "ft" in body["observation_units"]["depth"]
    if ok:
        gw._check_names(body)
        assert gw._reading("T1", 2.0, None) is not None
        assert gw._reading("T1", 2.0, None).unit == unit  # type: ignore[union-attr]
    else:
        with pytest.raises(GatewayError, match=f"tanks.T1.unit: '{unit}' is not a unit of"):
            gw._check_names(body)


def test_tokens_are_read_from_the_environment_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OBS")
    assert "'OBS', which is not set" in _problem(lambda d: None)
    text = _problem(lambda d: d["service"].update(observe_token="ccmpc_x"))
    assert "service.observe_token: unknown key" in text


def test_load_config_reads_toml_and_resolves_paths(tmp_path: Path) -> None:
    (tmp_path / "gateway.toml").write_text(
        'network = "astlingen"\nstate = "gw.db"\n[service]\nurl = "http://ccmpc"\n'
        'observe_token_env = "OBS"\noperate_token_env = "OPS"\n[mqtt]\nhost = "broker"\n'
        '[tanks.T1]\ntopic = "plant/T1/level"\n[outlets.V2]\nsetpoint = "plant/V2/set"\n'
    )
    cfg = load_config(tmp_path / "gateway.toml")
    assert cfg.protocol == "mqtt" and cfg.state == tmp_path / "gw.db"
    assert cfg.mqtt is not None and cfg.mqtt.qos == 1
    (tmp_path / "bad.toml").write_text("network = \n")
    with pytest.raises(GatewayConfigError, match="not valid TOML"):
        load_config(tmp_path / "bad.toml")
    with pytest.raises(GatewayConfigError, match="cannot read"):
        load_config(tmp_path / "none.toml")


def test_the_disk_queue_keeps_readings_in_order_across_a_restart(tmp_path: Path) -> None:
    q = DiskQueue(tmp_path / "gw.db")
    readings = [Reading(f"2005-10-19T06:0{i}:00Z", "T1", "depth", 1.0 + i, "m") for i in range(5)]
    q.put_readings(readings[:3])
    q.put_applied({"time": "2005-10-19T06:00:00Z", "settings": {"V2": 0.5}, "note": ""})
    q.set("safe_rule", {"V2": 0.25})
    q.close()  # the gateway stops (or is killed: every put has committed)
    q = DiskQueue(tmp_path / "gw.db")
    q.put_readings(readings[3:])
    head = q.head_readings(2)
    assert [r for _, r in head] == readings[:2]
    q.drop_readings([i for i, _ in head])
    assert [r for _, r in q.head_readings(10)] == readings[2:]
    assert q.sizes() == (3, 1) and q.get("safe_rule") == {"V2": 0.25}
    applied = q.head_applied()
    assert applied is not None and applied[1]["settings"] == {"V2": 0.5}


STEP = {
    "time": "2005-10-19T06:00:00+00:00",
    "valid_until": "2005-10-19T06:10:00+00:00",
    "source": "plan",
    "settings": {"V2": 0.5, "V3": 0.4},
    "expired": False,
    "step_id": 7,
    "overrides": [],
}
SAFE = {"V2": 0.2, "V3": 0.6}


def test_decide_fresh_then_held_then_safe_rule() -> None:
    outlets = ["V2", "V3"]
    d, held = decide(STEP, None, T0, SAFE, outlets)
    assert d.kind == FRESH and d.settings == {"V2": 0.5, "V3": 0.4} and held is not None
    d, held = decide(None, held, T0 + timedelta(seconds=300), SAFE, outlets)
    assert d.kind == HELD and d.settings == {"V2": 0.5, "V3": 0.4}
    d, _ = decide(None, held, T0 + timedelta(seconds=600), SAFE, outlets, T0)
    assert d.kind == LOCAL_FALLBACK and d.settings == SAFE
    assert "valid until 2005-10-19T06:10:00Z" in d.note and "since 2005-10-19T06:00:00Z" in d.note
    expired = STEP | {"source": "fallback", "expired": True, "settings": SAFE}
    d, _ = decide(expired, held, T0 + timedelta(seconds=900), {}, outlets)
    assert d.kind == SERVICE_FALLBACK and d.settings == SAFE
    assert Held.of_json(held.to_json() if held else None) == held


def test_the_safe_rule_comes_from_the_description_or_the_published_fallback() -> None:
    assert safe_rule_from({"safe_rule": {"V2": 0.3}}, None) == {"V2": 0.3}
    assert safe_rule_from({"safe_rule": {"settings": {"V2": 0.3}}}, None) == {"V2": 0.3}
    fallback = STEP | {
        "source": "fallback",
        "settings": {"V2": 0.2, "V3": 1.0},
        "overrides": [{"outlet": "V3", "setting": 1.0}],
    }
    assert safe_rule_from({"name": "astlingen"}, fallback) == {"V2": 0.2}  # V3: an override
    assert safe_rule_from(None, STEP) == {}  # a plan says nothing of the safe rule


def test_the_gateway_uses_the_rest_api_only() -> None:
    """backend.gateway imports no module of the project outside itself (it runs beside the
    plant, talks to the service over HTTP), and its API prefix is the service's."""
    from backend.gateway.service import API
    from backend.vocabulary import API as SERVICE_API
    from tests.test_layers import graph

    assert API == SERVICE_API
    for module, targets in graph().items():
        if module.startswith("backend.gateway"):
            outside = {t for t in targets if not t.startswith("backend.gateway")}
            assert not outside, (module, outside)


DOCS = Path(__file__).resolve().parents[2] / "docs"


def _toml_blocks(doc: str, start: str, end: str | None = None) -> list[str]:
    import re

    text = (DOCS / doc).read_text()
    section = text[text.index(start) : text.index(end) if end else None]
    return re.findall(r"```toml\n(.*?)```", section, re.S)


@pytest.mark.parametrize(
    ("doc", "start", "end", "count"),
    [
        ("operations.md", "## 7. Connecting the plant", "## 8. The clock", 2),
        ("gateway.md", "## gateway.toml", "## When the service is away", 2),
        ("gateway.md", "## The digital twin through OPC UA", "## Not yet", 1),
    ],
)
def test_the_docs_example_configs_load(
    doc: str,
    start: str,
    end: str,
    count: int,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every example gateway.toml of the docs is one the gateway takes (with its certificate
    files beside it and the environment variables it names set)."""
    blocks = _toml_blocks(doc, start, end)
    assert len(blocks) == count
    for name in ("CCMPC_OBSERVE_TOKEN", "CCMPC_OPERATE_TOKEN", "CCMPC_OPCUA_PASSWORD"):
        monkeypatch.setenv(name, "x")
    monkeypatch.setenv("CCMPC_MQTT_PASSWORD", "x")
    for name in ("client.der", "client.pem"):
        (tmp_path / name).write_bytes(b"")
    for i, block in enumerate(blocks):
        text = block.replace("# ...", "#").replace(
            "/var/lib/ccmpc-gateway/gw.db", str(tmp_path / "gw.db")
        )
        path = tmp_path / f"example-{i}.toml"
        path.write_text(text)
        cfg = load_config(path)
        assert cfg.network == "astlingen" and cfg.tanks, (doc, i)


def test_bounded_stops_waiting_for_a_call_that_swallows_its_cancellation() -> None:
    """asyncua's ``Client.disconnect`` awaits its own tasks' ends in ``Client._cancel_task``,
    which swallows the cancellation of its caller: ``asyncio.wait_for`` around it waits until
    the close has run to its end, whatever its timeout. The gateway's :func:`bounded` stops
    waiting at its timeout and leaves the call to end by itself."""
    from asyncua import Client

    from backend.gateway.opcua import bounded

    async def slow_to_stop() -> None:
        try:
            await asyncio.sleep(100)
        except asyncio.CancelledError:
            await asyncio.sleep(0.5)  # a request on its way
            raise

    async def close_like(done: list[str]) -> str:
        task = asyncio.create_task(slow_to_stop())
        await asyncio.sleep(0.01)
        await Client._cancel_task(task)  # as Client.close_session does
        await asyncio.sleep(0.5)  # the rest of the close
        done.append("closed")
        return "closed"

    async def main() -> tuple[list[str], list[str], list[str]]:
        by_wait_for: list[str] = []
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(close_like(by_wait_for), 0.1)
        by_bounded: list[str] = []
        with pytest.raises(TimeoutError, match="no answer within 0.1 s"):
            await bounded(close_like(by_bounded), 0.1)
        when_bounded_returned = list(by_bounded)
        await asyncio.sleep(1.5)  # the abandoned close ends by itself
        return by_wait_for, when_bounded_returned, by_bounded

    by_wait_for, when_bounded_returned, later = asyncio.run(main())
    assert by_wait_for == ["closed"]  # wait_for did not interrupt it
    assert when_bounded_returned == []  # bounded did not wait for it
    assert later == ["closed"]  # and it ended by itself, later


class _ClockedService:
    """What the gateway asks of the service, answered at once; the service's clock is
    ``self.t`` (None: a replay clock not set yet)."""

    def __init__(self) -> None:
        self.t: datetime | None = None
        self.applied: list[dict[str, Any]] = []

    async def whoami(self, observe: bool = False) -> Any:
        from backend.gateway.service import Answer

        return (
            Answer(False, False, 403) if observe else Answer(True, False, 200, {"scope": "operate"})
        )

    async def describe(self) -> Any:
        from backend.gateway.service import Answer

        body = {
            "dt": 300,
            "tanks": [{"name": "T1"}],
            "outlets": [{"name": "V2", "controlled": True}],
        }
        return Answer(True, False, 200, body)

    async def clock(self) -> Any:
        from backend.gateway.service import Answer

        time = None if self.t is None else self.t.isoformat()
        return Answer(True, False, 200, {"mode": "replay", "time": time, "speed": 0.0})

    async def current(self) -> Any:
        from backend.gateway.service import Answer

        assert self.t is not None, "asked for settings before the clock was set"
        step = self.t - timedelta(seconds=self.t.timestamp() % 300)
        body = {
            "time": step.isoformat(), "valid_until": (step + timedelta(seconds=600)).isoformat(),
            "source": "plan", "step_id": 1, "settings": {"V2": 0.5},
        }  # fmt: skip
        return Answer(True, False, 200, body)

    async def post_observations(self, source: str, rows: list[dict[str, Any]]) -> Any:
        from backend.gateway.service import Answer

        return Answer(True, False, 200)

    async def post_applied(self, body: dict[str, Any]) -> Any:
        from backend.gateway.service import Answer

        self.applied.append(body)
        return Answer(True, False, 201)


class _Plant:
    def __init__(self) -> None:
        self.written: dict[str, float] = {}

    async def start(self, on_level: Any) -> None:
        pass

    async def read_levels(self) -> dict[str, tuple[float, datetime | None]]:
        return {"T1": (100.0, None)}

    async def write(self, outlet: str, value: float) -> str | None:
        self.written[outlet] = value
        return None

    async def read_feedback(self, outlet: str) -> float | None:
        return self.written.get(outlet)

    async def close(self) -> None:
        pass


def test_on_the_services_clock_a_step_per_boundary_it_crosses_none_before_it_is_set(
    tmp_path: Path,
) -> None:
    """``[control] clock = "service"``: no step while the replay clock is not set; then one
    step at each boundary the clock crosses, each made once, also when the clock jumps
    several steps ahead (the step of the boundary it is in) or stays within a step."""
    from backend.gateway.clock import ServiceClock
    from backend.gateway.loop import Gateway

    data = copy.deepcopy(BASE) | {"control": {"clock": "service", "clock_poll_s": 0.01}}
    data["service"] |= {"settings_wait_s": 0}
    cfg = parse_config(data)
    svc, plant, lines = _ClockedService(), _Plant(), []
    queue = DiskQueue(tmp_path / "gw.db")
    clock = ServiceClock(svc)
    gw = Gateway(
        cfg, plant, svc, queue, now=clock, tick=clock.refresh,
        log=lambda m: None, health=lines.append,
    )  # fmt: skip
    # (the service's clock, the steps made once the gateway has seen it)
    moves = [(None, 0), (T0 + timedelta(seconds=2), 1), (T0 + timedelta(seconds=200), 1)]
    moves += [(T0 + timedelta(seconds=301), 2), (T0 + timedelta(seconds=1210), 3)]
    seen: list[int] = []

    async def drive() -> None:
        for t, steps in moves:
            svc.t = t
            await asyncio.sleep(0.2)  # many looks at the clock
            while len(svc.applied) < steps:
                await asyncio.sleep(0.01)
            seen.append(len(svc.applied))

    async def main() -> None:
        mover = asyncio.create_task(drive())
        await asyncio.wait_for(gw.run(steps=3), 60)
        await asyncio.wait_for(mover, 60)

    try:
        asyncio.run(main())
    finally:
        queue.close()
    times = [body["time"] for body in svc.applied]
    assert times == ["2005-10-19T06:00:00Z", "2005-10-19T06:05:00Z", "2005-10-19T06:20:00Z"]
    assert seen == [0, 1, 1, 2, 3]
    assert plant.written == {"V2": 50.0} and len(lines) == 3  # scale 100
