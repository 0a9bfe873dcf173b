"""The internal model against SWMM: record a run, replay the model, identify it.

:func:`record_plant` runs SWMM on an event with given orifice settings (all open, or the
settings a closed-loop run applied) and records per control step what the internal model
describes: the tank volumes at the step boundaries, each tank's mean inflow, outflow (its mean
outlet flow from the tank balance: inflow - flooding - change of volume) and overflow, the flow
to the plant, and the inflows the perfect forecast gives (``w``).

:func:`replay` runs a :class:`~solver.model.LinearModel` on such a record, ``k`` steps ahead from
SWMM's measured state at every step (``k = n``: open loop from the start), with the measured
controlled outflows (or, ``ctrl="model"``, the model's fully open outflow ``beta V``) and the
recorded ``w``; a tank spills what exceeds its volume. ``passive="orifice"`` replays the passive
tanks with their outlet's real curve instead of ``beta V`` (no linear model can: a bound on
what a piecewise-linear outflow could predict). The delay cells of the measured state
are the cascade driven by the measured outflows of every tank (they hold flows already on their
way, a function of the past inputs alone).

Identification, each on records the evaluation does not use:

- :func:`fit_beta`: a passive tank's volume-flow coefficient by least squares of its measured
  outflow on its volume (``q = beta V``, through the origin); :func:`fit_beta_output` the one
  that minimizes its k-step volume error instead (on Astlingen both agree within 3 %);
- :func:`fit_delays`: the delays of the routes into each tank (upstream outflows and inflows
  ``w``) by least squares of the tank's measured inflow, coordinate descent over 0..``max_delay``
  steps;
- :func:`variant`: the network with those betas and delays, which :func:`solver.model.build_model`
  turns into the identified model (``Tank.model_beta``, ``Tank.delay``, ``Inflow.delay``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from solver import swmm
from solver.model import LinearModel, build_model
from solver.network import Network
from solver.plant import perfect_forecast
from solver.swmm import write_event_copy

__all__ = [
    "PlantRecord",
    "Replay",
    "all_driven",
    "fit_beta",
    "fit_beta_output",
    "fit_delays",
    "model_inflow",
    "record_plant",
    "replay",
    "tank_errors",
    "variant",
]


@dataclass(frozen=True)
class PlantRecord:
    """One SWMM run on the internal model's grid; flows are means over each step (m3/s)."""

    event: str
    dt: float
    volume: np.ndarray  # (n + 1, nt) tank volumes at the step boundaries, m3
    inflow: np.ndarray  # (n, nt)
    outflow: np.ndarray  # (n, nt) the tank's outlet flow (tank balance)
    overflow: np.ndarray  # (n, nt) flooding rate
    wwtp: np.ndarray  # (n,) flow to the treatment plant
    w: np.ndarray  # (n, nw) the perfect forecast's inflows

    @property
    def steps(self) -> int:
        return int(self.inflow.shape[0])


def record_plant(
    network: Network, event: str, workdir: Path, settings: np.ndarray | None = None
) -> PlantRecord:
    """Run ``event`` in SWMM with the controlled orifices at ``settings`` (steps, controlled;
    None: fully open) and record it on the model's grid (see the module docstring)."""
    workdir.mkdir(parents=True, exist_ok=True)
    inp = write_event_copy(
        network.inp_path, workdir / f"{event}-identify.inp", network.event(event)
    )
    dt = float(network.dt)
    rows: list[list[float]] = []
    try:
        with swmm.open_swmm(inp) as sim:
            sim.set_step(dt)
            n = max(1, int(math.ceil(sim.duration / dt - 1e-9)))
            tanks = [sim.index("NODE", t.name) for t in network.tanks]
            links = [sim.index("LINK", t.orifice.name) for t in network.controlled]
            plant = sim.index("NODE", network.wwtp_outfall)
            read = sim.reader(volumes=tanks, inflows=[*tanks, plant], flooded=tanks)
            set_setting = sim.setter()
            rows.append(read())
            for k in range(n):
                for j, link in enumerate(links):
                    s = 1.0 if settings is None else float(settings[min(k, len(settings) - 1), j])
                    set_setting(link, s)
                running = swmm.advance(sim)
                rows.append(read())
                if not running:
                    break
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    obs = np.asarray(rows)
    nt = len(network.tanks)
    vol = obs[:, :nt]
    d_in = np.diff(obs[:, nt : 2 * nt], axis=0) / dt
    d_plant = np.diff(obs[:, 2 * nt], axis=0) / dt
    d_flood = np.diff(obs[:, 2 * nt + 1 :], axis=0) / dt
    out = d_in - d_flood - np.diff(vol, axis=0) / dt
    m = out.shape[0]
    w = perfect_forecast(network, event, workdir / "cache").mean
    w = w[np.clip(np.arange(m), 0, w.shape[0] - 1)]
    return PlantRecord(event, dt, vol, d_in, out, d_flood, d_plant, w)


