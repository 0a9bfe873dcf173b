"""The plant over OPC UA (asyncua): a subscription to every level node (or polling), setpoints
written as Double, feedback read. A lost connection is noticed at the next request and made
again no sooner than ``reconnect_s`` later; meanwhile every request fails with
:class:`~backend.gateway.plant.PlantError`.

Every call into asyncua is bounded by :func:`bounded`, not by ``asyncio.wait_for``: asyncua's
client swallows the cancellation of whoever awaits its own tasks' ends (``Client._cancel_task``,
which ``disconnect`` calls), so ``wait_for(client.disconnect(), t)`` runs on past ``t`` until
the close has finished by itself (Python 3.11's ``wait_for`` waits for the cancelled call to
end); :func:`bounded` stops waiting at ``t`` and leaves the call to end on its own. A
disconnect that overruns has its socket closed."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Coroutine
from datetime import UTC, datetime
from typing import Any, TypeVar

from backend.gateway.config import GatewayConfig, OpcUaConfig
from backend.gateway.plant import Log, OnLevel, PlantError

T = TypeVar("T")


#: calls into asyncua that overran their bound, left to end by themselves (kept referenced)
_STRAY: set[asyncio.Task[Any]] = set()


async def bounded(aw: Coroutine[Any, Any, T], timeout: float) -> T:
    """``await aw``, but no longer than ``timeout`` seconds (then :class:`TimeoutError`), even
    when ``aw`` does not end on its cancellation: it is cancelled and left to end by itself."""
    task = asyncio.ensure_future(aw)
    try:
        done, _ = await asyncio.wait({task}, timeout=timeout)
    except asyncio.CancelledError:  # ours: do not wait for the call to end either
        _abandon(task)
        raise
    if not done:
        _abandon(task)
        raise TimeoutError(f"no answer within {timeout:g} s")
    return task.result()


def _abandon(task: asyncio.Task[Any]) -> None:
    task.cancel()
    _STRAY.add(task)
    task.add_done_callback(_ended)


def _ended(task: asyncio.Task[Any]) -> None:
    _STRAY.discard(task)
    if not task.cancelled():
        task.exception()  # retrieved: no "exception was never retrieved" at exit


def _utc(t: Any) -> datetime | None:
    if not isinstance(t, datetime):
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


class OpcUaPlant:
    def __init__(self, cfg: GatewayConfig, log: Log) -> None:
        assert cfg.opcua is not None
        self.ua: OpcUaConfig = cfg.opcua
        self.levels = {name: str(t.node) for name, t in cfg.tanks.items()}
        self.setpoints = {name: o.setpoint for name, o in cfg.outlets.items()}
        self.feedbacks = {name: o.feedback for name, o in cfg.outlets.items() if o.feedback}
        self.log = log
        self.client: Any = None
        self.on_level: OnLevel | None = None
        self._next_try = 0.0
        self._nodes: dict[str, Any] = {}
        self._poller: asyncio.Task[None] | None = None

    # --- the connection --------------------------------------------------------------------

    async def start(self, on_level: OnLevel) -> None:
        self.on_level = on_level
        if self.ua.levels == "poll" and self._poller is None:
            self._poller = asyncio.create_task(self._poll(), name="ccmpc-gateway-opcua-poll")
        await self._connect()

    async def _poll(self) -> None:
        """``levels = "poll"``: every level read each ``interval_s`` (while connected)."""
        while True:
            await asyncio.sleep(self.ua.interval_s)
            if self.on_level is None:
                continue
            for tank, (value, stamp) in (await self.read_levels()).items():
                self.on_level(tank, value, stamp)

    async def _connect(self) -> None:
        from asyncua import Client, ua
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        self._next_try = time.monotonic() + self.ua.reconnect_s
        client = Client(self.ua.endpoint, timeout=self.ua.timeout_s)
        client.application_uri = self.ua.application_uri
        try:
            if self.ua.security == "Basic256Sha256":
                mode = getattr(ua.MessageSecurityMode, self.ua.mode)
                await client.set_security(
                    SecurityPolicyBasic256Sha256,
                    certificate=str(self.ua.certificate),
                    private_key=str(self.ua.private_key),
                    server_certificate=(
                        str(self.ua.server_certificate) if self.ua.server_certificate else None
                    ),
                    mode=mode,
                )
            if self.ua.user is not None:
                client.set_user(self.ua.user)
                if self.ua.password is not None:
                    client.set_password(self.ua.password)
            await bounded(self._open(client), self.ua.timeout_s * 3)
        except Exception as exc:
            await self._close(client)
            raise PlantError(f"cannot connect to {self.ua.endpoint}: {_why(exc)}") from None
        self.client = client
        self.log(f"opcua: connected to {self.ua.endpoint} (security {self.ua.security})")

    async def _open(self, client: Any) -> None:
        """Connect ``client``, find the nodes, subscribe to the levels."""
        await client.connect()
        self._nodes = {
            key: client.get_node(node)
            for key, node in [
                *((f"level:{k}", v) for k, v in self.levels.items()),
                *((f"setpoint:{k}", v) for k, v in self.setpoints.items()),
                *((f"feedback:{k}", v) for k, v in self.feedbacks.items()),
            ]
        }
        if self.ua.levels == "subscribe":
            handler = _Changes(self)
            sub = await client.create_subscription(self.ua.interval_s * 1000, handler)
            nodes = [self._nodes[f"level:{k}"] for k in self.levels]
            handles = await sub.subscribe_data_change(nodes)
            bad = [k for k, h in zip(self.levels, handles, strict=True) if not isinstance(h, int)]
            if bad:
                self.log(f"opcua: cannot subscribe to the levels of {', '.join(bad)}")

    async def _close(self, client: Any) -> None:
        """Disconnect ``client`` within ``timeout_s``; past it, close its socket."""
        try:
            await bounded(client.disconnect(), self.ua.timeout_s)
        except Exception:
            with contextlib.suppress(Exception):
                client.disconnect_socket()

    async def _ready(self) -> None:
        if self.client is not None:
            return
        if time.monotonic() < self._next_try:
            raise PlantError(f"not connected to {self.ua.endpoint}")
        await self._connect()

    async def _lost(self, exc: BaseException) -> None:
        """A request failed: a connection error drops the connection (made again later)."""
        from asyncua import ua

        if isinstance(exc, ua.UaStatusCodeError):
            return  # the server answered: the connection is fine
        client, self.client = self.client, None
        self._next_try = time.monotonic() + self.ua.reconnect_s
        self.log(f"opcua: connection to {self.ua.endpoint} lost ({_why(exc)})")
        if client is not None:
            await self._close(client)

    async def close(self) -> None:
        poller, self._poller = self._poller, None
        if poller is not None:
            poller.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await poller
        client, self.client = self.client, None
        if client is not None:
            await self._close(client)

    # --- requests --------------------------------------------------------------------------

    async def _read(self, key: str) -> tuple[float, datetime | None]:
        await self._ready()
        try:
            dv = await bounded(
                self._nodes[key].read_data_value(raise_on_bad_status=True), self.ua.timeout_s
            )
        except Exception as exc:
            await self._lost(exc)
            raise PlantError(_why(exc)) from None
        return float(dv.Value.Value), _utc(dv.SourceTimestamp or dv.ServerTimestamp)

    async def read_levels(self) -> dict[str, tuple[float, datetime | None]]:
        out: dict[str, tuple[float, datetime | None]] = {}
        for tank in self.levels:
            try:
                out[tank] = await self._read(f"level:{tank}")
            except (PlantError, TypeError, ValueError) as exc:
                if self.client is None:
                    break  # not connected: every other read would fail as well
                self.log(f"opcua: cannot read the level of {tank}: {exc}")
        return out

    async def write(self, outlet: str, value: float) -> str | None:
        from asyncua import ua

        try:
            await self._ready()
        except PlantError as exc:
            return str(exc)
        node = self._nodes[f"setpoint:{outlet}"]
        try:
            dv = ua.DataValue(ua.Variant(float(value), ua.VariantType.Double))
            await bounded(node.write_value(dv), self.ua.timeout_s)
        except Exception as exc:
            await self._lost(exc)
            return _why(exc)
        return None

    async def read_feedback(self, outlet: str) -> float | None:
        if outlet not in self.feedbacks:
            return None
        try:
            value, _ = await self._read(f"feedback:{outlet}")
        except (PlantError, TypeError, ValueError):
            return None
        return value

    def _changed(self, node: Any, value: Any, data: Any) -> None:
        tank = next((k for k, n in self._nodes.items() if n == node and k.startswith("level:")), "")
        if not tank or self.on_level is None:
            return
        try:
            raw = float(value)
        except (TypeError, ValueError):
            self.log(f"opcua: the level of {tank[6:]} is not a number: {value!r}")
            return
        stamp = None
        try:
            dv = data.monitored_item.Value
            stamp = _utc(dv.SourceTimestamp or dv.ServerTimestamp)
        except AttributeError:
            pass
        self.on_level(tank[6:], raw, stamp)


class _Changes:
    """asyncua's subscription handler."""

    def __init__(self, plant: OpcUaPlant) -> None:
        self.plant = plant

    def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
        self.plant._changed(node, val, data)

    def status_change_notification(self, status: Any) -> None:
        self.plant.log(f"opcua: subscription status {status}")


def _why(exc: BaseException) -> str:
    text = str(exc).strip()
    name = type(exc).__name__
    return f"{name}: {text}" if text else name
