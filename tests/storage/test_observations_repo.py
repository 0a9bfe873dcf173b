"""The newest observation per sensor and quantity, as the operations loop reads the state."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import select, text

from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.models import Observation, ObservationRevision
from storage.repository.observations import add_observations, in_force, newest_per_sensor

T0 = datetime(2026, 1, 1, tzinfo=UTC)


def test_newest_per_sensor_respects_until_since_network_and_quantity(tmp_path) -> None:
    engine = make_engine(sqlite_url(tmp_path / "o.db"))
    upgrade(engine)
    with session_factory(engine)() as s:
        for k in range(4):
            s.add(
                Observation(
                    network="n",
                    sensor="T1",
                    quantity="depth",
                    time=T0 + timedelta(minutes=5 * k),
                    value=float(k),
                    unit="m",
                )
            )
        s.add(Observation(network="n", sensor="T1", quantity="volume", time=T0, value=9.0))
        s.add(
            Observation(
                network="other",
                sensor="T1",
                quantity="depth",
                time=T0 + timedelta(hours=1),
                value=99.0,
            )
        )
        s.commit()
        got = newest_per_sensor(s, "n", ["depth"], until=T0 + timedelta(minutes=12))
        assert list(got) == [("T1", "depth")]
        assert got["T1", "depth"].value == 2.0
        assert got["T1", "depth"].time == T0 + timedelta(minutes=10)
        both = newest_per_sensor(s, "n", ["depth", "volume"], until=T0 + timedelta(hours=2))
        assert {k: o.value for k, o in both.items()} == {
            ("T1", "depth"): 3.0,
            ("T1", "volume"): 9.0,
        }
        assert newest_per_sensor(s, "n", ["depth"], until=T0 - timedelta(seconds=1)) == {}
        late = newest_per_sensor(
            s,
            "n",
            ["depth", "volume"],
            until=T0 + timedelta(hours=2),
            since=T0 + timedelta(minutes=1),
        )
        assert {k: o.value for k, o in late.items()} == {("T1", "depth"): 3.0}


def test_rows_stored_before_0007_read_back_in_si_with_the_value_and_unit_sent(db_url) -> None:
    """Before revision 0007 ``unit`` was the unit sent beside the SI value (0.55 "cm"): the
    migration makes it the SI unit and keeps the unit sent and the value as sent."""
    engine = make_engine(db_url)
    upgrade(engine, "0006")
    old = [
        ("T1", "depth", 0.55, "cm"),
        ("T2", "volume", 350.0, "l"),
        ("V2", "flow", 0.035, "l/s"),
        ("RG1", "rain", 4.5, "mm/h"),
        ("T3", "depth", 1.5, ""),  # stored without a unit
    ]
    with engine.begin() as c:
        for sensor, quantity, value, unit in old:
            c.execute(
                text(
                    "INSERT INTO observations (network, sensor, quantity, time, value, unit, "
                    "arrived_at, source, revised) VALUES ('n', :s, :q, :t, :v, :u, :t, 'x', 0)"
                ),
                {"s": sensor, "q": quantity, "t": T0.replace(tzinfo=None), "v": value, "u": unit},
            )
    upgrade(engine)
    with session_factory(engine)() as s:
        got = {
            o.sensor: (o.value, o.unit, o.sent_value, o.sent_unit)
            for o in s.scalars(select(Observation))
        }
    engine.dispose()
    assert got == {
        "T1": (0.55, "m", pytest.approx(55.0), "cm"),
        "T2": (350.0, "m3", pytest.approx(350_000.0), "l"),
        "V2": (0.035, "m3/s", pytest.approx(35.0), "l/s"),
        "RG1": (4.5, "mm/h", 4.5, "mm/h"),
        "T3": (1.5, "m", None, ""),
    }


def test_0008_keeps_every_revision_and_gives_old_rows_the_one_in_force(db_url) -> None:
    """An observation stored before 0008 gets one revision (its value in force, numbered by
    its ``revised`` count); from then on every value sent is a revision of its own."""
    engine = make_engine(db_url)
    upgrade(engine, "0007")
    with engine.begin() as c:
        c.execute(
            text(
                "INSERT INTO observations (network, sensor, quantity, time, value, unit, "
                "sent_value, sent_unit, arrived_at, source, sent_by, revised) "
                "VALUES ('n', 'P1', 'depth', :t, 1.84, 'm', 1.84, 'm', :t, 'scada', 'gw', 1)"
            ),
            {"t": "2026-01-01 00:00:00.000000"},  # T0, as SQLAlchemy writes it on SQLite
        )
    upgrade(engine)
    sessions = session_factory(engine)
    with sessions() as s:
        [rev] = s.scalars(select(ObservationRevision)).all()
        assert (rev.observation_id, rev.revision, rev.value, rev.source, rev.sent_by) == (
            1,
            1,
            1.84,
            "scada",
            "gw",
        )

    @dataclass(frozen=True)
    class New:
        sensor: str
        quantity: str
        time: datetime
        value: float
        sent_value: float
        sent_unit: str
        unit: str = "m"

    later = T0 + timedelta(minutes=3)
    with sessions.begin() as s:
        got = add_observations(s, "n", [New("P1", "depth", T0, 1.83, 183, "cm")], "gw-2", later)
        assert got.revised == 1
    with sessions() as s:
        revs = s.scalars(select(ObservationRevision).order_by(ObservationRevision.revision)).all()
        assert [(r.revision, r.value, r.source) for r in revs] == [
            (1, 1.84, "scada"),
            (2, 1.83, "gw-2"),
        ]
        assert (revs[-1].sent_value, revs[-1].sent_unit, revs[-1].arrived_at) == (183, "cm", later)
        obs = s.get(Observation, 1)
        assert (obs.value, obs.revised) == (1.83, 2)
        assert in_force(s, [obs])[1].id == revs[-1].id
    engine.dispose()
