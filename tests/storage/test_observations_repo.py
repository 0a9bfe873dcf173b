"""The newest observation per sensor and quantity, as the operations loop reads the state."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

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
