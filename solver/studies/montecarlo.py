"""Monte Carlo over forecast noise: K seeded realizations of the forecast error.

Realization i runs the closed loop with ``seed = seed0 + i``: the forecast expectation is one
draw from the truncated normal of the paper's forecast model (E = a actual + b, sigma = p
actual / 3, truncated to [0, E + 3 sigma]); CC-MPC also gets sigma, MPC only the drawn
expectation. Reported: the distribution of total CSO and WWTP volume (median, 5th and 95th
percentiles) and, per tank, how often the chance constraint was violated.

Chance-constraint violation, per tank and step: the controller's plan at step k said the tank
would not overflow during the step (planned overflow below ``eps`` m3/s, or the step was skipped
because every tank stays below 90 % whatever the gamma-quantile inflow), and SWMM's tank
overflowed during it (more than ``min_volume`` m3). Two frequencies are given: over all such
steps, and over the steps where the constraint was close to binding (the planned
gamma-quantile of the next volume above ``near`` of the tank's maximum), the ones the chance
constraint is about; both are compared with 1 - gamma.

A third frequency counts only the near-limit steps on which the plan *met* its upper chance
constraint, i.e. needed no slack c of (11)/(26): the planned gamma-quantile at most the maximum
(with no planned overflow, ``c >= upper - Vmax``). On the other near-limit steps the plan itself
accepted a violation (the slack is cheaper than holding water elsewhere, or the tank is full
whatever the controller does), so they say nothing about the calibration of sigma.

Beside each near-limit frequency stands the one the plans predicted ("expected"): the mean over
those steps of each plan's own probability that the tank overflows in the step, ``P(V[k+1] >
Vmax)`` for the normal of the planned mean ``pred_V`` and the sigma its gamma-quantile implies,
``(pred_upper - pred_V) / Q(gamma)``. A realized frequency well above it is a biased or too
narrow prediction; one at or below it on steps where the plan accepted a violation is a plan
that took a risk it knew (MPC, without a sigma, predicts 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import ndtr

from solver.controllers import CONTROLLERS
from solver.evaluation import TraceNames
from solver.model import truncated_quantile
from solver.network import Network
from solver.plant import RunParams, SimulationResult
from solver.studies.execute import Executor
from solver.studies.members import run_members

EPS = 1e-6  # m3/s: a planned overflow below this is no overflow
MIN_VOLUME = 1.0  # m3 in one step: a realized overflow below this is rounding
#: the fill above which a step is near the limit (and calibration uses its residual)
NEAR = 0.9
SLACK_TOL = 1e-6  # relative: a planned quantile up to (1 + this) Vmax needed no slack


@dataclass
class TankViolations:
    steps: int = 0  # steps with "no overflow" planned
    violated: int = 0
    near_steps: int = 0  # of those, steps with the quantile above NEAR of the maximum
    near_violated: int = 0
    met_steps: int = 0  # of the near steps, those whose plan needed no slack c
    met_violated: int = 0
    # the sum of the plans' overflow probabilities on the near steps (None: no pred_V or Q)
    near_expected: float | None = None

    @property
    def frequency(self) -> float | None:
        return self.violated / self.steps if self.steps else None

    @property
    def near_frequency(self) -> float | None:
        return self.near_violated / self.near_steps if self.near_steps else None

    @property
    def met_frequency(self) -> float | None:
        return self.met_violated / self.met_steps if self.met_steps else None

    @property
    def near_expected_frequency(self) -> float | None:
        """The plans' own mean overflow probability on the near steps."""
        if self.near_expected is None or not self.near_steps:
            return None
        return self.near_expected / self.near_steps

    def add(self, other: TankViolations) -> None:
        self.steps += other.steps
        self.violated += other.violated
        self.near_steps += other.near_steps
        self.near_violated += other.near_violated
        self.met_steps += other.met_steps
        self.met_violated += other.met_violated
        if other.near_expected is not None:
            self.near_expected = (self.near_expected or 0.0) + other.near_expected


def overflow_probability(
    mean: np.ndarray, upper: np.ndarray, vmax: float, quantile: float
) -> np.ndarray:
    """``P(V > vmax)`` for V normal with ``mean`` and the sigma ``(upper - mean) / quantile``
    (a point mass at ``mean`` where that sigma is not positive)."""
    sigma = (upper - mean) / quantile if quantile > 0 else np.zeros_like(mean)
    out = (mean > vmax).astype(float)
    pos = sigma > 0
    out[pos] = ndtr((mean[pos] - vmax) / sigma[pos])
    return out


def violations(
    result: SimulationResult, network: Network, quantile: float | None = None
) -> dict[str, TankViolations]:
    """Per tank, the steps planned without overflow and how often SWMM overflowed on them;
    with the chance constraints' ``quantile`` Q(gamma), the plans' expected frequency too."""
    out: dict[str, TankViolations] = {}
    tr = result.traces
    dt = float(network.dt)
    for tank in network.tanks:
        planned = tr.get(TraceNames.pred_cso(tank.name))
        if planned is None:
            continue
        upper = tr[TraceNames.pred_upper(tank.name)]
        realized = tr[TraceNames.cso(tank.name)] * dt
        none = np.where(np.isnan(planned), False, planned <= EPS)
        over = realized > MIN_VOLUME
        up = np.nan_to_num(upper, nan=0.0)
        near = none & (up >= NEAR * tank.max_volume)
        met = near & (up <= (1.0 + SLACK_TOL) * tank.max_volume)
        mean = tr.get(TraceNames.pred_volume(tank.name))
        expected = None
        if quantile is not None and mean is not None:
            p = overflow_probability(np.nan_to_num(mean, nan=0.0), up, tank.max_volume, quantile)
            expected = float(p[near].sum())
        out[tank.name] = TankViolations(
            steps=int(none.sum()),
            violated=int((none & over).sum()),
            near_steps=int(near.sum()),
            near_violated=int((near & over).sum()),
            met_steps=int(met.sum()),
            met_violated=int((met & over).sum()),
            near_expected=expected,
        )
    return out


