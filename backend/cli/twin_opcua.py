"""``ccmpc twin --via opcua ENDPOINT``: the digital twin behind the plant's protocol.

The twin hosts an OPC UA server (asyncua, in a thread with its own event loop) at ENDPOINT, as
a PLC or a SCADA server would: SWMM's readings go into its nodes and its outlets take the
setpoints a client wrote there; ``ccmpc gateway`` connects that server to ``ccmpc serve``, so
the whole plant side (the gateway's queue, its timing, the applied records) is played between
SWMM and the service. The twin still sets the service's replay clock and posts the forecasts
(the gateway does neither).

The nodes, in the namespace :data:`NAMESPACE` (index 2, the first after the server's own), all
Double, string ids:

- ``<tank>.volume`` (m3) and ``<tank>.depth`` (m) of every tank, each value stamped with the
  model time it was read at as its source time stamp (the gateway's ``timestamps = "source"``);
- ``<outlet>.setpoint`` (0..1 open, writable) and ``<outlet>.feedback`` (what SWMM applied) of
  every controlled outlet.

At a step the twin writes the readings, sets the service's clock, and waits (up to the twin's
``--wait``) until a client has written every setpoint; it applies what the setpoints hold then
(a setpoint not written keeps its value, as a PLC does; before any write: the network's safe
rule) and writes the feedback.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Coroutine
from datetime import UTC, datetime
from typing import Any, TypeVar
from urllib.parse import urlparse

from backend.cli.twin_client import Decision, Log
from solver.network import Network
from solver.plant import Reading, safe_settings

NAMESPACE = "urn:ccmpc:twin"
START_S = 120.0  # wall seconds the server may take to start (the standard address space)
T = TypeVar("T")


class TwinServerError(Exception):
    """The OPC UA server cannot be started (the message says why)."""


def check_endpoint(endpoint: str) -> str | None:
    """Why ``endpoint`` cannot be served (None: it can): opc.tcp://HOST:PORT[/path]."""
    url = urlparse(endpoint)
    if url.scheme != "opc.tcp" or not url.hostname:
        return f"must be opc.tcp://host:port[/path], got {endpoint!r}"
    try:
        port = url.port
    except ValueError:
        port = None
    if port is None:
        return f"needs a port (opc.tcp://host:PORT), got {endpoint!r}"
    return None


def node_ids(net: Network) -> dict[str, str]:
    """Every node the twin serves, by its name (``T1.volume``), as ``ns=2;s=NAME``."""
    names = [f"{t.name}.{q}" for t in net.tanks for q in ("volume", "depth")]
    names += [f"{t.orifice.name}.{k}" for t in net.controlled for k in ("setpoint", "feedback")]
    return {n: f"ns=2;s={n}" for n in names}


