"""The observation service on a real SQLite file: the parser's checks, idempotent storage, and
the tank volumes the operations loop plans from (depth through the storage curve, max age,
depth against volume)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy.orm import Session, sessionmaker

from backend.services import observations as service
from backend.services.errors import Invalid
from solver.formats import TOLERANCE
from solver.network import Network, load_network, tabular
from storage.db import make_engine, session_factory, upgrade

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    engine = make_engine(f"sqlite:///{tmp_path / 'obs.db'}")
    upgrade(engine)
    yield session_factory(engine)
    engine.dispose()


@pytest.fixture(scope="module")
def net() -> Network:
    return load_network("astlingen")


def _curved(net: Network) -> Network:
    """astlingen with T3 on a tabular storage curve (the area grows with depth)."""
    tanks = tuple(
        dataclasses.replace(t, curve=tabular([(0.0, 200.0), (2.0, 400.0), (5.0, 800.0)]))
        if t.name == "T3"
        else t
        for t in net.tanks
    )
    return dataclasses.replace(net, tanks=tanks)


def _batch(*obs: tuple[float, str, str, float, str]) -> bytes:
    rows = [
        {
            "time": (T0 + timedelta(minutes=m)).isoformat(),
            "sensor": s,
            "quantity": q,
            "value": v,
            "unit": u,
        }
        for m, s, q, v, u in obs
    ]
    return json.dumps({"observations": rows}).encode()


def _store(sessions: sessionmaker[Session], net: Network, data: bytes, **kw: Any) -> Any:
    with sessions() as s:
        return service.store_batch(
            s, net, data=data, media_type="application/json", source="test", **kw
        )


def test_depth_is_converted_with_the_tank_storage_curve(
    sessions: sessionmaker[Session], net: Network
) -> None:
    curved = _curved(net)
    t3 = curved.tank("T3")
    assert t3.volume(3.0) != pytest.approx(t3.area * 3.0)  # the curve matters here
    _store(sessions, curved, _batch((0, "T3", "depth", 300, "cm"), (0, "T2", "depth", 2.0, "m")))
    with sessions() as s:
        got = service.tank_volumes(s, curved, T0 + timedelta(minutes=2), max_age_s=600)
    assert set(got) == {"T2", "T3"}  # tanks without an observation are absent
    # 0-2 m: mean area 300 m2 -> 600 m3; 2-3 m: area 400..533.3 -> 466.7 m3
    assert got["T3"].volume == pytest.approx(600.0 + 0.5 * (400.0 + 400.0 + 400.0 / 3) * 1.0)
    assert got["T3"].volume == pytest.approx(t3.volume(3.0))
    assert got["T3"].quantity == "depth" and got["T3"].value == pytest.approx(3.0)
    assert got["T3"].age_s == 120 and got["T3"].time == T0
    assert got["T2"].volume == pytest.approx(net.tank("T2").area * 2.0)


def test_max_age_and_the_time_asked_for(sessions: sessionmaker[Session], net: Network) -> None:
    _store(
        sessions,
        net,
        _batch(
            (0, "T1", "depth", 1.0, "m"),
            (30, "T1", "depth", 2.0, "m"),
            (0, "T4", "volume", 100.0, "m3"),
        ),
    )
    with sessions() as s:
        at = T0 + timedelta(minutes=20)
        got = service.tank_volumes(s, net, at, max_age_s=600)
        assert got == {}  # the 06:00 values are 20 min old; the 06:30 one is in the future
        got = service.tank_volumes(s, net, at, max_age_s=1200)
        assert set(got) == {"T1", "T4"} and got["T1"].value == 1.0
        later = service.tank_volumes(s, net, T0 + timedelta(minutes=31), max_age_s=600)
        assert set(later) == {"T1"} and later["T1"].value == 2.0 and later["T1"].age_s == 60


def test_the_newer_of_depth_and_volume_wins(sessions: sessionmaker[Session], net: Network) -> None:
    t2 = net.tank("T2")
    _store(
        sessions,
        net,
        _batch(
            (0, "T2", "volume", 100.0, "m3"),
            (5, "T2", "depth", 3.0, "m"),
            (5, "T6", "depth", 1.0, "m"),
            (5, "T6", "volume", 50.0, "m3"),
        ),
    )
    with sessions() as s:
        got = service.tank_volumes(s, net, T0 + timedelta(minutes=5), max_age_s=900)
        assert got["T2"].quantity == "depth" and got["T2"].volume == pytest.approx(t2.volume(3))
        assert got["T6"].quantity == "volume" and got["T6"].volume == 50.0  # a tie: the volume
        early = service.tank_volumes(s, net, T0 + timedelta(minutes=4), max_age_s=900)
        assert early["T2"].quantity == "volume" and early["T2"].volume == 100.0


def test_a_reading_within_the_tolerance_above_full_is_a_full_tank(
    sessions: sessionmaker[Session], net: Network
) -> None:
    t4 = net.tank("T4")
    above = t4.max_depth * (1 + TOLERANCE / 2)
    _store(sessions, net, _batch((0, "T4", "depth", above, "m")))
    with sessions() as s:
        got = service.tank_volumes(s, net, T0, max_age_s=60)
    assert got["T4"].volume == pytest.approx(t4.max_volume) and got["T4"].value == above


def test_a_rejected_batch_names_every_problem_and_stores_nothing(
    sessions: sessionmaker[Session], net: Network
) -> None:
    data = _batch(
        (0, "T1", "depth", 1.0, "m"),
        (0, "RG9", "rain", 1.0, "mm/h"),
        (0, "V9", "flow", 1.0, "m3/s"),
        (0, "T1", "volume", 1.0, "gallon"),
    )
    with pytest.raises(Invalid) as err:
        _store(sessions, net, data)
    assert [(p["row"], p["field"]) for p in err.value.problems] == [
        (2, "sensor"),
        (3, "sensor"),
        (4, "unit"),
    ]
    with sessions() as s:
        assert service.latest(s, net, T0) == []


def test_arrival_time_counts_and_source(sessions: sessionmaker[Session], net: Network) -> None:
    arrived = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    data = _batch((0, "T1", "depth", 1.0, "m"), (0, "V1", "flow", 0.1, "m3/s"))
    first = _store(sessions, net, data, arrived_at=arrived)
    assert first.as_dict() == {"stored": 2, "unchanged": 0, "revised": 0}
    assert first.source == "test" and first.layout == "json"
    again = _store(sessions, net, data, arrived_at=arrived + timedelta(hours=1))
    assert again.as_dict() == {"stored": 0, "unchanged": 2, "revised": 0}
    with sessions() as s:
        rows = service.latest(s, net, T0 + timedelta(minutes=1))
    assert [(x.row.sensor, x.row.arrived_at, x.age_s) for x in rows] == [
        ("T1", arrived, 60.0),
        ("V1", arrived, 60.0),
    ]
