"""The settings of the rain-to-inflow conversion's starting state: the service's
``[runoff]`` section, an ingestion source's ``runoff`` on top of it. They reach a run-off job as
its params (:meth:`RunoffSettings.job_params`), read by :mod:`backend.runoff.state`.

Example ``ccmpc.toml``::

    [runoff]
    warmup_s = 86400             # observed rain before the issue time when no state is saved
    hotstart = "/data/swmm-live" # a SWMM hot start file, or a folder of them (named below)
    chain = true                 # each conversion saves its state for the next one
    state_dir = "/var/lib/ccmpc/runoff-states"  # default: beside the database file
    save_after_s = 3600          # the state is saved this long after the issue time
    state_max_age_s = 21600      # an older saved state is not used (warm-up instead)

A folder of states (``hotstart`` as a folder, and ``state_dir/<network>/``) holds files named
``<YYYYmmddTHHMMSSZ>[_anything].hsf``: the model time (UTC) of the state. The chain names its
own ``<time>_rain<forecast id>.hsf``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

_MAX_S = 30 * 86400.0


class RunoffOverride(BaseModel):
    """An ingestion source's own run-off settings (unset: the service's)."""

    model_config = ConfigDict(extra="forbid")
    warmup_s: float | None = Field(None, ge=0, le=_MAX_S)
    hotstart: Path | None = None
    chain: bool | None = None
    save_after_s: float | None = Field(None, gt=0, le=_MAX_S)
    state_max_age_s: float | None = Field(None, ge=0, le=_MAX_S)


class RunoffSettings(BaseModel):
    """Where a rain forecast's run-off starts (backend/runoff/state.py says the order)."""

    model_config = ConfigDict(extra="forbid")
    warmup_s: float = Field(86400.0, ge=0, le=_MAX_S)
    hotstart: Path | None = None  # a hot start file or a folder of them
    chain: bool = True
    state_dir: Path | None = None  # None: <database stem>-runoff-states beside a database file
    save_after_s: float = Field(3600.0, gt=0, le=_MAX_S)
    state_max_age_s: float = Field(21600.0, ge=0, le=_MAX_S)

    def job_params(
        self,
        default_dir: Path,
        override: RunoffOverride | None = None,
        interval_s: float | None = None,
    ) -> dict[str, Any]:
        """A run-off job's params: these settings with ``override`` on top; a source's
        ``interval_s`` is its next expected issue time (unless ``save_after_s`` says one)."""
        own = override.model_dump(exclude_none=True) if override is not None else {}
        if interval_s is not None and "save_after_s" not in own:
            own["save_after_s"] = interval_s
        merged = self.model_dump() | own
        hot = merged["hotstart"]
        state_dir = merged["state_dir"] or default_dir
        return {
            "warmup_s": float(merged["warmup_s"]),
            "hotstart": str(Path(hot).resolve()) if hot is not None else None,
            "chain": bool(merged["chain"]),
            "state_dir": str(Path(state_dir).resolve()),
            "save_after_s": float(merged["save_after_s"]),
            "state_max_age_s": float(merged["state_max_age_s"]),
        }