class TwinServer:
    """The OPC UA server of the twin; its methods are called from the twin's thread."""

    def __init__(self, endpoint: str, net: Network, log: Log) -> None:
        self.endpoint = endpoint
        self.net = net
        self.log = log
        self.outlets = [t.orifice.name for t in net.controlled]
        self.loop = asyncio.new_event_loop()
        self.thread: threading.Thread | None = None
        self.server: Any = None
        self.ids: dict[str, Any] = {}  # name -> NodeId
        self._setpoint_of: dict[Any, str] = {}  # setpoint NodeId -> outlet
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._written = threading.Condition()
        self._writes: dict[str, int] = dict.fromkeys(self.outlets, 0)  # outlet -> writes so far

    # --- the server's thread ---------------------------------------------------------------

    def start(self) -> None:
        """Start the server and return once it accepts connections."""
        self.thread = threading.Thread(target=self._run, daemon=True, name="ccmpc-twin-opcua")
        self.thread.start()
        if not self._ready.wait(START_S):
            raise TwinServerError(f"the OPC UA server did not start within {START_S:g} s")
        if self._error is not None:
            raise TwinServerError(f"cannot serve {self.endpoint}: {self._error}") from None

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        try:
            self.loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported by start()
            self._error = exc
        finally:
            self._ready.set()
            pending = asyncio.all_tasks(self.loop)
            for task in pending:
                task.cancel()
            self.loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            self.loop.close()

    async def _serve(self) -> None:
        import asyncua
        from asyncua.common.callback import CallbackType

        Server, ua = asyncua.Server, _ua()

        self._stop = asyncio.Event()
        server = Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name(f"ccmpc twin: {self.net.name}")
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        idx = await server.register_namespace(NAMESPACE)
        if idx != 2:  # the documented ids say ns=2
            raise TwinServerError(f"the namespace {NAMESPACE} got index {idx}, not 2")
        plant = await server.nodes.objects.add_object(ua.NodeId("Plant", idx), "Plant")
        safe = safe_settings(self.net)
        for name in node_ids(self.net):
            start = safe.get(name.split(".")[0], 0.0) if name.endswith(".setpoint") else 0.0
            node = await plant.add_variable(ua.NodeId(name, idx), name, float(start))
            self.ids[name] = node.nodeid
            if name.endswith(".setpoint"):
                await node.set_writable()
                self._setpoint_of[node.nodeid] = name.removesuffix(".setpoint")
        server.subscribe_server_callback(CallbackType.PostWrite, self._on_write)
        await server.start()
        self.server = server
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            await server.stop()

    def _on_write(self, event: Any, _dispatcher: Any) -> None:
        """A client's write request: count the setpoints it wrote (good status only)."""
        if not getattr(event, "is_external", False):
            return
        results = list(event.response_params or [])
        written = []
        for i, wv in enumerate(event.request_params.NodesToWrite):
            outlet = self._setpoint_of.get(wv.NodeId)
            if outlet is not None and i < len(results) and results[i].is_good():
                written.append(outlet)
        if written:
            with self._written:
                for outlet in written:
                    self._writes[outlet] += 1
                self._written.notify_all()

    def call(self, coro: Coroutine[Any, Any, T], timeout: float = 10.0) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self) -> None:
        if self.thread is None:
            return
        if self._stop is not None:
            with contextlib.suppress(RuntimeError):  # the loop ended already (it failed)
                self.loop.call_soon_threadsafe(self._stop.set)
        self.thread.join(30)
        self.thread = None

    # --- the twin's side -------------------------------------------------------------------

    async def _write(self, values: dict[str, float], stamp: datetime | None) -> None:
        ua = _ua()
        for name, value in values.items():
            dv = ua.DataValue(
                ua.Variant(float(value), ua.VariantType.Double),
                SourceTimestamp=stamp,
                ServerTimestamp=datetime.now(UTC),
            )
            await self.server.write_attribute_value(self.ids[name], dv)

    def write(self, values: dict[str, float], stamp: datetime | None = None) -> None:
        self.call(self._write(values, stamp))

    async def _read(self, names: list[str]) -> dict[str, float]:
        out = {}
        for name in names:
            dv = self.server.read_attribute_value(self.ids[name])
            out[name] = float(dv.Value.Value)
        return out

    def read(self, names: list[str]) -> dict[str, float]:
        return self.call(self._read(names))

    def writes(self) -> dict[str, int]:
        with self._written:
            return dict(self._writes)

    def wait_written(self, since: dict[str, int], until: float) -> set[str]:
        """The outlets whose setpoint was written after ``since`` (:meth:`writes`), waiting
        until every one was or the monotonic time ``until``."""
        with self._written:
            while True:
                done = {o for o in self.outlets if self._writes[o] > since[o]}
                left = until - time.monotonic()
                if len(done) == len(self.outlets) or left <= 0:
                    return done
                self._written.wait(left)


class OpcUaLink:
    """The twin's :class:`~backend.cli.twin_client.Link` through its OPC UA server."""

    def __init__(self, server: TwinServer, wait_s: float) -> None:
        self.server = server
        self.wait_s = wait_s
        self.outlets = server.outlets
        self._since = server.writes()
        self.written_steps = 0  # steps whose every setpoint was written

    def publish(self, reading: Reading) -> None:
        self._since = self.server.writes()  # a setpoint written from now on is this step's
        values = {f"{k}.volume": max(0.0, v) for k, v in reading.volume.items()}
        values |= {f"{k}.depth": max(0.0, v) for k, v in reading.depth.items()}
        self.server.write(values, reading.time)

    def settings(self, t_k: datetime, down_until: float | None) -> Decision:
        done = self.server.wait_written(self._since, time.monotonic() + self.wait_s)
        raw = self.server.read([f"{o}.setpoint" for o in self.outlets])
        settings, bad = {}, []
        for o in self.outlets:
            v = raw[f"{o}.setpoint"]
            if math.isfinite(v):
                settings[o] = v
            else:
                bad.append(o)
        if len(done) == len(self.outlets) and not bad:
            return Decision(settings, "setpoints written over OPC UA", "fresh")
        missing = [o for o in self.outlets if o not in done]
        note = "the PLC holds its setpoints"
        if missing:
            note += f" (not written within {self.wait_s:g} s: {', '.join(missing)})"
        if bad:
            note += f" (not a number, kept: {', '.join(bad)})"
        return Decision(settings, note, "held")

    def applied(self, t_k: datetime, settings: dict[str, float], note: str) -> None:
        self.server.write({f"{o}.feedback": v for o, v in settings.items()}, t_k)


def _ua() -> Any:
    """asyncua's ``ua`` (its stubs type ids and times as its own aliases)."""
    from asyncua import ua

    return ua
