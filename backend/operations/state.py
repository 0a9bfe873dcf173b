"""The state a control step plans from: per tank the newest observation if it is young enough,
else an estimate (the internal model's one-step-ahead prediction of the previous step, chained
while the sensor stays silent), else unknown (the step falls back to the safe rule).

The observer is the simplest honest one: the previous step's plan predicted each tank's volume
at this step's start from the state it started from, the flows it commanded and the forecast
inflow; that prediction is this step's estimate. It is not corrected by the other tanks'
measurements, and it ends with the chain: after a step that made no plan (no forecast, unknown
state) a silent tank is unknown until its sensor returns."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Literal, Protocol

from backend.operations.facts import TankState
from solver.network import Network
from storage.models import Observation, ObservationRevision

#: the quantities a tank's level may be observed as
LEVEL_QUANTITIES = ("depth", "volume")


class Level(Protocol):
    """What the state reads of one observation: an :class:`Observation` or a :class:`Reading`."""

    @property
    def time(self) -> datetime: ...
    @property
    def quantity(self) -> str: ...
    @property
    def value(self) -> float: ...


@dataclass(frozen=True)
class Reading:
    """One observation's value in force as a step read it: the revision (its id) and the
    observation's key. ``revision_id`` None: a row stored without a revision (inserted around
    the repository); its value is the observation's."""

    sensor: str
    quantity: str
    time: datetime
    value: float
    observation_id: int
    revision_id: int | None

    @classmethod
    def of(cls, obs: Observation, rev: ObservationRevision | None) -> Reading:
        value = obs.value if rev is None else rev.value
        rid = None if rev is None else rev.id
        return cls(obs.sensor, obs.quantity, obs.time, float(value), obs.id, rid)

    def ref(self) -> dict[str, Any]:
        """The step's record of it (``planned_from.observations``)."""
        return {
            "sensor": self.sensor,
            "quantity": self.quantity,
            "time": self.time.isoformat(),
            "observation_id": self.observation_id,
            "revision_id": self.revision_id,
        }


@dataclass(frozen=True)
class PlanningState:
    """Per tank its state (``tanks``) or nothing (``unknown``), and the warnings to flag."""

    tanks: dict[str, TankState]
    unknown: list[str]
    warnings: list[str] = field(default_factory=list)

    @property
    def volumes(self) -> dict[str, float]:
        return {name: st.volume for name, st in self.tanks.items()}

    @property
    def estimated(self) -> list[str]:
        return [name for name, st in self.tanks.items() if st.source == "estimated"]


def newest_level(
    network: Network, observations: Mapping[tuple[str, str], Level], tank: str
) -> tuple[float, datetime] | None:
    """The newest observed volume of ``tank`` (m3, from a depth or a volume) and its time."""
    found = [observations[(tank, q)] for q in LEVEL_QUANTITIES if (tank, q) in observations]
    if not found:
        return None
    obs = max(found, key=lambda o: (o.time, o.quantity == "volume"))
    tk = network.tank(tank)
    volume = tk.volume(obs.value) if obs.quantity == "depth" else float(obs.value)
    return min(max(volume, 0.0), tk.max_volume), obs.time


def planning_state(
    network: Network,
    t: datetime,
    observations: Mapping[tuple[str, str], Level],
    *,
    max_age_s: float,
    predicted: Mapping[str, float] | None = None,
    previous: Mapping[str, TankState] | None = None,
) -> PlanningState:
    """The state at step time ``t``. ``observations``: the newest per (sensor, quantity)
    (:func:`storage.repository.observations.newest_per_sensor`, or the :class:`Reading` of each,
    the revision in force); ``predicted``: the previous
    step's one-step-ahead expected volume per tank (None: no previous step right before this
    one); ``previous``: that step's states (for the time of a silent sensor's last value)."""
    tanks: dict[str, TankState] = {}
    unknown: list[str] = []
    warnings: list[str] = []
    for tk in network.tanks:
        level = newest_level(network, observations, tk.name)
        seen = level[1] if level is not None else None
        if level is not None:
            age = max(0.0, (t - level[1]).total_seconds())
            if age <= max_age_s:
                tanks[tk.name] = TankState(level[0], "observed", level[1], age)
                continue
        if seen is None and previous is not None and tk.name in previous:
            seen = previous[tk.name].time
        age_s = None if seen is None else max(0.0, (t - seen).total_seconds())
        last = "never observed" if age_s is None else f"last observed {_age(age_s)} before"
        if predicted is not None and tk.name in predicted:
            volume = min(max(float(predicted[tk.name]), 0.0), tk.max_volume)
            tanks[tk.name] = TankState(volume, "estimated", seen, age_s)
            warnings.append(
                f"{tk.name}: no observation within {_age(max_age_s)} ({last}); its state is the "
                f"model's estimate ({volume:,.0f} m3)"
            )
        else:
            unknown.append(tk.name)
            warnings.append(
                f"{tk.name}: no observation within {_age(max_age_s)} ({last}) and no estimate"
            )
    return PlanningState(tanks, unknown, warnings)


def _age(seconds: float) -> str:
    if seconds < 600:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def state_json(tanks: Mapping[str, TankState]) -> dict[str, dict[str, object]]:
    """The step row's ``state``: per tank volume, source, time (ISO) and age."""
    return {
        name: {
            "volume": st.volume,
            "source": st.source,
            "time": None if st.time is None else st.time.isoformat(),
            "age_s": st.age_s,
        }
        for name, st in tanks.items()
    }


def state_of_json(data: Mapping[str, Mapping[str, object]]) -> dict[str, TankState]:
    """The inverse of :func:`state_json` (a step row read back after a restart)."""
    out: dict[str, TankState] = {}
    for name, st in data.items():
        time = st.get("time")
        age = st.get("age_s")
        source: Literal["observed", "estimated"] = (
            "estimated" if st.get("source") == "estimated" else "observed"
        )
        out[name] = TankState(
            float(str(st.get("volume", 0.0))),
            source,
            datetime.fromisoformat(time) if isinstance(time, str) else None,
            float(age) if isinstance(age, int | float) else None,
        )
    return out
