"""What the gateway tests run against, all started by the tests: an OPC UA server (asyncua, in a
thread with its own event loop) with a level node per Astlingen tank and a setpoint and a
feedback node per controlled outlet whose actuator follows its setpoint (unless stuck); and the
service's app served by uvicorn in a thread on a replay clock, with its operations loop
running, that can be stopped and started again on the same database and port."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Coroutine, Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

import httpx
import uvicorn

from backend.app import create_app
from backend.services.tokens import create_token
from tests.backend.conftest import forecast_bytes, make_settings

TANKS = ("T1", "T2", "T3", "T4", "T5", "T6")
OUTLETS = ("V2", "V3", "V4", "V6")
NS = "urn:ccmpc:test-plant"
T = TypeVar("T")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class UaPlant:
    """The OPC UA server: ``node(name)`` is the id the gateway maps (``ns=2;s=T1.level``)."""

    endpoint: str
    loop: asyncio.AbstractEventLoop
    idx: int
    nodes: dict[str, Any]
    stuck: set[str] = field(default_factory=set)  # outlets whose actuator does not move

    def node(self, name: str) -> str:
        return f"ns={self.idx};s={name}"

    def call(self, coro: Coroutine[Any, Any, T], timeout: float = 10) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def set(self, name: str, value: float) -> None:
        self.call(self.nodes[name].write_value(float(value)))

    def get(self, name: str) -> float:
        return float(self.call(self.nodes[name].read_value()))

    def reset(self, levels: float = 1.0) -> None:
        self.stuck.clear()
        for t in TANKS:
            self.set(f"{t}.level", levels * 100)  # in cm
        for o in OUTLETS:
            self.set(f"{o}.setpoint", 0.0)
            self.set(f"{o}.feedback", 0.0)


def certificate(folder: Path, name: str, uri: str, server: bool) -> tuple[Path, Path]:
    """A self-signed OPC UA application certificate (DER) and its key (PEM) for ``uri``."""
    from asyncua.crypto import cert_gen
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = cert_gen.generate_private_key()
    usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
    sans: list[x509.GeneralName] = [x509.UniformResourceIdentifier(uri), x509.DNSName("localhost")]
    cert = cert_gen.generate_self_signed_app_certificate(key, name, {}, sans, [usage])
    der, pem = folder / f"{name}.der", folder / f"{name}.pem"
    der.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    pem.write_bytes(cert_gen.dump_private_key_as_pem(key))
    return der, pem


async def _serve_plant(
    ready: threading.Event,
    box: dict[str, Any],
    stop: asyncio.Event,
    stuck: set[str],
    folder: Path,
) -> None:
    from asyncua import Server, ua

    server = Server()
    await server.init()
    port = free_port()
    server.set_endpoint(f"opc.tcp://127.0.0.1:{port}/plant/")
    # unsecured, and Basic256Sha256 signed or signed and encrypted with the server's certificate
    await server.set_application_uri("urn:ccmpc:test-plant")
    server.set_security_policy(
        [
            ua.SecurityPolicyType.NoSecurity,
            ua.SecurityPolicyType.Basic256Sha256_Sign,
            ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt,
        ]
    )
    der, pem = certificate(folder, "plant", "urn:ccmpc:test-plant", server=True)
    await server.load_certificate(str(der))
    await server.load_private_key(str(pem))
    idx = await server.register_namespace(NS)
    plant = await server.nodes.objects.add_object(idx, "Plant")
    nodes: dict[str, Any] = {}
    for t in TANKS:
        name = f"{t}.level"
        nodes[name] = await plant.add_variable(ua.NodeId(name, idx), name, 100.0)
    for o in OUTLETS:
        for kind in ("setpoint", "feedback"):
            name = f"{o}.{kind}"
            nodes[name] = await plant.add_variable(ua.NodeId(name, idx), name, 0.0)
        await nodes[f"{o}.setpoint"].set_writable()
    # a setpoint the gateway may not write
    nodes["V6.locked"] = await plant.add_variable(ua.NodeId("V6.locked", idx), "V6.locked", 0.0)
    await server.start()
    box.update(endpoint=f"opc.tcp://127.0.0.1:{port}/plant/", idx=idx, nodes=nodes)
    ready.set()
    try:
        while not stop.is_set():  # the actuators follow their setpoints
            for o in OUTLETS:
                if o not in stuck:
                    sp = await nodes[f"{o}.setpoint"].read_value()
                    if await nodes[f"{o}.feedback"].read_value() != sp:
                        await nodes[f"{o}.feedback"].write_value(float(sp))
            await asyncio.sleep(0.02)
    finally:
        await server.stop()


def ua_plant(folder: Path) -> Iterator[UaPlant]:
    """The server for a module's tests (its start takes seconds: the standard address space);
    its certificate in ``folder``."""
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    box: dict[str, Any] = {}
    stuck: set[str] = set()
    stop = asyncio.Event()

    def run() -> None:
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(_serve_plant(ready, box, stop, stuck, folder))
        finally:  # the sessions of clients that went away without closing them
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.close()

    thread = threading.Thread(target=run, daemon=True, name="opcua-plant")
    thread.start()
    assert ready.wait(120), "the OPC UA server did not start"
    plant = UaPlant(box["endpoint"], loop, box["idx"], box["nodes"], stuck)
    try:
        yield plant
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(20)


class Service:
    """The app with ``[operations]`` on a replay clock (the loop thread running), served by
    uvicorn on a fixed port; :meth:`stop` and :meth:`start` again on the same database."""

    def __init__(self, tmp: Path, **ops: Any) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.ops = {
            "enabled": True,
            "clock": "replay",
            "horizon": 6,
            "grace_s": 30.0,
            "tick_s": 0.02,
            "controller": "ccmpc",
        } | ops
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None
        self.app: Any = None
        self.tokens: dict[str, str] = {}

    def start(self, at: datetime) -> None:
        settings = make_settings(self.tmp, operations=self.ops, workers=0)
        self.app = create_app(settings, start_jobs=False)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            assert time.monotonic() < deadline and self.thread.is_alive(), "not started"
            time.sleep(0.05)
        if not self.tokens:
            with self.app.state.sessions.begin() as s:
                for scope in ("observe", "operate", "write"):
                    self.tokens[scope] = create_token(s, f"gw-{scope}", scope)[1]
        self.app.state.clock.set(at, 1e-9)  # stopped at ``at``
        self.app.state.operations.start()

    def at(self, t: datetime) -> None:
        self.app.state.clock.set(t, 1e-9)

    def stop(self) -> None:
        if self.server is not None and self.thread is not None:
            self.server.should_exit = True
            self.thread.join(20)
            self.server = None

    def get(self, path: str, **params: Any) -> Any:
        h = {"Authorization": f"Bearer {self.tokens['write']}"}
        r = httpx.get(f"{self.url}/api/v1{path}", headers=h, params=params, timeout=10)
        assert r.status_code == 200, r.text
        return r.json()

    def forecast(self, ref: datetime, steps: int = 48) -> None:
        h = {"Authorization": f"Bearer {self.tokens['write']}"}
        files = {"file": ("fc.csv", forecast_bytes(steps=steps, ref=ref), "text/csv")}
        r = httpx.post(f"{self.url}/api/v1/forecasts", headers=h, files=files, timeout=30)
        assert r.status_code == 201, r.text

    def rows(self, sql: str, *args: Any) -> list[tuple[Any, ...]]:
        import sqlite3

        with sqlite3.connect(self.tmp / "ccmpc.db") as con:
            return con.execute(sql, args).fetchall()