def all_driven(model: LinearModel) -> LinearModel:
    """The model with every tank's outflow an input (passive ones too): its delay cells then
    depend on the inputs alone, which is how the measured state's cells are reconstructed."""
    net = model.network
    tanks = tuple(dataclasses.replace(t, controlled=True) for t in net.tanks)
    return build_model(dataclasses.replace(net, tanks=tanks))


def measured_states(model: LinearModel, rec: PlantRecord) -> np.ndarray:
    """(n + 1, nx): SWMM's tank volumes and the delay cells driven by the measured outflows."""
    full = all_driven(model)
    nt, n = model.nt, rec.steps
    x = np.zeros((n + 1, model.nx))
    x[:, :nt] = rec.volume[: n + 1]
    cells = slice(nt, model.nx)
    for k in range(n):
        nxt = full.A @ x[k] + full.Bu @ rec.outflow[k] + full.Bw @ rec.w[k]
        x[k + 1, cells] = nxt[cells]
    return x


@dataclass(frozen=True)
class Replay:
    """Predictions ``k`` steps ahead from each start step ``s`` (``starts``)."""

    k: int
    starts: np.ndarray  # (S,)
    volume: np.ndarray  # (S, nt) predicted volume at s + k
    overflow: np.ndarray  # (S, nt) predicted overflow volume over s .. s + k, m3
    wwtp: np.ndarray  # (S,) predicted volume to the plant over s .. s + k, m3


def _orifice_table(network: Network, tank: str, points: int = 401) -> tuple[np.ndarray, np.ndarray]:
    """(volumes, fully open outflows) of ``tank``'s outlet curve on a grid to its full volume."""
    t = network.tank(tank)
    v = np.linspace(0.0, t.max_volume, points)
    return v, np.array([t.orifice.flow(1.0, t.depth(x)) for x in v])


def replay(
    model: LinearModel,
    rec: PlantRecord,
    k: int,
    ctrl: Literal["measured", "model"] = "measured",
    every: int = 1,
    passive: Literal["model", "orifice"] = "model",
) -> Replay:
    """Run ``model`` ``k`` steps from SWMM's measured state at every ``every``-th step.

    ``ctrl="measured"``: the controlled tanks release what they released in SWMM (a volume
    below zero is cut to zero); ``"model"``: they release the model's fully open flow ``beta V``.
    ``passive="orifice"``: the passive tanks release their outlet's real (fully open) flow at
    their volume instead of ``beta V``: the best a piecewise-linear curve could predict.
    ``k >= steps``: one open-loop run from the start over the whole record.
    """
    n, nt, dt = rec.steps, model.nt, model.dt
    k = min(k, n)
    starts = np.arange(0, n - k + 1, every)
    X = measured_states(model, rec)[starts].T.copy()  # (nx, S)
    net = model.network
    ctrl_rows = [net.tank_index[t.name] for t in net.controlled]
    vmax = np.array([t.max_volume for t in net.tanks])[:, None]
    beta_c = np.array([t.beta for t in net.controlled])[:, None]
    curves = {}
    if passive == "orifice":
        curves = {net.tank_index[t.name]: _orifice_table(net, t.name) for t in net.passive}
        model = all_driven(model)  # inputs: the controlled flows, then the passive ones
        order = [t.name for t in model.network.controlled]
        pos = [order.index(t.name) for t in net.controlled] + [
            order.index(net.tanks[i].name) for i in curves
        ]
    spill = np.zeros((nt, len(starts)))
    wwtp = np.zeros(len(starts))
    for j in range(k):
        v = X[ctrl_rows]
        u = rec.outflow[starts + j][:, ctrl_rows].T if ctrl == "measured" else beta_c * v
        if curves:
            q = [np.interp(X[i], curves[i][0], curves[i][1]) for i in curves]
            u_all = np.zeros((model.nu, len(starts)))
            u_all[pos] = np.vstack([u, *q])
            u = u_all
        wwtp += (model.wwtp_x @ X + model.wwtp_u @ u) * dt
        X = model.A @ X + model.Bu @ u + (model.Bw @ rec.w[starts + j].T)
        over = np.maximum(X[:nt] - vmax, 0.0)
        spill += over
        X[:nt] = np.clip(X[:nt] - over, 0.0, None)
    return Replay(k, starts, X[:nt].T.copy(), spill.T.copy(), wwtp)


def tank_errors(rec: PlantRecord, rep: Replay) -> dict[str, np.ndarray]:
    """Per tank: bias and RMSE (m3) of the predicted volume at ``s + k`` against SWMM's."""
    err = rep.volume - rec.volume[rep.starts + rep.k]
    return {"bias": err.mean(axis=0), "rmse": np.sqrt((err**2).mean(axis=0))}


