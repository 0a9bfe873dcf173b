"""What the gateway applies at a control step, from the service's answer and what it held: the
settings in force while they are valid, else the network's safe rule. Pure functions."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

FRESH, HELD, SERVICE_FALLBACK, LOCAL_FALLBACK = "fresh", "held", "service fallback", "safe rule"


def iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat().replace("+00:00", "Z")


def parse_time(text: object) -> datetime | None:
    """An ISO 8601 time as aware UTC (no offset: UTC); None if it is none."""
    if not isinstance(text, str):
        return None
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _settings(raw: object) -> dict[str, float]:
    if not isinstance(raw, Mapping):
        return {}
    return {
        str(k): float(v)
        for k, v in raw.items()
        if isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v <= 1.0
    }


def safe_rule_from(network: Mapping[str, Any] | None, current: Mapping[str, Any] | None) -> dict:
    """The network's safe rule as far as the service tells it (outlet -> setting; {}: it does
    not say). The one place that knows where the service publishes it:

    1. the network's description (``GET /networks/{name}``), if it carries ``safe_rule``
       (outlet -> setting, or ``{"settings": {...}}``);
    2. ``GET /operations/current`` while it publishes the safe rule (``source`` "fallback":
       before the first step, past the expiry, or a step that could not plan), without the
       outlets an override holds then.
    """
    if network is not None:
        rule = network.get("safe_rule")
        if isinstance(rule, Mapping):
            found = _settings(rule.get("settings", rule))
            if found:
                return found
    if current is not None and current.get("source") == "fallback":
        held = {
            str(o.get("outlet")) for o in current.get("overrides") or [] if isinstance(o, Mapping)
        }
        return {k: v for k, v in _settings(current.get("settings")).items() if k not in held}
    return {}


@dataclass(frozen=True)
class Held:
    """Settings the service made, valid until ``valid_until``."""

    settings: dict[str, float]
    valid_until: datetime
    source: str
    time: str | None
    step_id: int | None

    def to_json(self) -> dict[str, Any]:
        return {
            "settings": self.settings,
            "valid_until": iso(self.valid_until),
            "source": self.source,
            "time": self.time,
            "step_id": self.step_id,
        }

    @classmethod
    def of_json(cls, data: Any) -> Held | None:
        if not isinstance(data, Mapping):
            return None
        until = parse_time(data.get("valid_until"))
        if until is None:
            return None
        step = data.get("step_id")
        return cls(
            _settings(data.get("settings")),
            until,
            str(data.get("source", "")),
            data.get("time"),
            step if isinstance(step, int) else None,
        )


@dataclass(frozen=True)
class Decision:
    settings: dict[str, float]
    kind: str  # FRESH, HELD, SERVICE_FALLBACK, LOCAL_FALLBACK
    note: str


def decide(
    current: Mapping[str, Any] | None,
    held: Held | None,
    now: datetime,
    safe: Mapping[str, float],
    outlets: list[str],
    down_since: datetime | None = None,
) -> tuple[Decision, Held | None]:
    """What to write at ``now``: the service's answer (``current``, None: no answer) while it
    is valid; else the settings held while they are valid; else the safe rule ``safe``."""
    if current is not None:
        settings = _settings(current.get("settings"))
        until = parse_time(current.get("valid_until"))
        source = str(current.get("source", ""))
        expired = bool(current.get("expired")) or until is None or until <= now
        ident = f"step {current.get('step_id')} of {current.get('time')} ({source})"
        if not expired and until is not None:
            step = current.get("step_id")
            held = Held(
                settings,
                until,
                source,
                current.get("time"),
                step if isinstance(step, int) else None,
            )
            kind = SERVICE_FALLBACK if source == "fallback" else FRESH
            return Decision(settings, kind, ident), held
        if source == "fallback":  # the service publishes its safe rule itself
            note = f"{ident}: expired, the service's safe rule"
            return Decision(settings, SERVICE_FALLBACK, note), held
    if held is not None and held.valid_until > now:
        note = (
            f"held: {held.source} settings of step {held.step_id} of {held.time}, valid "
            f"until {iso(held.valid_until)} (the service did not answer)"
        )
        return Decision(dict(held.settings), HELD, note), held
    last = iso(held.valid_until) if held is not None else "never"
    away = f" since {iso(down_since)}" if down_since is not None else ""
    note = (
        f"gateway safe rule: the service cannot be reached{away} and no settings are in force "
        f"(the last were valid until {last})"
    )
    return Decision({o: float(safe[o]) for o in outlets if o in safe}, LOCAL_FALLBACK, note), held
