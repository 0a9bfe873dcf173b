"""The timing and safety rules every part of operations shares: the control-step grid, the
safe rule, and how overrides change the settings in force."""

from __future__ import annotations

import math
from collections.abc import Iterable
from datetime import UTC, datetime, timedelta

from solver.network import Network
from storage.models import Override


def boundary(now: datetime, dt: float) -> datetime:
    """The start of the control step containing ``now``: the newest multiple of ``dt`` seconds
    since the UNIX epoch (UTC) at or before it."""
    k = math.floor(now.timestamp() / dt + 1e-9)
    return datetime.fromtimestamp(k * dt, UTC)


def valid_until(t: datetime, dt: float, valid_steps: int) -> datetime:
    return t + timedelta(seconds=valid_steps * dt)


def safe_settings(network: Network) -> dict[str, float]:
    """The network's safe rule's settings (:attr:`Network.safe_rule`: ``[safe_rule]`` of its
    description, or the default; the same as :attr:`solver.controllers.MPCController.fallback`)."""
    return dict(network.safe_rule.settings)


def safe_in_force(network: Network, reason: str) -> str:
    """The warning of a step or of the settings in force that falls back, naming the rule."""
    return f"safe rule in force ({network.safe_rule.title}): {reason}"


def held(overrides: Iterable[Override]) -> dict[str, float]:
    """Outlet -> setting of the overrides in force (given oldest first: a later one wins)."""
    return {o.outlet: float(o.setting) for o in overrides}