def model_inflow(model: LinearModel, rec: PlantRecord) -> np.ndarray:
    """(n, nt): each tank's inflow as the model routes it (w and the measured outflows of the
    tanks upstream through the delays), to set against the measured ``rec.inflow``."""
    full = all_driven(model)
    x = measured_states(model, rec)
    nt, dt = model.nt, model.dt
    nxt = (full.A @ x[:-1].T + full.Bu @ rec.outflow.T + full.Bw @ rec.w.T)[:nt]
    return np.asarray((nxt - x[:-1, :nt].T).T / dt + rec.outflow)


def fit_beta(records: Sequence[PlantRecord], network: Network, tank: str) -> float:
    """Least squares ``outflow = beta V`` of ``tank`` (through the origin) on ``records``."""
    i = network.tank_index[tank]
    v = np.concatenate([r.volume[: r.steps, i] for r in records])
    q = np.concatenate([r.outflow[:, i] for r in records])
    return float(v @ q / (v @ v))


def fit_beta_output(
    records: Sequence[PlantRecord], network: Network, tank: str, k: int = 12
) -> float:
    """``tank``'s beta that minimizes the RMSE of its volume ``k`` steps ahead from SWMM's
    measured states on ``records`` (output error; bounded search within 0.25-4 times the
    orifice's max outflow / max volume)."""
    from scipy.optimize import minimize_scalar

    i = network.tank_index[tank]
    base = network.tank(tank).max_flow / network.tank(tank).max_volume

    def cost(log_beta: float) -> float:
        model = build_model(variant(network, {tank: float(np.exp(log_beta))}))
        sq = [tank_errors(r, replay(model, r, k))["rmse"][i] ** 2 * r.steps for r in records]
        return float(sum(sq))

    res = minimize_scalar(
        cost,
        bounds=(math.log(base / 4), math.log(base * 4)),
        method="bounded",
        options={"xatol": 1e-3},
    )
    return float(np.exp(res.x))


def _routes(network: Network) -> dict[str, list[tuple[str, int]]]:
    """Per tank: its sources (``tank:NAME`` or ``w:NAME``) with their column in the record."""
    out: dict[str, list[tuple[str, int]]] = {t.name: [] for t in network.tanks}
    for j, t in enumerate(network.tanks):
        if t.downstream != "WWTP":
            out[t.downstream].append((f"tank:{t.name}", j))
    for j, w in enumerate(network.inflows):
        out[w.tank].append((f"w:{w.name}", j))
    return out


def _shift(x: np.ndarray, d: int) -> np.ndarray:
    return x if d == 0 else np.concatenate([np.full(d, x[0]), x[:-d]])


def _source(r: PlantRecord, key: str, col: int) -> np.ndarray:
    return r.outflow[:, col] if key.startswith("tank:") else r.w[:, col]


def _route_cost(
    records: Sequence[PlantRecord],
    tank: int,
    sources: list[tuple[str, int]],
    delays: Mapping[str, int],
    skip: int,
) -> float:
    """Squared error of the delayed sources' sum against the tank's measured inflow (the
    first ``skip`` steps, which would compare with padding, left out)."""
    total = 0.0
    for r in records:
        pred = sum(_shift(_source(r, key, col), delays[key]) for key, col in sources)
        total += float(((pred - r.inflow[:, tank])[skip:] ** 2).sum())
    return total


def fit_delays(
    records: Sequence[PlantRecord], network: Network, max_delay: int = 6, sweeps: int = 3
) -> dict[str, int]:
    """Delays (steps) of every route into a tank, ``tank:NAME`` / ``w:NAME`` -> steps, that make
    the sum of the delayed sources fit the tank's measured inflow best (least squares,
    coordinate descent from the description's delays)."""
    delays = {f"tank:{t.name}": t.delay for t in network.tanks if t.downstream != "WWTP"}
    delays |= {f"w:{w.name}": w.delay for w in network.inflows}
    found: dict[str, int] = {}
    for tank, sources in _routes(network).items():
        i = network.tank_index[tank]
        ds = {key: delays[key] for key, _ in sources}
        for _ in range(sweeps):
            for key, _col in sources:
                costs = [
                    _route_cost(records, i, sources, ds | {key: d}, max_delay)
                    for d in range(max_delay + 1)
                ]
                ds[key] = int(np.argmin(costs))
        found |= ds
    return found


def variant(
    network: Network,
    betas: Mapping[str, float] | None = None,
    delays: Mapping[str, int] | None = None,
) -> Network:
    """``network`` with identified passive betas (tank -> 1/s) and delays (as from
    :func:`fit_delays`); what is not named keeps its value."""
    betas, delays = betas or {}, delays or {}
    tanks = tuple(
        dataclasses.replace(
            t,
            model_beta=betas.get(t.name, t.model_beta),
            delay=delays.get(f"tank:{t.name}", t.delay),
        )
        for t in network.tanks
    )
    inflows = tuple(
        dataclasses.replace(w, delay=delays.get(f"w:{w.name}", w.delay)) for w in network.inflows
    )
    return dataclasses.replace(network, tanks=tanks, inflows=inflows)
