"""The newest observation per sensor and quantity, as the operations loop reads the state."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import select, text

from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.models import Observation
from storage.repository.observations import newest_per_sensor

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