@dataclass
class MonteCarloReport:
    params: dict[str, Any]
    seeds: list[int]
    totals: list[float]
    wwtp: list[float]
    tanks: dict[str, TankViolations]
    failed: dict[int, str] = field(default_factory=dict)

    @staticmethod
    def _quantiles(x: list[float]) -> dict[str, float | None]:
        if not x:
            return {"median": None, "p5": None, "p95": None}
        a = np.asarray(x)
        return {
            "median": float(np.median(a)),
            "p5": float(np.percentile(a, 5)),
            "p95": float(np.percentile(a, 95)),
        }

    def to_dict(self) -> dict[str, Any]:
        gamma = float(self.params["gamma"])
        return {
            "params": self.params,
            "realizations": len(self.seeds),
            "seeds": self.seeds,
            "failed": {str(k): v for k, v in self.failed.items()},
            "total_cso": self._quantiles(self.totals) | {"values": self.totals},
            "wwtp": self._quantiles(self.wwtp) | {"values": self.wwtp},
            "one_minus_gamma": 1.0 - gamma,
            "chance_constraints": {
                name: {
                    "steps": v.steps,
                    "violated": v.violated,
                    "frequency": v.frequency,
                    "near_steps": v.near_steps,
                    "near_violated": v.near_violated,
                    "near_frequency": v.near_frequency,
                    "near_expected_frequency": v.near_expected_frequency,
                    "met_steps": v.met_steps,
                    "met_violated": v.met_violated,
                    "met_frequency": v.met_frequency,
                }
                for name, v in self.tanks.items()
            },
        }

    def to_markdown(self) -> str:
        d = self.to_dict()
        p = self.params
        lines = [
            f"### Monte Carlo: {p['controller']} on {p['event']}, {len(self.seeds)} "
            f"realizations (gamma {p['gamma']:g}, bound {p['bound']:g}, scale {p['scale']:g}, "
            f"offset {p['offset']:g})",
            "",
            "| m3 | median | 5th percentile | 95th percentile |",
            "| --- | ---: | ---: | ---: |",
        ]
        for label, key in (("Total CSO", "total_cso"), ("WWTP volume", "wwtp")):
            q = d[key]
            lines.append(f"| {label} | {_f(q['median'])} | {_f(q['p5'])} | {_f(q['p95'])} |")
        lines += [
            "",
            f"Chance constraints (1 - gamma = {1 - float(p['gamma']):.2f}): steps planned "
            "without overflow on which the tank overflowed; near the limit: the planned "
            "gamma-quantile above 90 % of the maximum; expected: the plans' own mean overflow "
            "probability on those steps; met: of those, the plans that needed no slack.",
            "",
            "| tank | steps | violated | frequency | near the limit | violated | frequency "
            "| expected | met | violated | frequency |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for name, v in self.tanks.items():
            lines.append(
                f"| {name} | {v.steps:,} | {v.violated:,} | {_p(v.frequency)} | "
                f"{v.near_steps:,} | {v.near_violated:,} | {_p(v.near_frequency)} | "
                f"{_p(v.near_expected_frequency)} | "
                f"{v.met_steps:,} | {v.met_violated:,} | {_p(v.met_frequency)} |"
            )
        if self.failed:
            lines += [
                "",
                "Failed realizations: "
                + ", ".join(f"seed {s}: {e}" for s, e in self.failed.items()),
            ]
        return "\n".join(lines) + "\n"


def _f(x: float | None) -> str:
    return "" if x is None else f"{x:,.0f}"


def _p(x: float | None) -> str:
    return "" if x is None else f"{x:.3f}"


def monte_carlo(
    base: RunParams,
    realizations: int,
    network: Network,
    workdir: str | Path,
    *,
    seed: int = 0,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> MonteCarloReport:
    if realizations < 1:
        raise ValueError("realizations must be >= 1")
    if not CONTROLLERS[base.controller].uses_forecast:
        raise ValueError("controller: Monte Carlo over forecast noise needs mpc or ccmpc")
    seeds = [seed + i for i in range(realizations)]
    members = [replace(base, seed=s) for s in seeds]
    results = run_members(members, workdir, workers=workers, progress=progress, executor=executor)
    totals, wwtp, failed = [], [], {}
    tanks: dict[str, TankViolations] = {}
    # Q(gamma) of the chance constraints (MPCSettings' default truncation); MPC plans no sigma
    chance = CONTROLLERS[base.controller].chance_constrained
    quantile = truncated_quantile(base.gamma) if chance else 0.0
    for s, r in zip(seeds, results, strict=True):
        if r.result is None:
            failed[s] = r.error or "failed"
            continue
        totals.append(float(r.result.kpis.total))
        wwtp.append(float(r.result.kpis.wwtp))
        for name, v in violations(r.result, network, quantile).items():
            tanks.setdefault(name, TankViolations()).add(v)
    params = replace(base, seed=None).to_dict()
    return MonteCarloReport(params, seeds, totals, wwtp, tanks, failed)
