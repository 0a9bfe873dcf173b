"""``ccmpc gateway`` over MQTT: an amqtt broker and a PLC (an aiomqtt client publishing the
levels and echoing each setpoint on its feedback topic, or not for a stuck one) started by the
test, the service's app under uvicorn on a replay clock. Levels in as observations, settings out
on the setpoint topics with QoS 1, the applied record with the feedback (the plant's time
stamps kept); the broker gone, every write fails and the step says so."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from backend.gateway.config import GatewayConfig, parse_config
from backend.gateway.loop import Gateway, StepReport
from backend.gateway.mqtt import MqttPlant
from backend.gateway.queue import DiskQueue
from backend.gateway.rules import FRESH
from backend.gateway.service import ServiceClient
from tests.backend.gateway_helpers import OUTLETS, TANKS, Service, free_port

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
LATE = timedelta(seconds=2)


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    svc = Service(tmp_path)
    svc.start(T0 + LATE)
    svc.forecast(T0)
    try:
        yield svc
    finally:
        svc.stop()


@contextlib.asynccontextmanager
async def broker(port: int) -> AsyncIterator[Any]:
    from amqtt.broker import Broker

    b = Broker(
        {
            "listeners": {"default": {"type": "tcp", "bind": f"127.0.0.1:{port}"}},
            "plugins": {
                "amqtt.plugins.authentication.AnonymousAuthPlugin": {"allow_anonymous": True}
            },
        }
    )
    await b.start()
    try:
        yield b
    finally:
        await b.shutdown()


class Plc:
    """Publishes levels (cm, retained) and moves each actuator to its setpoint."""

    def __init__(self, port: int, stuck: set[str]) -> None:
        self.port, self.stuck = port, stuck
        self.setpoints: dict[str, float] = {}
        self.client: Any = None

    async def run(self, ready: asyncio.Event) -> None:
        import aiomqtt

        async with aiomqtt.Client("127.0.0.1", self.port, identifier="plc") as client:
            self.client = client
            await client.subscribe("plant/+/setpoint", qos=1)
            ready.set()
            async for m in client.messages:
                outlet = str(m.topic).split("/")[1]
                value = float(json.loads(m.payload)["value"])
                self.setpoints[outlet] = value
                if outlet not in self.stuck:
                    await client.publish(f"plant/{outlet}/position", json.dumps({"value": value}))

    async def levels(self, cm: float) -> None:
        for t in TANKS:
            payload = json.dumps({"value": cm, "time": "2005-10-19T06:00:01Z"})
            await self.client.publish(f"plant/{t}/level", payload, qos=1, retain=True)


def config(svc: Service, port: int, monkeypatch: pytest.MonkeyPatch) -> GatewayConfig:
    monkeypatch.setenv("GW_OBSERVE", svc.tokens["observe"])
    monkeypatch.setenv("GW_OPERATE", svc.tokens["operate"])
    return parse_config(
        {
            "network": "astlingen",
            "source": "broker-gw",
            "timestamps": "source",
            "service": {
                "url": svc.url,
                "observe_token_env": "GW_OBSERVE",
                "operate_token_env": "GW_OPERATE",
                "timeout_s": 2,
                "connect_timeout_s": 0.5,
                "settings_wait_s": 30,  # it returns once the step is planned
            },
            "mqtt": {
                "host": "127.0.0.1",
                "port": port,
                "client_id": "gw-test",
                "payload": "json",
                "reconnect_s": 0.2,
            },
            "control": {"feedback_wait_s": 1.0},
            "tanks": {t: {"topic": f"plant/{t}/level", "unit": "cm"} for t in TANKS},
            "outlets": {
                o: {"setpoint": f"plant/{o}/setpoint", "feedback": f"plant/{o}/position"}
                for o in OUTLETS
            },
        }
    )


def test_mqtt_levels_in_settings_out_and_a_lost_broker(
    service: Service, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    port = free_port()
    cfg = config(service, port, monkeypatch)
    logs: list[str] = []
    plc = Plc(port, {"V4"})

    async def scenario() -> tuple[StepReport, StepReport]:
        queue = DiskQueue(tmp_path / "gw.db")
        plant = MqttPlant(cfg, logs.append)
        client = ServiceClient(cfg.service, cfg.network)
        gw = Gateway(
            cfg, plant, client, queue, now=lambda: T0 + LATE, log=logs.append, health=logs.append
        )
        try:
            async with broker(port):
                ready = asyncio.Event()
                task = asyncio.create_task(plc.run(ready))
                await asyncio.wait_for(ready.wait(), 5)
                await plc.levels(80.0)
                await gw.start()
                for _ in range(100):  # the retained levels reach the gateway
                    if queue.sizes()[0] >= len(TANKS):
                        break
                    await asyncio.sleep(0.02)
                first = await gw.step()
                task.cancel()
            await asyncio.sleep(0.3)  # the broker is gone
            second = await gw.step()
            return first, second
        finally:
            await plant.close()
            await client.close()
            queue.close()

    first, second = asyncio.run(scenario())
    assert first.kind == FRESH, logs
    latest = service.get("/observations/latest", quantity="depth")["items"]
    assert {o["sensor"]: o["value"] for o in latest} == pytest.approx(dict.fromkeys(TANKS, 0.8))
    assert {o["time"][:19] for o in latest} == {"2005-10-19T06:00:01"}  # the plant's time
    current = service.get("/operations/current")
    assert plc.setpoints == pytest.approx(current["settings"])  # QoS 1, every outlet
    applied = sorted(service.get("/operations/history")["applied"]["items"], key=lambda a: a["id"])
    assert applied[0]["settings"]["V3"] == pytest.approx(current["settings"]["V3"])
    assert "V4: no feedback" in applied[0]["note"] or "V4: feedback" in applied[0]["note"]
    assert sorted(second.failed) == sorted(OUTLETS)  # no broker: every write failed, reported
    assert "write failed" in second.line()
