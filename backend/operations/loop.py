"""The operations loop: once per control step of the network, a plan from the present state and
the newest forecast, stored and published.

Timing (service clock, :mod:`backend.operations.clock`):

* the steps start at ``t_k = floor(now / dt) * dt`` (UNIX epoch multiples of the network's
  ``dt``, UTC); each gets exactly one ``operation_steps`` row;
* a step waits until every tank has an observation measured at or after ``t_k``, or until
  ``grace_s`` past ``t_k``, whichever comes first;
* its settings are valid until ``t_k + valid_steps * dt``.

One MPC controller lives as long as the loop and carries the water in the delay cells and the
flows of the previous step from step to step (like ``ccmpc simulate``'s closed loop; with its
coarse tail where the forecast covers it, else without: ``PlanControllers``); it always
solves, so every step has a trajectory. Without a state, a forecast or a usable solve, the step's
settings are the network's safe rule (source ``fallback``, with the reason). Overrides in force
at ``t_k`` hold their outlets in the QP and in the settings (source ``override``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from backend.config import Settings
from backend.jobs.leases import Leases
from backend.jobs.periodic import Periodic
from backend.operations.clock import Clock
from backend.operations.facts import StepFacts, TankState
from backend.operations.learning import OperationsLearning
from backend.operations.rules import boundary, held, safe_in_force, safe_settings, valid_until
from backend.operations.state import (
    LEVEL_QUANTITIES,
    PlanningState,
    Reading,
    planning_state,
    state_json,
    state_of_json,
)
from backend.services.networks import Networks, NetworksError
from solver.controllers import PlanControllers, plan_of, previous_flows, state_vector
from solver.forecast import AlignmentError, ForecastWindow, align, lead_steps
from storage import repository as repo
from storage.models import Forecast, OperationStep, StepSource
from storage.repository import observations as obs_repo
from storage.repository import operations as ops_repo

log = logging.getLogger("ccmpc.operations")

#: what the loop calls after each step is committed: ``subscriber(session, facts)``; the
#: subscriber may add rows to ``session``, the loop commits after it (rolls back if it raises)
Subscriber = Callable[[Session, StepFacts], None]


@dataclass
class _Chain:
    """What the next step takes from this one: its time, its states and the volumes it
    predicted for the next step's start (None: no prediction, e.g. no plan was made)."""

    time: datetime
    state: dict[str, TankState]
    predicted: dict[str, float] | None


@dataclass
class _Planned:
    settings: dict[str, float]
    reason: str | None = None  # why the safe rule is in force
    plan: dict[str, Any] | None = None
    plan_id: int | None = None
    predicted: dict[str, float] | None = None
    warnings: list[str] = field(default_factory=list)
    status: str = ""
    forecast_rows: list[int] | None = None  # the forecast's rows the solve read
    carried: dict[str, Any] | None = None  # the controller's carried state it solved from
    covered: int | None = None  # of forecast_rows, those of forecast values (the rest repeat)


