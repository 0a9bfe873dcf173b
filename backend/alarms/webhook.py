"""Webhook delivery: an HTTP POST of the message as JSON, signed with the target's secret.

Headers: ``X-Ccmpc-Signature: sha256=<hex HMAC-SHA256 of the body>``, ``X-Ccmpc-Event`` (e.g.
``alarm.raised``, ``settings``) and ``X-Ccmpc-Delivery`` (the delivery's id: the same on every
retry, so a receiver de-duplicates by it). A 2xx answer is delivered; anything else is retried.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from typing import Any

import httpx

from backend.config.alarms import WebhookTarget


class SendError(RuntimeError):
    """A delivery attempt failed (the message says why, for ``last_error``)."""


def body_of(payload: dict[str, Any]) -> bytes:
    """The exact bytes posted (and signed)."""
    return json.dumps(payload, sort_keys=True, separators=(",", ":")).encode("utf-8")


def signature(key: bytes, body: bytes) -> str:
    return "sha256=" + hmac.new(key, body, hashlib.sha256).hexdigest()


def verify(key: bytes, body: bytes, header: str) -> bool:
    """What a receiver checks: the signature header matches the body (constant time)."""
    return hmac.compare_digest(signature(key, body), header)


def send_webhook(target: WebhookTarget, delivery_id: int, payload: dict[str, Any]) -> None:
    body = body_of(payload)
    headers = {
        "Content-Type": "application/json",
        "User-Agent": "ccmpc",
        "X-Ccmpc-Signature": signature(target.key, body),
        "X-Ccmpc-Event": str(payload.get("type", "")),
        "X-Ccmpc-Delivery": str(delivery_id),
    }
    try:
        r = httpx.post(target.url, content=body, headers=headers, timeout=target.timeout_s)
    except httpx.HTTPError as exc:
        raise SendError(f"{type(exc).__name__}: {exc}") from None
    if not 200 <= r.status_code < 300:
        raise SendError(f"HTTP {r.status_code}: {r.text[:200]}")
