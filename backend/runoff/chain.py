"""The chain of run-off states: each rain-to-inflow conversion saves SWMM's state at
the next expected issue time; the next conversion starts from the newest saved state at or
before its own issue time, plus a short warm-up of the rain from that time on.

The store is a folder per network, ``<state_dir>/<network>/``, one SWMM hot start file per
state, named ``<YYYYmmddTHHMMSSZ>_rain<forecast id>.hsf`` (the model time of the state, UTC,
and the rain forecast whose run saved it). An operator's folder of states (``[runoff]
hotstart`` as a folder, e.g. written by the live model) is read by the same rule: any
``*.hsf`` whose name starts with such a time. No table: the file names are the index.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

_NAME = re.compile(r"^(\d{8}T\d{6}Z)(?:_rain(\d+))?.*\.hsf$", re.IGNORECASE)
_STAMP = "%Y%m%dT%H%M%SZ"


@dataclass(frozen=True)
class SavedState:
    path: Path
    time: datetime  # tz-aware UTC
    forecast_id: int | None  # the rain forecast whose conversion saved it (None: not the chain)
    source: str  # "chain" | "folder"

    def describe(self) -> str:
        at = self.time.strftime("%Y-%m-%dT%H:%M:%SZ")
        if self.forecast_id is not None:
            return f"hotstart from forecast #{self.forecast_id}'s state at {at}"
        return f"hotstart from {self.path.name} (state at {at})"

    def to_meta(self) -> dict[str, Any]:
        return {
            "file": self.path.name,
            "time": self.time.isoformat(),
            "source": self.source,
            "rain_forecast_id": self.forecast_id,
        }


def network_dir(state_dir: str | Path, network: str) -> Path:
    return Path(state_dir) / re.sub(r"[^A-Za-z0-9._-]", "_", network)


def states(folder: Path, source: str) -> list[SavedState]:
    """The states in ``folder`` (named by the scheme), any order; none if it does not exist."""
    out: list[SavedState] = []
    if not folder.is_dir():
        return out
    for p in folder.iterdir():
        m = _NAME.match(p.name)
        if m is None or not p.is_file():
            continue
        t = datetime.strptime(m.group(1).upper(), _STAMP).replace(tzinfo=UTC)
        fid = int(m.group(2)) if m.group(2) and source == "chain" else None
        out.append(SavedState(p, t, fid, source))
    return out


def newest(params: dict[str, Any], network: str, issue: datetime) -> SavedState | None:
    """The newest state at or before ``issue`` and at most ``state_max_age_s`` older, from the
    chain's store (``chain``) and an operator's folder (``hotstart`` a folder); at the same time
    the operator's (a live state) wins, then the newest forecast."""
    found: list[SavedState] = []
    hot = params.get("hotstart")
    if hot and Path(str(hot)).is_dir():
        found += states(Path(str(hot)), "folder")
    if params.get("chain") and params.get("state_dir"):
        found += states(network_dir(str(params["state_dir"]), network), "chain")
    oldest = issue - timedelta(seconds=float(params.get("state_max_age_s", 21600.0)))
    usable = [s for s in found if oldest <= s.time <= issue]
    if not usable:
        return None
    return max(usable, key=lambda s: (s.time, s.source == "folder", s.forecast_id or 0))


@dataclass(frozen=True)
class SaveTarget:
    offset_s: float  # after the issue time
    time: datetime
    tmp: Path  # SWMM writes here; :func:`keep` moves it to ``path``
    path: Path


def save_target(
    params: dict[str, Any],
    network: str,
    issue: datetime | None,
    horizon_s: float,
    dt: float,
    forecast_id: int,
) -> SaveTarget | None:
    """Where and when a conversion saves its state: ``save_after_s`` after the issue time, on
    the step grid, at most the forecast's end; None when the chain is off or no issue time."""
    if not params.get("chain") or not params.get("state_dir") or issue is None:
        return None
    after = float(params.get("save_after_s", 3600.0))
    offset = min(round(after / dt) * dt, (horizon_s // dt) * dt)
    if offset <= 0:
        return None
    t = issue.astimezone(UTC) + timedelta(seconds=offset)
    folder = network_dir(str(params["state_dir"]), network)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{t.strftime(_STAMP)}_rain{forecast_id}.hsf"
    tmp = folder / f".{path.name}.{os.getpid()}.tmp"
    return SaveTarget(offset, t, tmp, path)


def keep(target: SaveTarget | None) -> dict[str, Any]:
    """Move the saved state into the store; what the stored forecast's meta says of it."""
    if target is None:
        return {}
    if not target.tmp.is_file():
        return {"state_saved": None}
    target.tmp.replace(target.path)
    return {"state_saved": {"file": target.path.name, "time": target.time.isoformat()}}


def discard(target: SaveTarget | None) -> None:
    if target is not None:
        target.tmp.unlink(missing_ok=True)
