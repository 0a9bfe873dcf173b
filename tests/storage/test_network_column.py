"""Revision 0003: forecasts, runs and sweeps carry their network; older rows are Astlingen's."""

from __future__ import annotations

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import text

from storage import repository as repo
from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.models import Base, Forecast, Run, Sweep


def test_database_at_0002_migrates_and_its_rows_read_as_astlingen(tmp_path) -> None:
    old = make_engine(sqlite_url(tmp_path / "old.db"))
    upgrade(old, "0002")
    with old.begin() as c:
        c.execute(
            text(
                "INSERT INTO forecasts (created_at, source, kind, name, content_hash, media_type, "
                "dt, steps, inflows, mean, std, meta) VALUES ('2026-01-01', 'upload', 'inflow', "
                "'a.csv', 'abc', 'text/csv', 300, 1, '[]', x'00', x'00', '{}')"
            )
        )
        c.execute(
            text(
                "INSERT INTO sweeps (created_at, name, family, title, params) "
                "VALUES ('2026-01-01', 's', 'gamma', '', '{}')"
            )
        )
        c.execute(
            text(
                "INSERT INTO runs (kind, status, params, controller, progress, sim_time, "
                "created_at, attempts, cancel_requested, forecast_id, sweep_id) VALUES "
                "('plan', 'done', '{}', 'ccmpc', 100, 0, '2026-01-01', 0, 0, 1, 1)"
            )
        )
    upgrade(old)
    with old.connect() as c:
        assert compare_metadata(MigrationContext.configure(c), Base.metadata) == []
        assert c.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0010"
    sessions = session_factory(old)
    with sessions() as s:
        assert s.get(Forecast, 1).network == "astlingen"
        assert s.get(Run, 1).network == "astlingen"
        assert s.get(Sweep, 1).network == "astlingen"
        assert repo.newest_plan(s, "astlingen").id == 1
        assert repo.newest_plan(s, "theta") is None
    old.dispose()


def _add(s, raw: bytes, network: str) -> Forecast:
    fc, _ = repo.add_forecast(
        s,
        raw=raw,
        source="upload",
        kind="inflow",
        inflows=["w1"],
        mean=np.ones((2, 1)),
        std=np.zeros((2, 1)),
        dt=60.0,
        network=network,
    )
    return fc


def test_filters_by_network_and_a_file_belongs_to_one_network(tmp_path) -> None:
    engine = make_engine(sqlite_url(tmp_path / "n.db"))
    upgrade(engine)
    sessions = session_factory(engine)
    with sessions.begin() as s:
        a = _add(s, b"a", "astlingen")
        t = _add(s, b"t", "theta")
        repo.create_run(s, kind="run", controller="mpc", params={}, network="theta")
    with sessions() as s:
        assert repo.newest_forecast(s, network="astlingen").id == a.id
        assert repo.newest_forecast(s, network="theta").id == t.id
        assert repo.newest_forecast(s).id == t.id
        ids = [f.id for f in s.scalars(repo.forecasts_query(network="astlingen"))]
        assert ids == [a.id]
        assert [r.network for r in s.scalars(repo.runs_query(network="theta"))] == ["theta"]
        assert list(s.scalars(repo.runs_query(network="astlingen"))) == []
    with pytest.raises(ValueError, match="network 'astlingen', not 'theta'"), sessions.begin() as s:
        _add(s, b"a", "theta")
    engine.dispose()
