"""Which state a run-off job starts from (backend/runoff/state.py), on a temporary database."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.runoff.state import initial_state
from storage import repository as repo
from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.repository import observations as obs_repo

ISSUE = datetime(2005, 10, 19, 6, tzinfo=UTC)
GAUGES = ("RG1", "RG2")


@dataclass(frozen=True)
class Ob:
    """An observation as the repository stores it (storage.repository.observations), sent in
    its SI unit."""

    sensor: str
    quantity: str
    time: datetime
    value: float
    unit: str = "mm/h"

    @property
    def sent_value(self) -> float:
        return self.value

    @property
    def sent_unit(self) -> str:
        return self.unit


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    engine = make_engine(sqlite_url(tmp_path / "state.db"))
    upgrade(engine)
    yield session_factory(engine)
    engine.dispose()


def _rain_forecast(s: Session, ref: datetime, value: float, steps: int, tag: str) -> None:
    mean = np.full((steps, 2), value)
    repo.add_forecast(
        s,
        raw=tag.encode(),
        source="upload",
        kind="rain",
        inflows=GAUGES,
        mean=mean,
        std=np.zeros_like(mean),
        dt=300.0,
        reference_time=ref,
    )


def test_observed_rain_is_averaged_onto_the_steps(sessions: sessionmaker[Session]) -> None:
    with sessions.begin() as s:
        # one-minute values at RG1 in the last 10 minutes: 1..10 mm/h; RG2 nothing
        rows = [
            Ob("RG1", "rain", ISSUE - timedelta(minutes=10 - m), float(m + 1)) for m in range(10)
        ]
        rows.append(Ob("RG1", "rain", ISSUE, 99.0))  # at the issue time: not warm-up
        rows.append(Ob("T1", "depth", ISSUE - timedelta(minutes=3), 1.0))
        obs_repo.add_observations(s, "astlingen", rows, "test", ISSUE)
        _rain_forecast(s, ISSUE - timedelta(hours=1), 5.0, 12, "older")  # observations win
    with sessions() as s:
        init, meta = initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {})
    assert init.label == "warm-up from observed rain 24 h" and init.warmup is not None
    assert init.warmup.shape == (288, 2)
    assert init.warmup[-2:, 0].tolist() == [3.0, 8.0] and init.warmup[:-2].sum() == 0
    assert init.warmup[:, 1].sum() == 0
    assert meta["warmup"]["coverage"] == {"RG1": 2 / 288, "RG2": 0.0}


def test_without_observations_earlier_forecasts_fill_the_warm_up(
    sessions: sessionmaker[Session],
) -> None:
    with sessions.begin() as s:
        _rain_forecast(s, ISSUE - timedelta(hours=3), 2.0, 36, "a")  # 3 h, to the issue time
        _rain_forecast(s, ISSUE - timedelta(hours=1), 4.0, 24, "b")  # newer: its first hour
        _rain_forecast(s, ISSUE, 50.0, 12, "this one")  # the forecast itself: not warm-up
    with sessions() as s:
        init, meta = initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {"warmup_s": 6 * 3600})
    assert init.label == "warm-up from earlier rain forecasts 6 h" and init.warmup is not None
    assert init.warmup[:36].sum() == 0
    assert (init.warmup[36:60] == 2.0).all() and (init.warmup[60:] == 4.0).all()
    assert meta["warmup"]["depth_mm"] == {"RG1": 8.0, "RG2": 8.0}  # 2 h x 2 + 1 h x 4


def test_empty_or_hot_start(sessions: sessionmaker[Session], tmp_path: Path) -> None:
    with sessions() as s:
        init, meta = initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {})
        assert init.label == "empty" and "no rain observed or forecast" in meta["warmup"]
        assert (
            initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {"warmup_s": 0})[0].label == "empty"
        )
        hot = tmp_path / "state.hsf"
        with pytest.raises(ValueError, match="hot start file state.hsf does not exist"):
            initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {"hotstart": str(hot)})
        hot.write_bytes(b"x")
        init, _ = initial_state(s, "astlingen", GAUGES, ISSUE, 300.0, {"hotstart": str(hot)})
        assert init.label == "hotstart state.hsf" and init.hotstart == hot
