"""Sweeps: a paper family (or all four) or a grid, one queued run per distinct member; their
status, cancellation and paper-style tables."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.services.errors import Invalid, NotFound
from backend.services.runs import scenario
from solver.evaluation import Report, build_report
from solver.network import Network
from solver.plant import RunParams
from solver.studies import describe, distinct, families, grid_family
from storage import repository as repo
from storage.models import JobKind, Run, RunStatus, Sweep


@dataclass(frozen=True)
class SweepStatus:
    sweep: Sweep
    members: list[Run]  # oldest first
    counts: dict[str, int]  # status -> members
    state: RunStatus  # running while any member runs (or some have run), then the worst
    progress: float  # mean of the members' percent


def _key(params: dict[str, Any]) -> str:
    return repr(sorted(RunParams.from_dict(params).to_dict().items()))


def sweep_families(
    network: Network, family: str, base: RunParams, axes: dict[str, list[Any]], name: str
) -> list[dict[str, Any]]:
    """The families of a request, every member validated, as stored in the sweep's params."""
    if family == "grid":
        if not axes:
            raise Invalid("axes", "a grid sweep needs at least one axis")
        try:
            fams = [grid_family(base, name or "grid", **axes)]
        except (ValueError, TypeError) as exc:
            raise Invalid("axes", str(exc)) from exc
    else:
        if axes:
            raise Invalid("axes", "axes are only for family 'grid'")
        fams = families(family, base)
    out = []
    for fam in fams:
        for m in fam.members:
            try:
                m.params.validate(network)
            except ValueError as exc:
                raise Invalid(f"axes ({m.label})", str(exc)) from exc
        out.append(
            {
                "name": fam.name,
                "title": fam.title,
                "members": [{"label": m.label, "params": m.params.to_dict()} for m in fam.members],
            }
        )
    return out


def create_sweep(
    session: Session,
    network: Network,
    *,
    family: str,
    event: str,
    base: RunParams,
    axes: dict[str, list[Any]],
    name: str = "",
) -> Sweep:
    """Store the sweep and queue one run per distinct member (the caller commits)."""
    if event not in network.events:
        raise Invalid("event", f"unknown event {event!r}; known: {sorted(network.events)}")
    fams = sweep_families(network, family, base, axes, name)
    sweep = repo.add_sweep(
        session,
        name=name or f"{family} on {event}",
        family=family,
        title=fams[0]["title"] if len(fams) == 1 else "The paper's four experiment families",
        params={"event": event, "families": fams},
        network=network.name,
    )
    all_params = [RunParams.from_dict(m["params"]) for f in fams for m in f["members"]]
    labels: dict[str, str] = {}
    for f in fams:
        for m in f["members"]:
            labels.setdefault(_key(m["params"]), m["label"])
    for p in distinct(all_params):
        repo.create_run(
            session,
            kind=JobKind.RUN,
            controller=p.controller,
            params=p.to_dict(),
            event=p.event,
            sweep_id=sweep.id,
            network=network.name,
        ).label = labels.get(_key(p.to_dict()), describe(p))
    return sweep


def get_sweep(session: Session, sweep_id: int) -> Sweep:
    sweep = repo.get_sweep(session, sweep_id)
    if sweep is None:
        raise NotFound(f"sweep {sweep_id} does not exist")
    return sweep


def sweep_status(session: Session, sweep: Sweep) -> SweepStatus:
    members = repo.sweep_members(session, sweep.id)
    counts = {s.value: 0 for s in RunStatus}
    for r in members:
        counts[r.status] += 1
    if counts[RunStatus.RUNNING] or (
        counts[RunStatus.QUEUED] and counts[RunStatus.QUEUED] < len(members)
    ):
        state = RunStatus.RUNNING
    elif counts[RunStatus.QUEUED]:
        state = RunStatus.QUEUED
    elif counts[RunStatus.FAILED]:
        state = RunStatus.FAILED
    elif counts[RunStatus.CANCELLED]:
        state = RunStatus.CANCELLED
    else:
        state = RunStatus.DONE
    progress = float(np.mean([r.progress for r in members])) if members else 0.0
    return SweepStatus(sweep, members, counts, state, progress)


def cancel_sweep(session: Session, sweep: Sweep) -> None:
    """Cancel every member not finished yet (the caller commits and wakes the runner)."""
    for r in repo.sweep_members(session, sweep.id):
        repo.request_cancel(session, r)


def sweep_tables(
    session: Session, sweep: Sweep
) -> tuple[list[tuple[str, Report]], dict[str, dict[str, int | None]]]:
    """One report per family (members not done yet are empty columns), and the run behind
    each column: family -> column label -> run id."""
    runs = {_key(r.params): r for r in repo.sweep_members(session, sweep.id)}
    reports = []
    run_ids: dict[str, dict[str, int | None]] = {}
    for fam in sweep.params.get("families", []):
        cols = [scenario(runs.get(_key(m["params"])), m["label"]) for m in fam["members"]]
        reports.append((fam["name"], build_report(cols, title=fam["title"])))
        run_ids[fam["name"]] = {
            m["label"]: (r.id if (r := runs.get(_key(m["params"]))) is not None else None)
            for m in fam["members"]
        }
    return reports, run_ids
