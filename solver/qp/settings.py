"""The settings of an MPC / CC-MPC controller and its QP, declared once with their defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from solver.model import check_gamma
from solver.qp.vocabulary import OUTFLOW_LIMITS

SOLVERS = ("piqp", "clarabel", "osqp", "highs")
#: solvers of linear programs only: their problem takes the roughness as an L1 term
LP_SOLVERS = ("highs",)
ROUGHNESS = ("quadratic", "l1")
#: the fall-back path of an LP solve that fails its certificate (with its own retry solver)
LP_FALLBACK = "piqp"
#: "accumulated": the paper's eq. 43/45 (qw[k] weighted W dt (N - k)); "volume": W dt N at every
#: step; "priority": W dt ((N - k) + late_weight N), plus an optional terminal cost of the water
#: stored at the end of the horizon (terminal_weight)
OVERFLOW_COSTS = ("accumulated", "volume", "priority")
#: the internal model: "identified" takes a tank's ``model_beta`` from the network description
#: where one is given (solver/studies/identify.py); "paper" the line of the orifice (max flow
#: / volume)
MODELS = ("identified", "paper")
#: whose chance-constraint slack weights: "tank" (a tank's own [[tanks]] slack_weight where the
#: description gives one), "network" ([weights] slack for every tank, the paper's)
SLACK_WEIGHTS = ("tank", "network")
#: the cost of stored water of the default formulation (MPCSettings.store_weight; chosen by
#: measurement: docs/results.md, "Draining early")
STORE_WEIGHT = 1e-5
#: named formulations: the MPCSettings fields each one sets (``formulation_settings``). "paper"
#: is the paper's controller (eqs. 43-50: the accumulated overflow cost, the forecast noise's
#: sigma, the orifice line as the model, a horizon of N fine steps, no cost of stored water);
#: "priority", the default, is measured in docs/results.md ("The default controller"):
#: overflow priorities over time, a coarse tail of 12 x 30 min, the model-error sigma and the
#: identified model with its passive outflows anchored at the measured volumes, and a small
#: cost of stored water ("Draining early")
FORMULATIONS: dict[str, dict[str, str | int | bool | float]] = {
    "paper": {
        "overflow_cost": "accumulated",
        "tail_steps": 0,
        "model_error": "none",
        "model": "paper",
        "passive_anchor": False,
        "slack_weights": "network",
        "store_weight": 0.0,
    },
    "priority": {
        "overflow_cost": "priority",
        "tail_steps": 12,
        "model_error": "identified",
        "model": "identified",
        "passive_anchor": True,
        "slack_weights": "tank",
        "store_weight": STORE_WEIGHT,
    },
}
#: the formulation of a controller made by name (solver.controllers.make_controller) when none
#: is given. MPCSettings() itself is that formulation on the fine horizon alone (tail_steps 0:
#: a window of N forecast rows, what a plan reads when its forecast does not reach the tail)
DEFAULT_FORMULATION = "priority"
#: CC-MPC's model-error variance (solver/studies/calibration.py): "none" is the paper's eq. 50
MODEL_ERRORS = ("none", "identified")
#: the retry solve: unscaled cost and a tight tolerance (slower, but robust where the first fails)
RETRY_EPS = 1e-9
RETRY_COST_SCALE = 1.0


@dataclass(frozen=True)
class MPCSettings:
    """Everything that configures :class:`solver.qp.problem.MPCProblem` and
    :class:`solver.controllers.mpc.MPCController`. Values are checked and normalized on creation
    (``horizon`` to int, the floats to float)."""

    horizon: int = 24  # prediction steps N
    chance: bool = False  # CC-MPC (chance constraints with slacks) instead of MPC
    gamma: float = 0.9  # confidence of the chance constraints
    lower_z: float = -math.inf  # lower truncation of the inflow noise (solver/model/chance.py)
    solver: str = "highs"  # one of SOLVERS (highs: the LP path, PIQP+Clarabel its fall-back)
    eps: float = 1e-7  # solver tolerance (each back end maps it to its own settings)
    cost_scale: float | None = None  # cost divisor the solver sees; None = max weight / 100
    outflow_limit: str = "linear"  # "linear" (beta V, eq. 19) or "orifice" (piecewise linear)
    overflow_cost: str = "priority"  # one of OVERFLOW_COSTS ("accumulated": eq. 43/45)
    # overflow_cost "priority": qw[k] weighted W dt ((N - k) + late_weight N): eq. 45's
    # discount of late overflows, but the last step's overflow costs (1 + late_weight N) /
    # ((1 + late_weight) N) of the first's (0.52 at 1 and N = 24), so a later overflow of a tank
    # of twice the weight (Astlingen: T6 10000 against 5000, 5000 against T1's 1000) never
    # costs less than an earlier one of the lower-weight tank; 0 is eq. 45
    late_weight: float = 1.0
    # overflow_cost "priority": each m3 left in tank i after the last step costs terminal_weight
    # times a m3 of its overflow at the first step (W_i (1 + late_weight) N); 0 = none (measured
    # in docs/results.md, "Formulations": every value tried spilled more)
    terminal_weight: float = 0.0
    # a cost of the water held in the tanks, per step: each m3 in a tank after a step (fine
    # steps and every fine step of the coarse tail) costs store_weight times what a m3 sent to
    # the WWTP earns (|weights.wwtp_flow| / dt). Without it nothing in eq. 43 prefers draining
    # early: the WWTP reward of a m3 is the same whenever it leaves within the horizon and an
    # overflow costs only once a tank is full, so where no flow limit binds the LP is
    # indifferent, the roughness term breaks the tie towards holding the previous flow, and the
    # receding horizon postpones draining until the tanks are full to the brim (theta's draft,
    # its plant limit the pipe's capacity: the MPC spilled 25.37 m3, all-open 0). A tie-break:
    # far below a passive tank's WWTP reward per m3 and step (Astlingen's T1: beta dt = 0.116
    # of a m3 sent) and every overflow and slack weight. Measured (docs/results.md, "Draining
    # early"): 1e-5 spills 0 on theta's draft (1e-6 does too) and changes no Astlingen total
    # CSO by more than +0.5 / -14 m3 on the four events; 1e-4 put 6.6 m3 more on aug2008's
    # CC-MPC, 1e-3 22 m3 more on its MPC. 0 = none (formulation "paper")
    store_weight: float = STORE_WEIGHT
    outflow_tol: float = 0.05  # relative gap of the piecewise-linear orifice bound
    # a second solver for the rare states the first cannot finish (PIQP stalls at its iteration
    # limit on some states with every tank full); None, or the same as ``solver``, disables it
    retry_solver: str | None = "clarabel"
    # skip the solve while no tank can pass this fill (MPCController.clear_ahead); 0 = never skip
    skip_fill: float = 0.9
    # a solve slower than this (s) counts as failed: its plan arrives too late to apply
    deadline: float | None = None
    # the roughness term: "quadratic" (eq. 43) or "l1" (l1_weight * sum |u[k] - u[k-1]|, with
    # difference variables, an LP); None: "l1" for an LP solver (highs), "quadratic" otherwise
    roughness: str | None = None
    # weight of the L1 roughness per m3/s of |du| (bench/lp_weight.py, oct2005: from 1e-7 to
    # 1e-3 every plan's eq.-43 cost is within 1e-4 of the audited QP optimum; without the term
    # (0) the LP's vertex is off by up to 1.7e-4 on 2 of 120 CC-MPC states)
    l1_weight: float = 1e-5
    # an LP solve is accepted when its point (polished if need be, solver/qp/lp.py) violates no
    # constraint by more than cert_violation (scaled units: at T1's overflow weight a violation
    # of 1e-10 buys a cost of about 1e-4 of a dry-weather objective) and (f - dual bound) /
    # max(1, |f|) <= cert_gap; otherwise the fall-back
    cert_violation: float = 1e-12
    cert_gap: float = 1e-6
    # an LP solve the certificate refuses is solved once more from no basis (a cold start) when
    # the LP has at most this many columns, and goes straight to the fall-back above it: a cold
    # start costs up to 793 simplex iterations on Astlingen's 1,416 columns, but 12,000 to
    # 20,000 on bench/scale.py's K = 96 (21,888): its ccmpc loop restarted 18 of 144 solves,
    # and without the restarts took 127,843 iterations instead of 279,956 (docs/benchmarks.md,
    # "Issue 30, session 2"); 0 = never restart
    cold_restart_columns: int = 5_000
    # --- a coarse tail on the horizon (solver/qp/tail.py, docs/results.md "A coarse horizon
    # tail"): after the N fine steps, tail_steps steps of tail_every fine steps each, controls
    # and overflows held over each (move blocking), the exact lifted model; 0 = off
    tail_steps: int = 0
    tail_every: int = 6
    # the tail's outflow bound u <= f(V): at the coarse step's start and end volume ("both",
    # conservative) or at its start only ("start")
    tail_outflow: str = "both"
    # CC-MPC: "identified" widens the upper chance constraints (11)/(26) by each tank's
    # model-error sigma identified against SWMM (solver/studies/calibration.py); "none" is the
    # paper's sigma of the forecast noise alone (eq. 50; formulation "paper"). What it changes
    # is measured in docs/results.md, "Chance-constraint calibration"
    model_error: str = "identified"
    # the internal model (MODELS): "identified" uses the description's model_beta (Astlingen:
    # T5's, fitted on aug2000 and oct2000; docs/results.md "The internal model against SWMM")
    model: str = "identified"
    # anchor each passive tank's first-step outflow at the measured volume: the fully open
    # orifice's flow there instead of the model's beta V (LinearModel.passive_offset); later
    # steps keep beta V (a constant offset held over the horizon would drain a tank the line
    # keeps above empty: infeasible plans). docs/results.md, "The default controller's chance
    # constraints": T5's near-limit violations 0.09-0.15 -> about 0.01
    passive_anchor: bool = True
    # the chance-constraint slacks' weights (SLACK_WEIGHTS): "tank" reads each tank's own
    # slack_weight (Astlingen: T6's, docs/results.md "The default controller's chance
    # constraints"), "network" the paper's [weights] slack for every tank
    slack_weights: str = "tank"

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}")
        check_gamma(self.gamma)
        if self.outflow_limit not in OUTFLOW_LIMITS:
            raise ValueError(
                f"outflow_limit must be 'orifice' or 'linear', not {self.outflow_limit!r}"
            )
        if self.overflow_cost not in OVERFLOW_COSTS:
            raise ValueError(
                f"overflow_cost must be one of {', '.join(OVERFLOW_COSTS)}, "
                f"not {self.overflow_cost!r}"
            )
        if not (math.isfinite(self.terminal_weight) and self.terminal_weight >= 0.0):
            raise ValueError(f"terminal_weight must be finite and >= 0, got {self.terminal_weight}")
        if not (math.isfinite(self.late_weight) and self.late_weight >= 0.0):
            raise ValueError(f"late_weight must be finite and >= 0, got {self.late_weight}")
        if not (math.isfinite(self.store_weight) and self.store_weight >= 0.0):
            raise ValueError(f"store_weight must be finite and >= 0, got {self.store_weight}")
        if self.retry_solver is not None and self.retry_solver not in SOLVERS:
            raise ValueError(f"unknown retry solver {self.retry_solver!r}")
        if self.roughness is not None and self.roughness not in ROUGHNESS:
            raise ValueError(f"roughness must be 'quadratic' or 'l1', not {self.roughness!r}")
        if self.solver in LP_SOLVERS and self.roughness == "quadratic":
            raise ValueError(f"{self.solver} solves LPs: roughness must be 'l1', not 'quadratic'")
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}, not {self.model!r}")
        if self.model_error not in MODEL_ERRORS:
            raise ValueError(
                f"model_error must be one of {', '.join(MODEL_ERRORS)}, not {self.model_error!r}"
            )
        if not self.l1_weight >= 0.0:
            raise ValueError(f"l1_weight must be >= 0, got {self.l1_weight}")
        if self.cold_restart_columns < 0:
            raise ValueError(f"cold_restart_columns must be >= 0, got {self.cold_restart_columns}")
        normal = {
            "horizon": int(self.horizon),
            "chance": bool(self.chance),
            "gamma": float(self.gamma),
            "outflow_tol": float(self.outflow_tol),
            "skip_fill": float(self.skip_fill),
            "deadline": None if self.deadline is None else float(self.deadline),
            "l1_weight": float(self.l1_weight),
            "terminal_weight": float(self.terminal_weight),
            "late_weight": float(self.late_weight),
            "store_weight": float(self.store_weight),
        }
        for name, value in normal.items():
            object.__setattr__(self, name, value)
        # the coarse tail
        if isinstance(self.tail_steps, bool) or int(self.tail_steps) < 0:
            raise ValueError(f"tail_steps must be an integer >= 0, got {self.tail_steps!r}")
        if isinstance(self.tail_every, bool) or int(self.tail_every) < 1:
            raise ValueError(f"tail_every must be an integer >= 1, got {self.tail_every!r}")
        if self.tail_outflow not in ("both", "start"):
            raise ValueError(f"tail_outflow must be 'both' or 'start', not {self.tail_outflow!r}")
        object.__setattr__(self, "tail_steps", int(self.tail_steps))
        object.__setattr__(self, "tail_every", int(self.tail_every))
        if not isinstance(self.passive_anchor, bool):
            raise ValueError(f"passive_anchor must be true or false, got {self.passive_anchor!r}")
        object.__setattr__(self, "passive_anchor", bool(self.passive_anchor))
        if self.slack_weights not in SLACK_WEIGHTS:
            raise ValueError(
                f"slack_weights must be one of {', '.join(SLACK_WEIGHTS)}, "
                f"not {self.slack_weights!r}"
            )

    @property
    def window(self) -> int:
        """Forecast rows a solve reads: the N fine steps and the fine steps of the tail."""
        return self.horizon + self.tail_steps * self.tail_every

    def steps_counted(self, k: int) -> float:
        """How many steps of the accumulated overflow volume the overflow of fine step ``k``
        is counted in (its weight is that times W dt; N is the ``window``)."""
        N, cost = self.window, self.overflow_cost
        if cost == "accumulated":  # eq. 45: qw[k] enters V^w[k..N-1]
            return float(N - k)
        if cost == "priority":
            return float(N - k) + self.late_weight * N
        return float(N)

    @property
    def formulation(self) -> str:
        """The name in FORMULATIONS these settings follow ("paper", "priority"), or "custom"."""
        for name, fields in FORMULATIONS.items():
            if all(getattr(self, k) == v for k, v in fields.items()):
                return name
        return "custom"

    @property
    def controller(self) -> str:
        """The controller name these settings make: "ccmpc" or "mpc"."""
        return "ccmpc" if self.chance else "mpc"

    @property
    def l1(self) -> bool:
        """True when the roughness is the L1 term (the problem is an LP)."""
        if self.roughness is None:
            return self.solver in LP_SOLVERS
        return self.roughness == "l1"

    @property
    def retry(self) -> MPCSettings | None:
        """The settings of the retry solve, or None when there is none. An LP solver's
        fall-back is the QP path (``LP_FALLBACK`` with the quadratic roughness, the project's
        tolerance and its own retry by ``retry_solver``)."""
        if self.retry_solver is None or self.retry_solver == self.solver:
            return None
        if self.solver in LP_SOLVERS:
            plain = MPCSettings()
            return replace(self, solver=LP_FALLBACK, roughness=None, eps=plain.eps, cost_scale=None)
        return replace(
            self,
            solver=self.retry_solver,
            eps=RETRY_EPS,
            cost_scale=RETRY_COST_SCALE,
            retry_solver=None,
        )


def formulation_settings(name: str, base: MPCSettings | None = None) -> MPCSettings:
    """``base`` (default ``MPCSettings()``) with the fields of formulation ``name`` (FORMULATIONS:
    "paper" is the paper's controller, "priority" the default); an unknown name raises a
    ValueError naming the field."""
    if name not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {', '.join(FORMULATIONS)}, not {name!r}")
    return replace(MPCSettings() if base is None else base, **FORMULATIONS[name])  # type: ignore[arg-type]
