"""Every revision of an observation is kept, and every stored control step records the rows it
planned from: replayed from the database, each step gives the settings it stored."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select

from backend.operations.replay import NotReplayable, replay
from solver.network import Network
from storage.models import Observation, ObservationRevision, OperationStep
from tests.backend.ops_helpers import T0, V1, OpsApi, fills, ops_app, step


@pytest.fixture(params=["sqlite", "postgresql"])
def ops(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[OpsApi]:
    """The loop on SQLite and on PostgreSQL, with a short observation age (T3 goes silent)."""
    database = None
    if request.param == "postgresql":
        database = request.getfixturevalue("pg_server").migrated()
    with ops_app(tmp_path, database=database, observation_max_age_s=200.0) as api:
        yield api


def _steps(api: OpsApi) -> list[OperationStep]:
    with api.app.state.sessions() as s:
        return list(s.scalars(select(OperationStep).order_by(OperationStep.time)))


def test_every_stored_step_replays_to_its_settings_from_the_rows_it_recorded(
    ops: OpsApi, network: Network
) -> None:
    ops.forecast(T0 - timedelta(minutes=30), level=0.6, seed=1)
    # step 0: T1 sent three times (1.85, 1.84, 1.83 in its storage curve's volumes); the last
    # is in force and planned from, the two before it are kept
    t1 = network.tank("T1")
    for value in (0.72, 0.71, 0.70):
        ops.observe(step(0), {"T1": value * t1.max_volume})
    ops.observe(step(0), {k: v for k, v in fills(0.6, network).items() if k != "T1"})
    ops.at(step(0) + timedelta(seconds=1))
    assert ops.loop.tick() is not None
    # step 1: depths for two tanks, volumes for the rest; an operator's override on V3
    ops.observe(step(1), {"T2": 2.5, "T4": 1.5}, quantity="depth")
    ops.observe(step(1), {k: v for k, v in fills(0.65, network).items() if k not in ("T2", "T4")})
    r = ops.post(
        f"{V1}/operations/overrides",
        json={"outlet": "V3", "setting": 0.3, "duration_s": 400, "reason": "works at V3"},
        headers=ops.operate,
    )
    assert r.status_code == 201, r.text
    ops.at(step(1) + timedelta(seconds=1))
    assert ops.loop.tick() is not None
    # step 2: T3 silent past the observation age: its state is the loop's estimate
    ops.observe(step(2), {k: v for k, v in fills(0.7, network).items() if k != "T3"})
    ops.at(step(2) + timedelta(seconds=31))
    second = ops.loop.tick()
    assert second is not None and second.estimated == ["T3"]
    # step 3 (it follows a restart: a fresh controller, no chain), then a late revision of a
    # value it planned from
    ops.observe(step(3), fills(0.75, network))
    ops.at(step(3) + timedelta(seconds=1))
    ops.loop._chain, ops.loop._ctrl_time = None, None
    assert ops.loop.tick() is not None
    ops.observe(step(3), {"T2": 0.1 * network.tank("T2").max_volume})  # after the step
    steps = _steps(ops)
    assert [s.source for s in steps] == ["plan", "override", "plan", "plan"]
    assert len({tuple(sorted(s.settings.items())) for s in steps}) > 1  # not all the same
    with ops.app.state.sessions() as s:
        for row in steps:
            got = replay(s, network, row)
            assert got.settings.keys() == row.settings.keys()
            for outlet, setting in row.settings.items():
                assert got.settings[outlet] == pytest.approx(setting, abs=1e-6), (row.id, outlet)
            assert got.volumes == pytest.approx(
                {k: v["volume"] for k, v in row.state.items()}, abs=1e-9
            )
        # what step 0 recorded: T1's third revision (the one in force then), the forecast rows
        pf = steps[0].planned_from
        assert pf is not None and pf["forecast_id"] == steps[0].forecast_id
        # issued 30 min before, horizon 6: the rows from the step, the horizon's first; 42 of
        # its 48 rows from the step, short of the coarse tail's 78 (planned without it)
        assert pf["forecast_rows"][:6] == [6, 7, 8, 9, 10, 11]
        assert pf["forecast_covered"] == 42
        assert steps[0].inputs["planned_with"]["tail"] is False
        [ref] = [o for o in pf["observations"] if o["sensor"] == "T1"]
        revs = list(
            s.scalars(
                select(ObservationRevision)
                .where(ObservationRevision.observation_id == ref["observation_id"])
                .order_by(ObservationRevision.revision)
            )
        )
        assert [r.revision for r in revs] == [0, 1, 2]
        assert [r.value for r in revs] == pytest.approx(
            [v * t1.max_volume for v in (0.72, 0.71, 0.7)]
        )
        assert ref["revision_id"] == revs[-1].id
        assert steps[1].planned_from["fixed"] == {"V3": 0.3}
        assert steps[2].planned_from["estimates"] is not None
        # step 3 planned from T2's value before the late revision; the revision is in force now
        [t2] = [
            o
            for o in steps[3].planned_from["observations"]
            if (o["sensor"], o["quantity"]) == ("T2", "volume")
        ]
        obs = s.get(Observation, t2["observation_id"])
        assert (
            obs is not None
            and obs.revised == 1
            and obs.value == pytest.approx(0.1 * network.tank("T2").max_volume)
        )
        assert t2["revision_id"] != max(
            r.id
            for r in s.scalars(
                select(ObservationRevision).where(ObservationRevision.observation_id == obs.id)
            )
        )
    # the history shows what each step planned from (the carried state stays in the database)
    hist = ops.get(f"{V1}/operations/history").json()["steps"]["items"]
    assert hist[-1]["planned_from"]["observations"] == steps[0].planned_from["observations"]
    assert "carried" not in hist[-1]["planned_from"]["controller"]
    assert ops.current()["planned_from"]["forecast_rows"] == steps[3].planned_from["forecast_rows"]
    # every revision over REST, the first first, with arrival time and sender
    got = ops.get(f"{V1}/observations/{ref['observation_id']}/revisions").json()
    assert [r["revision"] for r in got["revisions"]] == [0, 1, 2]
    assert got["observation"]["revised"] == 2
    assert got["observation"]["value"] == pytest.approx(got["revisions"][-1]["value"])
    assert all(r["source"] == "test" and r["arrived_at"] for r in got["revisions"])
    assert ops.get(f"{V1}/observations/999999/revisions").status_code == 404


def test_a_step_without_a_record_is_not_replayed(ops: OpsApi, network: Network) -> None:
    ops.forecast(T0)
    ops.observe(step(0), fills(0.3, network))
    ops.at(step(0))
    assert ops.loop.tick() is not None
    with ops.app.state.sessions.begin() as s:
        row = s.scalars(select(OperationStep)).one()
        row.planned_from = None  # as a step stored before revision 0007
    with ops.app.state.sessions() as s, pytest.raises(NotReplayable, match="revision 0007"):
        replay(s, network, s.scalars(select(OperationStep)).one())
