"""The gateway's side of the REST contract: levels in with the observe token, the settings in
force and the applied records with the operate token. Only the REST API, never the service's
modules (the gateway runs on another machine)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import httpx

from backend.gateway.config import ServiceConfig

#: the prefix of every resource of the REST API (backend.vocabulary.API; a test keeps them equal)
API = "/api/v1"
#: statuses after which the same request may succeed later
TRANSIENT = frozenset({408, 425, 429, 500, 502, 503, 504})


@dataclass(frozen=True)
class Answer:
    """What a request came back with: ``ok`` (2xx), ``down`` (no answer or a status that may
    pass: the request is tried again later), else refused for good (``status``, ``detail``)."""

    ok: bool
    down: bool
    status: int | None = None
    body: Any = None
    detail: str = ""

    @property
    def refused(self) -> bool:
        return not self.ok and not self.down


class ServiceClient:
    def __init__(self, cfg: ServiceConfig, network: str, transport: Any = None) -> None:
        timeout = httpx.Timeout(cfg.timeout_s, connect=cfg.connect_timeout_s)
        verify: Any = str(cfg.ca_file) if cfg.ca_file is not None else True
        self.network = network
        self.base = cfg.url + API
        self._observe = httpx.AsyncClient(
            base_url=self.base,
            headers={"Authorization": f"Bearer {cfg.observe_token}"},
            timeout=timeout,
            verify=verify,
            transport=transport,
        )
        self._operate = httpx.AsyncClient(
            base_url=self.base,
            headers={"Authorization": f"Bearer {cfg.operate_token}"},
            timeout=timeout,
            verify=verify,
            transport=transport,
        )

    async def close(self) -> None:
        await self._observe.aclose()
        await self._operate.aclose()

    async def _call(self, client: httpx.AsyncClient, method: str, path: str, **kw: Any) -> Answer:
        try:
            r = await client.request(method, path, **kw)
        except httpx.HTTPError as exc:
            return Answer(False, True, detail=f"{type(exc).__name__}: {exc}".rstrip(": "))
        try:
            body = r.json()
        except ValueError:
            body = None
        if r.status_code < 300:
            return Answer(True, False, r.status_code, body)
        detail = f"HTTP {r.status_code} {r.text[:500]}"
        return Answer(False, r.status_code in TRANSIENT, r.status_code, body, detail)

    async def whoami(self, observe: bool = False) -> Answer:
        """GET /auth/me with the operate token, or the observe token (which may read nothing:
        403 when it is one)."""
        return await self._call(self._observe if observe else self._operate, "GET", "/auth/me")

    async def clock(self) -> Answer:
        """GET /clock: the service's time (``time``, null while a replay clock is not set)
        and ``speed``."""
        return await self._call(self._operate, "GET", "/clock")

    async def describe(self) -> Answer:
        """GET /networks/{name}: the network's tanks, outlets and ``dt``."""
        return await self._call(self._operate, "GET", f"/networks/{self.network}")

    async def current(self) -> Answer:
        return await self._call(
            self._operate, "GET", "/operations/current", params={"network": self.network}
        )

    async def post_observations(self, source: str, rows: list[dict[str, Any]]) -> Answer:
        body = {"source": source, "observations": rows}
        return await self._call(
            self._observe, "POST", "/observations", params={"network": self.network}, json=body
        )

    async def post_applied(self, body: dict[str, Any]) -> Answer:
        return await self._call(
            self._operate,
            "POST",
            "/operations/applied",
            params={"network": self.network},
            json=body,
        )
