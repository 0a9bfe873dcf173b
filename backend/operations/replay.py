"""Plan a stored control step again from exactly what it planned from.

Every step the operations loop stores records in ``planned_from`` the observation revisions it
read (by id: a value revised later does not change them), the forecast and its rows, the
overrides and the settings they held, the estimates of silent tanks, and the controller with
the state it carried from the step before (delay cells, the flows applied last). :func:`replay`
reads those rows back and runs the same planning: the same state, the same forecast window, a
controller resumed from the same carried state, the same safe rule when the step could not
plan. A step made before ``planned_from`` existed (storage revision 0007) cannot be replayed.

One difference is not in the data: the loop's LP solver starts warm from its previous solve, a
replay cold; both reach the optimum, which is what the settings are taken from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from backend.operations.rules import safe_settings
from backend.operations.state import Reading, planning_state
from solver.controllers import PlanControllers, plan_of, state_vector
from solver.forecast import ForecastWindow
from solver.network import Network
from storage import repository as repo
from storage.models import OperationStep
from storage.repository import observations as obs_repo


class NotReplayable(ValueError):
    """The step does not record what it planned from, or a row it names is gone."""


@dataclass(frozen=True)
class Replayed:
    """The settings the replay planned, and how: the solver's status, or why the safe rule."""

    settings: dict[str, float]
    status: str
    volumes: dict[str, float]  # the state it planned from, m3


def replay(session: Session, network: Network, step: OperationStep) -> Replayed:
    """Plan ``step`` again from the rows it recorded (see the module's docstring)."""
    pf = step.planned_from
    if not pf:
        raise NotReplayable(
            f"step {step.id} at {step.time.isoformat()} does not record what it planned from "
            "(made before storage revision 0007)"
        )
    readings = _readings(session, pf["observations"])
    predicted = pf.get("estimates")
    state = planning_state(
        network,
        step.time,
        readings,
        max_age_s=float(pf["max_age_s"]),
        predicted={k: float(v) for k, v in predicted.items()} if predicted else None,
    )
    fixed = {k: float(v) for k, v in (pf.get("fixed") or {}).items()}
    safe = safe_settings(network) | fixed
    if state.unknown:
        return Replayed(safe, f"safe rule: the state of {', '.join(state.unknown)} is unknown", {})
    ctrl_rec: dict[str, Any] = pf["controller"]
    rows = pf.get("forecast_rows")
    if pf.get("forecast_id") is None or rows is None or ctrl_rec.get("carried") is None:
        return Replayed(safe, "safe rule: no forecast covered the step", state.volumes)
    fc = repo.get_forecast(session, int(pf["forecast_id"]))
    if fc is None:
        raise NotReplayable(f"step {step.id}: forecast {pf['forecast_id']} is gone")
    mean, std = repo.forecast_arrays(fc)
    window = ForecastWindow(mean[rows], std[rows])
    ctrl = PlanControllers(
        network, str(ctrl_rec["name"]), float(ctrl_rec["gamma"]), int(ctrl_rec["horizon"])
    )
    ctrl.resume(ctrl_rec["carried"])
    x = state_vector(network, state.volumes)
    covered = pf.get("forecast_covered")  # None: recorded before the coarse tail was used live
    used, action, choice = ctrl.act(
        x, window, covered=None if covered is None else int(covered), fixed=fixed or None
    )
    plan = plan_of(used, x, action, choice)
    return Replayed(dict(plan.settings), action.status, state.volumes)


def _readings(session: Session, refs: list[dict[str, Any]]) -> dict[tuple[str, str], Reading]:
    """The recorded revisions by (sensor, quantity); a reference without a revision (a row
    stored around the repository) reads its observation."""
    ids = [int(r["revision_id"]) for r in refs if r.get("revision_id") is not None]
    found = obs_repo.revisions_by_id(session, ids)
    out: dict[tuple[str, str], Reading] = {}
    for ref in refs:
        rid = ref.get("revision_id")
        if rid is not None:
            if int(rid) not in found:
                raise NotReplayable(f"observation revision {rid} is gone")
            rev, obs = found[int(rid)]
            out[obs.sensor, obs.quantity] = Reading.of(obs, rev)
            continue
        row = obs_repo.get_observation(session, int(ref["observation_id"]))
        if row is None:
            raise NotReplayable(f"observation {ref['observation_id']} is gone")
        out[row.sensor, row.quantity] = Reading.of(row, None)
    return out
