"""Storage: migrations create the schema, SQLite runs in WAL with foreign keys, forecasts are
deduplicated by content, results are written whole or not at all, traces round-trip."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import inspect, text

from storage import repository as repo
from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.models import Forecast, Run, Trace


@pytest.fixture
def engine(db_url: str):
    """SQLite and PostgreSQL (tests/conftest.py ``db_url``)."""
    eng = make_engine(db_url)
    upgrade(eng)
    yield eng
    eng.dispose()


@pytest.fixture
def sessions(engine):
    return session_factory(engine)


def _forecast(sessions, raw: bytes = b"t,w1\n0,0.1\n"):
    mean = np.array([[0.1, 0.2], [0.3, 0.4]])
    with sessions.begin() as s:
        fc, created = repo.add_forecast(
            s,
            raw=raw,
            source="upload",
            kind="inflow",
            inflows=["w1", "w2"],
            mean=mean,
            std=mean / 6,
            dt=300.0,
            name="test.csv",
            media_type="text/csv",
        )
        return fc.id, created


def test_migration_creates_every_table_and_is_idempotent(engine) -> None:
    names = set(inspect(engine).get_table_names())
    assert {
        "forecasts",
        "runs",
        "traces",
        "sweeps",
        "tokens",
        "ingestions",
        "alembic_version",
        "observations",
        "operation_steps",
        "applied_settings",
        "overrides",
        "alarms",
        "deliveries",
    } <= names
    upgrade(engine)  # a second start on the same file changes nothing
    with engine.connect() as c:
        assert c.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0010"


def test_schema_matches_models_and_old_database_migrates(tmp_path) -> None:
    """A database made by revision 0001, with a run in it, opens under the newest code."""
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from storage.models import Base

    old = make_engine(sqlite_url(tmp_path / "old.db"))
    upgrade(old, "0001")
    with old.begin() as c:
        c.execute(
            text(
                "INSERT INTO runs (kind, status, params, controller, progress, sim_time, "
                "created_at) VALUES ('run', 'done', '{}', 'mpc', 100, 0, '2026-01-01')"
            )
        )
    upgrade(old)
    with old.connect() as c:
        assert compare_metadata(MigrationContext.configure(c), Base.metadata) == []
        row = c.execute(text("SELECT attempts, cancel_requested, status FROM runs")).one()
    assert tuple(row) == (0, 0, "done")


def test_sqlite_pragmas(engine) -> None:
    if engine.dialect.name != "sqlite":
        assert engine.pool.size() > 1  # a database server: a pool of connections
        return
    with engine.connect() as c:
        assert c.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert c.execute(text("PRAGMA foreign_keys")).scalar() == 1


def test_identical_forecast_is_stored_once(sessions) -> None:
    first, created = _forecast(sessions)
    again, created_again = _forecast(sessions)
    other, created_other = _forecast(sessions, raw=b"t,w1\n0,0.2\n")
    assert created and not created_again and created_other
    assert again == first and other != first
    with sessions() as s:
        fc = s.get(Forecast, first)
        mean, std = repo.forecast_arrays(fc)
        np.testing.assert_array_equal(mean, [[0.1, 0.2], [0.3, 0.4]])
        assert fc.raw == b"t,w1\n0,0.1\n" and fc.steps == 2
        assert repo.newest_forecast(s).id == other


def test_bad_forecast_shape_is_rejected_and_nothing_stored(sessions) -> None:
    with pytest.raises(ValueError, match="steps"), sessions.begin() as s:
        repo.add_forecast(
            s,
            raw=b"x",
            source="upload",
            kind="inflow",
            inflows=["w1"],
            mean=np.zeros((3, 2)),
            std=np.zeros((3, 2)),
            dt=300.0,
        )
    with sessions() as s:
        assert repo.newest_forecast(s) is None


def test_run_lifecycle_and_traces_round_trip(sessions) -> None:
    traces = {"time": np.arange(5) * 300.0, "V_T1": np.linspace(0, 700, 5)}
    with sessions.begin() as s:
        run = repo.create_run(
            s, kind="run", controller="mpc", params={"gamma": 0.9}, event="oct2005"
        )
        repo.set_status(s, run, "running")
        repo.set_progress(s, run, 50.0, 1500.0)
        run_id = run.id
    with sessions.begin() as s:
        run = s.get(Run, run_id)
        assert run.status == "running" and run.progress == 50.0 and run.started_at is not None
        repo.save_result(s, run, kpis={"total": 1.0}, timings={"wall_s": 2.0}, traces=traces)
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "done" and run.kpis == {"total": 1.0} and run.finished_at
        got = repo.load_traces(s, run_id)
        assert set(got) == set(traces)
        for k, v in traces.items():
            np.testing.assert_array_equal(got[k], v)
        assert set(repo.load_traces(s, run_id, ["V_T1"])) == {"V_T1"}
        assert [r.id for r in repo.list_runs(s, status="done", controller="mpc")] == [run_id]
        assert repo.list_runs(s, controller="static") == []


def test_a_failing_result_write_keeps_nothing(sessions) -> None:
    with sessions.begin() as s:
        run_id = repo.create_run(s, kind="run", controller="mpc", params={}).id
    bad = {"time": np.arange(3.0), "broken": np.zeros((2, 2))}  # second trace is not 1-D
    with pytest.raises(ValueError, match="one-dimensional"), sessions.begin() as s:
        repo.save_result(s, s.get(Run, run_id), kpis={}, timings={}, traces=bad)
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "queued" and run.kpis is None
        assert s.query(Trace).count() == 0


def test_unknown_status_is_rejected(sessions) -> None:
    with sessions.begin() as s:
        run = repo.create_run(s, kind="run", controller="bc", params={})
        with pytest.raises(ValueError, match="status"):
            repo.set_status(s, run, "exploded")


def test_traces_are_deleted_with_their_run(sessions) -> None:
    with sessions.begin() as s:
        run = repo.create_run(s, kind="run", controller="bc", params={})
        repo.save_result(s, run, kpis={}, timings={}, traces={"t": np.arange(2.0)})
        run_id = run.id
    with sessions.begin() as s:
        s.delete(s.get(Run, run_id))
    with sessions() as s:
        assert s.query(Trace).count() == 0