class OperationsLoop:
    """``tick()`` looks at the clock and makes the step that is due (tests call it directly);
    ``start()`` runs it every ``operations.tick_s`` wall seconds in a daemon thread."""

    def __init__(
        self,
        settings: Settings,
        sessions: sessionmaker[Session],
        networks: Networks,
        clock: Clock,
        subscribers: Sequence[Subscriber] | list[Subscriber] = (),
    ) -> None:
        self.ops = settings.operations
        self.sessions = sessions
        if self.ops.network is not None and self.ops.network not in networks:
            raise NetworksError(
                f"operations.network: {self.ops.network!r} is not one of the served networks "
                f"({', '.join(n.name for n in networks)})"
            )
        self.network = networks.get(self.ops.network)
        self.clock = clock
        self.subscribers = subscribers  # read at each step: a list may grow after the start
        # ccmpc simulate's controller (the default formulation with its coarse tail) and the
        # same without the tail for forecasts too short for it, with one carried state
        self.ctrl = PlanControllers(
            self.network, self.ops.controller, float(self.ops.gamma), int(self.ops.horizon)
        )
        # [operations] uncertainty = "learned": the forecast's error learned from the inflows
        # reconstructed from the levels, and steered by (backend.operations.learning)
        self.learning: OperationsLearning | None = None
        if self.ops.uncertainty == "learned":
            chance = self.ops.controller == "ccmpc"
            self.learning = OperationsLearning(
                self.network,
                self.ctrl.rows,
                float(self.ops.gamma) if chance else None,
                self.ops.learning,
            )
        self._ctrl_time: datetime | None = None  # the step the controller last acted on
        self._chain: _Chain | None = None
        # the clock's generation at this loop's last step (None: no step since it started)
        self._generation: int | None = None
        self._thread = Periodic("ccmpc-operations", self.tick, lambda: self.ops.tick_s)
        self.leader: Leases | None = None  # several instances: step only while leading

    # --- the thread -----------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._thread.stop(timeout)

    def wake(self) -> None:
        """Look at the clock now (new observations, a clock set) instead of after ``tick_s``."""
        self._thread.wake()

    @property
    def running(self) -> bool:
        return self._thread.running

    @property
    def errors(self) -> int:
        """Ticks that raised (logged; the loop goes on: a busy database, a bug)."""
        return self._thread.errors

    # --- one look at the clock --------------------------------------------------------------

    def tick(self) -> StepFacts | None:
        """Make the step that is due, if any; returns its facts (None: nothing due yet)."""
        if self.leader is not None and not self.leader.held():
            return None  # another instance is the leader
        if not self.clock.is_set:
            return None
        now = self.clock.now()
        t = boundary(now, self.network.dt)
        name = self.network.name
        with self.sessions() as session:
            if ops_repo.step_at(session, name, t) is not None:
                return None
            observations = self._readings(session, now)
            waited = (now - t).total_seconds()
            missing = [
                tk.name
                for tk in self.network.tanks
                if not any(
                    (tk.name, q) in observations and observations[(tk.name, q)].time >= t
                    for q in LEVEL_QUANTITIES
                )
            ]
            if missing and waited < self.ops.grace_s:
                return None  # wait for the observations of this step
            facts = self._step(session, t, observations, missing)
            session.commit()
            self._publish(session, facts)
            return facts

    def _readings(self, session: Session, now: datetime) -> dict[tuple[str, str], Reading]:
        """The newest level observation per (tank, quantity) measured by ``now``, each with its
        revision in force: the values a step plans from and records."""
        name = self.network.name
        newest = obs_repo.newest_per_sensor(session, name, LEVEL_QUANTITIES, until=now)
        revs = obs_repo.in_force(session, newest.values())
        return {k: Reading.of(o, revs.get(o.id)) for k, o in newest.items()}

    def _publish(self, session: Session, facts: StepFacts) -> None:
        for subscriber in list(self.subscribers):
            try:
                subscriber(session, facts)
                session.commit()
            except Exception:
                session.rollback()
                log.exception(
                    "operations loop: subscriber %r failed on step %s", subscriber, facts.step_id
                )

    def _missed_why(self) -> str:
        """Why steps between the last one and this one were not made."""
        if self._generation is None:
            return "the service was not running"
        if self.clock.generation != self._generation:
            return "the replay clock was set past them (PUT /api/v1/clock)"
        return "the loop fell behind the clock"

    # --- one step ---------------------------------------------------------------------------

    def _step(
        self,
        session: Session,
        t: datetime,
        observations: dict[tuple[str, str], Reading],
        missing: list[str],
    ) -> StepFacts:
        net, ops, dt = self.network, self.ops, self.network.dt
        warnings: list[str] = []
        last = ops_repo.last_step(session, net.name, before=t)
        chain = self._chain_from(last, t)
        if last is not None and last.time < t - timedelta(seconds=dt):
            gap_from = last.time + timedelta(seconds=dt)
            warnings.append(
                f"no plan from {gap_from.isoformat()} to {t.isoformat()}: {self._missed_why()}"
            )
        self._generation = self.clock.generation
        state = planning_state(
            net,
            t,
            observations,
            max_age_s=ops.observation_max_age_s,
            predicted=chain.predicted if chain else None,
            previous=chain.state if chain else None,
        )
        warnings += state.warnings
        if missing:
            warnings.append(
                f"no observation at or after the step's start from {', '.join(missing)} within "
                f"the grace of {ops.grace_s:g} s"
            )
        overrides = ops_repo.active_overrides(session, net.name, t)
        fixed = held(overrides)
        fc = ops_repo.newest_covering(session, net.name, t)
        planned = self._plan(session, t, state, fc, fixed, last)
        warnings += planned.warnings
        learning = None
        if self.learning is not None:
            if not state.unknown:
                self.learning.applied(t, state_vector(net, state.volumes), planned.settings)
            learning = self.learning.summary(t)
        source = (
            StepSource.FALLBACK
            if planned.reason is not None
            else StepSource.OVERRIDE
            if fixed
            else StepSource.PLAN
        )
        forecast_age = (
            None
            if fc is None or fc.reference_time is None
            else ((t - fc.reference_time).total_seconds())
        )
        if forecast_age is not None and forecast_age > ops.forecast_max_age_s:
            warnings.append(
                f"the forecast was issued {forecast_age / 3600:.1f} h before this step "
                f"(more than {ops.forecast_max_age_s / 3600:.1f} h)"
            )
        inputs = {
            "controller": ops.controller,
            "gamma": float(ops.gamma),
            "horizon": int(ops.horizon),
            "forecast_id": fc.id if fc else None,
            "forecast_issued": fc.reference_time.isoformat() if fc and fc.reference_time else None,
            "forecast_age_s": forecast_age,
            "observation_ages": {k: s.age_s for k, s in state.tanks.items()},
            "estimated": state.estimated,
            "unknown": state.unknown,
            "overrides": fixed,
            "fallback_reason": planned.reason,
            # the rule in force by its name and settings when the step fell back
            "safe_rule": net.safe_rule.title if planned.reason is not None else None,
            "status": planned.status,
            "predicted": planned.predicted,
            "planned_with": planned.plan.get("planned_with") if planned.plan else None,
            "uncertainty": ops.uncertainty,
        }
        if learning is not None:
            inputs["learning"] = learning
        planned_from = {
            "observations": [observations[k].ref() for k in sorted(observations)],
            "max_age_s": float(ops.observation_max_age_s),
            "estimates": chain.predicted if chain else None,
            "forecast_id": fc.id if fc else None,
            "forecast_rows": planned.forecast_rows,
            "forecast_covered": planned.covered,
            "overrides": [o.id for o in overrides],
            "fixed": fixed,
            "controller": {
                "name": ops.controller,
                "gamma": float(ops.gamma),
                "horizon": int(ops.horizon),
                "carried": planned.carried,
            },
        }
        end = valid_until(t, dt, ops.valid_steps)
        step = ops_repo.add_step(
            session,
            network=net.name,
            time=t,
            valid_until=end,
            source=source,
            settings=planned.settings,
            plan_id=planned.plan_id,
            forecast_id=fc.id if fc else None,
            state=state_json(state.tanks),
            inputs=inputs,
            warnings=warnings,
            planned_from=planned_from,
        )
        self._chain = _Chain(t, dict(state.tanks), planned.predicted)
        return StepFacts(
            network=net,
            step_id=step.id,
            time=t,
            source=str(source),
            settings=dict(planned.settings),
            valid_until=end,
            plan=planned.plan,
            state=dict(state.tanks),
            forecast_id=fc.id if fc else None,
            forecast_age_s=forecast_age,
            fallback_reason=planned.reason,
            plan_id=planned.plan_id,
            warnings=list(warnings),
            learning=learning,
        )

    def _chain_from(self, last: OperationStep | None, t: datetime) -> _Chain | None:
        """The previous step if it is the one right before ``t`` (from memory, or from its row
        after a restart); None otherwise."""
        before = t - timedelta(seconds=self.network.dt)
        if self._chain is not None and self._chain.time == before:
            return self._chain
        if last is None or last.time != before:
            return None
        predicted = (last.inputs or {}).get("predicted")
        return _Chain(
            last.time,
            state_of_json(last.state or {}),
            {k: float(v) for k, v in predicted.items()} if isinstance(predicted, dict) else None,
        )

    def _plan(
        self,
        session: Session,
        t: datetime,
        state: PlanningState,
        fc: Forecast | None,
        fixed: dict[str, float],
        last: OperationStep | None,
    ) -> _Planned:
        """The settings of the step: a solve, or the safe rule with the reason."""
        safe = safe_settings(self.network) | fixed
        if state.unknown:
            reason = f"the state of {', '.join(state.unknown)} is unknown (no observation, no "
            reason += "estimate)"
            return _Planned(safe, reason, warnings=[safe_in_force(self.network, reason)])
        if fc is None or fc.reference_time is None:
            reason = f"no inflow forecast issued by {t.isoformat()} covers this step"
            return _Planned(safe, reason, warnings=[safe_in_force(self.network, reason)])
        mean, std = repo.forecast_arrays(fc)
        horizon = int(self.ops.horizon)
        try:
            aligned = align(lead_steps(fc.reference_time, t, fc.dt), fc.steps, self.ctrl.rows)
        except AlignmentError as exc:  # newest_covering returned it: cannot happen
            reason = f"forecast {fc.id} does not cover this step ({exc})"
            return _Planned(safe, reason, warnings=[safe_in_force(self.network, reason)])
        window = ForecastWindow(mean[aligned.rows], std[aligned.rows])
        x = state_vector(self.network, state.volumes)
        if self.learning is not None:  # learn from the step just ended, steer this one
            self.learning.observe(t, x)
            window = self.learning.steer(t, window)
        self._continue_controller(t, x, last)
        carried = self.ctrl.carried()  # what a replay of this step resumes from
        # with the tail where the forecast's own rows reach its end, else without it
        covered = fc.steps - aligned.k  # the forecast's rows from the step
        ctrl, action, choice = self.ctrl.act(x, window, covered=covered, fixed=fixed or None)
        self._ctrl_time = t
        plan = plan_of(ctrl, x, action, choice)
        rows = aligned.rows[: ctrl.horizon]  # the rows the controller read
        out = plan.to_dict()
        warnings = list(plan.warnings)
        if aligned.covered < horizon:
            warnings.append(
                f"the forecast covers {aligned.covered} of the {horizon} horizon steps; its last "
                "step is repeated"
            )
        out["warnings"] = list(warnings)
        out["time"] = t.isoformat()
        out["made_at"] = self.clock.now().isoformat()  # the service clock's time
        out["state"] = state_json(state.tanks)
        out["forecast_mean"] = {n: mean[rows, i].tolist() for i, n in enumerate(fc.inflows)}
        out["forecast_std"] = {n: std[rows, i].tolist() for i, n in enumerate(fc.inflows)}
        run = repo.add_plan(
            session,
            controller=self.ops.controller,
            params={
                "forecast_id": fc.id,
                "volumes": state.volumes,
                "time": t.isoformat(),
                "controller": self.ops.controller,
                "gamma": float(self.ops.gamma),
                "horizon": horizon,
                "origin": "operations",
                "fixed": fixed,
            },
            forecast_id=fc.id,
            result=out,
            timings={"solve_s": plan.solve_time},
            network=self.network.name,
        )
        predicted = None
        if self.ctrl.last_plan is not None and self.ctrl.last_plan.ok:
            nxt = self.ctrl.last_plan.x[0, : len(self.network.tanks)]
            predicted = {tk.name: float(v) for tk, v in zip(self.network.tanks, nxt, strict=True)}
        failed = None
        if plan.fallback:
            failed = f"the solve failed ({action.status})"
            warnings = [w for w in warnings if not w.startswith("the solve failed")]
            warnings.append(safe_in_force(self.network, failed))
        out["plan_id"] = run.id
        return _Planned(
            dict(plan.settings),
            failed,
            out,
            run.id,
            predicted,
            warnings,
            action.status,
            [int(r) for r in aligned.rows],
            carried,
            int(aligned.covered),
        )

    def _continue_controller(self, t: datetime, x: np.ndarray, last: OperationStep | None) -> None:
        """Keep the controller's delay cells and previous flows if it acted on the step right
        before ``t``; else start it afresh with the previous step's settings (if any) as the
        flows applied last (the water in the delay cells is then unknown: zero)."""
        before = t - timedelta(seconds=self.network.dt)
        if self._ctrl_time == before:
            return
        previous = None
        if last is not None and last.time == before and last.settings:
            known = {t_.orifice.name for t_ in self.network.controlled}
            previous = {k: float(v) for k, v in last.settings.items() if k in known}
        self.ctrl.reset(u_prev=previous_flows(self.network, x, previous))
