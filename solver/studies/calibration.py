"""Model-error variance of the chance constraints: identified one-step residuals against SWMM.

The paper's sigma (eq. 50) is the spread of the tank volumes caused by the forecast noise alone;
it treats the internal linear model (linear reservoirs, delay cascades) as exact. Against SWMM it
is not: on oct2005 the forecast sigma of T1's one-step volume is about 0.3 m3 in the tail of the
storm, while SWMM's T1 sits full and spills 1-3 m3 per step that the model does not see (the
model's outflow beta V at the top slightly exceeds what the real tank passes). The upper chance
constraints (11)/(26) then hold on paper and fail in SWMM far more often than 1 - gamma.

This module adds a per-tank **model-error** standard deviation ``e_i`` (m3 per step), identified
from the one-step residuals of the controller's prediction against SWMM:

* residual of tank i at a solved step k: ``(V[k+1] + dt cso[k]) - (pred_V[k] + dt pred_cso[k])``,
  SWMM's volume before the overflow is taken out against the model's (P of problem.py), i.e. the
  quantity the upper constraint bounds;
* taken only at the steps whose predicted P is at least ``NEAR`` of the maximum (the steps the
  constraint is about; dry-weather residuals are ~0 and would dilute it), over the
  identification events, with the perfect forecast (so the residual is the model's and the
  control's error, not the forecast's);
* ``e_i`` is fitted to the upper tail: the normal sigma whose 90 % quantile is the residuals'
  90 % quantile (:func:`tail_std`). The residuals are heavy-tailed and skewed (a few
  residuals of -100 m3 at a storm's onset, where the model is pessimistic, against 90 %
  quantiles of 2-30 m3), so their root mean square (8-130 m3) would describe the harmless
  side; only water above the model's prediction spills.

In the QP the error enters as independent process noise on each tank's volume at every step,
propagated by the model: ``Var_e V[k+1] = sum_{m<=k} (A^m E)^2 e^2`` (E: the tank columns). It
widens only the *upper* limits (11)/(26) (and the reported gamma-quantile); the lower ones
(10)/(29) keep the paper's sigma. ``MPCSettings.model_error`` selects it ("none" is eq. 50).

The numbers are each tank's ``model_error`` in the network description (Astlingen's in
``solver/network/shipped/astlingen.toml``); ``python -m solver.studies.calibration [--network N]``
identifies them (for Astlingen on aug2000, oct2000 and aug2008, evaluated on oct2005:
docs/results.md, "Chance-constraint calibration").
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from solver.evaluation import TraceNames
from solver.model import truncated_quantile
from solver.network import Network
from solver.studies.montecarlo import NEAR

if TYPE_CHECKING:
    from solver.plant import SimulationResult

#: the quantile of the residuals the normal model error is fitted to (the paper's baseline gamma)
LEVEL = 0.9
#: the events the shipped numbers were identified on (oct2005, the paper's, is held out)
IDENTIFICATION_EVENTS = ("aug2000", "oct2000", "aug2008")


def residuals(
    result: SimulationResult, network: Network, near: float = NEAR
) -> dict[str, np.ndarray]:
    """The one-step residuals of P per tank at the solved steps predicted near the limit."""
    tr = result.traces
    dt = float(network.dt)
    out: dict[str, np.ndarray] = {}
    for t in network.tanks:
        pv = tr.get(TraceNames.pred_volume(t.name))
        if pv is None:
            continue
        v = np.asarray(tr[TraceNames.volume(t.name)], dtype=float)
        cso = np.asarray(tr[TraceNames.cso(t.name)], dtype=float) * dt
        pc = np.asarray(tr[TraceNames.pred_cso(t.name)], dtype=float) * dt
        pred = np.asarray(pv, dtype=float) + pc
        real = np.append(v[1:], np.nan) + cso
        use = np.isfinite(pred) & np.isfinite(real) & (pred >= near * t.max_volume)
        out[t.name] = (real - pred)[use]
    return out


def tail_std(values: Sequence[np.ndarray], level: float = LEVEL) -> float:
    """The normal sigma whose ``level``-quantile is the pooled residuals' one: ``q_level(r) /
    Q(level)`` (0 without residuals or when that quantile is not positive)."""
    x = np.concatenate([np.asarray(v, dtype=float) for v in values]) if values else np.zeros(0)
    if not x.size:
        return 0.0
    q = float(np.quantile(x, level))
    return max(q, 0.0) / truncated_quantile(level)


def identify(
    network: Network, events: Sequence[str], workdir: Path, solver: str = "highs"
) -> dict[str, float]:
    """``e_i`` per tank from CC-MPC runs (paper sigma, perfect forecast) on ``events``."""
    from solver.controllers import MPCController
    from solver.plant import RunParams, closed_loop, forecast_for, perfect_forecast
    from solver.qp import DEFAULT_FORMULATION, MPCSettings, formulation_settings
    from solver.swmm import write_event_copy

    pooled: dict[str, list[np.ndarray]] = {t.name: [] for t in network.tanks}
    for event in events:
        actual = perfect_forecast(network, event, workdir)
        forecast = forecast_for(RunParams(event=event, network=network.name), actual)
        # the default controller (its formulation, tail included) with the paper's sigma
        base = MPCSettings(chance=True, solver=solver)
        settings = formulation_settings(DEFAULT_FORMULATION, base)
        controller = MPCController(network, replace(settings, model_error="none"))
        inp = write_event_copy(
            network.inp_path, workdir / f"{event}-calibration.inp", network.event(event)
        )
        result = closed_loop(network, controller, inp, forecast, actual=actual)
        for name, r in residuals(result, network).items():
            pooled[name].append(r)
    return {name: round(tail_std(r), 2) for name, r in pooled.items()}


def main(argv: Sequence[str] | None = None) -> None:
    import tempfile

    from solver.network import load_network

    ap = argparse.ArgumentParser(description="Identify the model-error sigma of each tank.")
    ap.add_argument("--network", default="astlingen")
    ap.add_argument("--events", nargs="+", default=list(IDENTIFICATION_EVENTS))
    ap.add_argument("--solver", default="highs")
    args = ap.parse_args(argv)
    network = load_network(args.network)
    with tempfile.TemporaryDirectory(prefix="calibration-") as tmp:
        found = identify(network, args.events, Path(tmp), args.solver)
    print(f"# {network.name}: identified on {', '.join(args.events)} ({args.solver}), m3 per step;")
    print("# each tank's [[tanks]] entry of the description takes the line below its name")
    for name, value in found.items():
        print(f"{name}: model_error = {value}")


if __name__ == "__main__":
    main()
