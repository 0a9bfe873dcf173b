"""The plant over MQTT (aiomqtt): a level topic per tank and a feedback topic per outlet
subscribed with the configured QoS (1 by default), setpoints published (retained by default, so
that a PLC that reconnects reads the last). A payload is a number, or JSON with the number at
``json_key`` (and optionally the plant's time at ``"time"``).

A task of its own keeps the connection: it connects, subscribes and reads the messages, and on
a lost connection waits ``reconnect_s`` and connects again; a level is handed to the gateway
as it arrives, the newest of each topic is kept for the step's sample and the feedback."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import ssl
from datetime import UTC, datetime
from typing import Any

from backend.gateway.config import GatewayConfig, MqttConfig
from backend.gateway.plant import Log, OnLevel, PlantError

CONNECT_WAIT_S = 5.0  # start() waits this long for the first connection


class MqttPlant:
    def __init__(self, cfg: GatewayConfig, log: Log) -> None:
        assert cfg.mqtt is not None
        self.mq: MqttConfig = cfg.mqtt
        self.levels = {str(t.topic): name for name, t in cfg.tanks.items()}
        self.setpoints = {name: o.setpoint for name, o in cfg.outlets.items()}
        self.feedbacks = {str(o.feedback): name for name, o in cfg.outlets.items() if o.feedback}
        self.log = log
        self.on_level: OnLevel | None = None
        self.client: Any = None
        self.last_level: dict[str, tuple[float, datetime | None]] = {}
        self.last_feedback: dict[str, float] = {}
        self._task: asyncio.Task[None] | None = None
        self._connected = asyncio.Event()

    async def start(self, on_level: OnLevel) -> None:
        self.on_level = on_level
        if self._task is None:
            self._task = asyncio.create_task(self._keep(), name="ccmpc-gateway-mqtt")
        try:
            await asyncio.wait_for(self._connected.wait(), CONNECT_WAIT_S)
        except TimeoutError:
            raise PlantError(
                f"cannot connect to the broker {self.mq.host}:{self.mq.port} (trying again)"
            ) from None

    def _client(self) -> Any:
        import aiomqtt

        tls: ssl.SSLContext | None = None
        if self.mq.tls:
            tls = ssl.create_default_context(
                cafile=str(self.mq.ca_file) if self.mq.ca_file else None
            )
        return aiomqtt.Client(
            self.mq.host,
            self.mq.port,
            username=self.mq.user,
            password=self.mq.password,
            identifier=self.mq.client_id,
            keepalive=self.mq.keepalive_s,
            tls_context=tls,
            clean_session=False,  # the broker keeps the subscriptions (QoS 1) while away
            timeout=10.0,
        )

    async def _keep(self) -> None:
        import aiomqtt

        failing = False
        while True:
            try:
                async with self._client() as client:
                    for topic in [*self.levels, *self.feedbacks]:
                        await client.subscribe(topic, qos=self.mq.qos)
                    self.client = client
                    self._connected.set()
                    self.log(f"mqtt: connected to {self.mq.host}:{self.mq.port}")
                    failing = False
                    async for message in client.messages:
                        self._message(str(message.topic), message.payload)
            except aiomqtt.MqttError as exc:
                if not failing:
                    self.log(f"mqtt: broker {self.mq.host}:{self.mq.port}: {exc}; trying again")
                failing = True
            finally:
                self.client = None
                self._connected.clear()
            await asyncio.sleep(self.mq.reconnect_s)

    def _parse(self, payload: Any) -> tuple[float, datetime | None] | None:
        text = payload.decode("utf-8", "replace") if isinstance(payload, bytes) else str(payload)
        stamp = None
        try:
            if self.mq.payload == "json":
                data = json.loads(text)
                value = float(data[self.mq.json_key])
                if isinstance(data.get("time"), str):
                    t = datetime.fromisoformat(data["time"].replace("Z", "+00:00"))
                    stamp = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
            else:
                value = float(text)
        except (ValueError, KeyError, TypeError, AttributeError):
            return None
        return (value, stamp) if math.isfinite(value) else None

    def _message(self, topic: str, payload: Any) -> None:
        parsed = self._parse(payload)
        if topic in self.levels:
            tank = self.levels[topic]
            if parsed is None:
                self.log(f"mqtt: the level of {tank} on {topic} is not a number: {payload!r}")
                return
            self.last_level[tank] = parsed
            if self.on_level is not None:
                self.on_level(tank, parsed[0], parsed[1])
        elif topic in self.feedbacks and parsed is not None:
            self.last_feedback[self.feedbacks[topic]] = parsed[0]

    async def read_levels(self) -> dict[str, tuple[float, datetime | None]]:
        """The newest level of each tank received (while connected)."""
        if self.client is None:
            return {}
        return dict(self.last_level)

    async def write(self, outlet: str, value: float) -> str | None:
        client = self.client
        if client is None:
            return f"not connected to the broker {self.mq.host}:{self.mq.port}"
        payload = (
            json.dumps({self.mq.json_key: value})
            if self.mq.payload == "json"
            else repr(float(value))
        )
        try:
            await client.publish(
                self.setpoints[outlet], payload, qos=self.mq.qos, retain=self.mq.retain, timeout=10
            )
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"
        return None

    async def read_feedback(self, outlet: str) -> float | None:
        """The newest position received (None while not connected: it may be old)."""
        return None if self.client is None else self.last_feedback.get(outlet)

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
