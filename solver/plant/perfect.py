"""The perfect forecast: the inflows w of an event as an uncontrolled SWMM run records them.

:func:`perfect_forecast` caches the recording on disk, keyed by everything it depends on
(:func:`forecast_key`); :func:`record_uncontrolled` is the recording itself, also used for the
run-off forecasts of :mod:`solver.plant.runoff`.
"""

from __future__ import annotations

import hashlib
import math
import os
import uuid
from pathlib import Path

import numpy as np

from solver.controllers import StaticController
from solver.forecast import InflowForecast
from solver.network import Inflow, Network
from solver.swmm import SimulationError, open_swmm, write_event_copy

#: Bump when the way the perfect forecast is computed changes (invalidates the cache).
FORECAST_VERSION = 1


def forecast_key(network: Network, event: str) -> str:
    """The cache key: the .inp contents, the event, the grid and the inflow definitions."""
    ev = network.event(event)
    h = hashlib.sha256()
    h.update(Path(network.inp_path).read_bytes())
    h.update(
        repr(
            (
                FORECAST_VERSION,
                ev.start.isoformat(),
                ev.end.isoformat(),
                sorted(ev.series.items()),
                network.dt,
                [
                    (w.name, w.links) if not w.subcatchments else (w.name, w.links, w.subcatchments)
                    for w in network.inflows
                ],
                sorted(t.orifice.name for t in network.controlled),
            )
        ).encode()
    )
    return h.hexdigest()[:16]


def cache_path(network: Network, event: str, workdir: Path) -> Path:
    """Where :func:`perfect_forecast` keeps the recording of ``event``."""
    key = forecast_key(network, event)
    return Path(workdir) / "cache" / f"perfect-{network.name}-{event}-{key}.npz"


def perfect_forecast(network: Network, event: str | None, workdir: Path) -> InflowForecast:
    """The inflows w of ``event`` as an uncontrolled SWMM run records them (all orifices open).

    Row k is the mean flow of step k, [k dt, (k+1) dt), of every ``network.inflows`` entry (sum
    of its links). The link flows are sampled at every SWMM routing step (variable, at most the
    ROUTING_STEP), integrated with the trapezoid rule, and the cumulative volume is evaluated at
    the step boundaries; the mean is that volume over the step length (the last step may be
    shorter). Cached as ``workdir/cache/perfect-<network>-<event>-<key>.npz``, the key covering
    the .inp contents, the event and the inflow definitions. ``event`` None: the network's
    default event.
    """
    event = network.event(event).name
    workdir = Path(workdir)
    cache = cache_path(network, event, workdir)
    names = tuple(w.name for w in network.inflows)
    meta = {"event": event, "kind": "perfect", "network": network.name}
    if cache.is_file():
        try:
            with np.load(cache) as data:
                mean = np.array(data["mean"], dtype=float)
                dt = float(data["dt"])
            if mean.shape[1] == len(names) and dt == network.dt:
                return InflowForecast(names, mean, np.zeros_like(mean), dt, 0.0, meta)
        except (OSError, KeyError, ValueError, IndexError):
            pass  # unreadable or stale: recompute and replace
    mean = _record_event(network, event, workdir)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(f"{cache.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp.npz")
    try:
        np.savez(tmp, mean=mean, dt=np.float64(network.dt))
        os.replace(tmp, cache)
    finally:
        tmp.unlink(missing_ok=True)
    return InflowForecast(names, mean, np.zeros_like(mean), network.dt, 0.0, meta)


def _record_event(network: Network, event: str, workdir: Path) -> np.ndarray:
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    inp = write_event_copy(
        network.inp_path, workdir / f"{event}-perfect-{tag}.inp", network.event(event)
    )
    try:
        return record_uncontrolled(network, inp)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)


def record_uncontrolled(
    network: Network, inp: Path, save_state: tuple[float, Path] | None = None
) -> np.ndarray:
    """Per-step mean inflows (steps, len(network.inflows)) of an uncontrolled run of ``inp``.

    All controlled orifices fully open (the static controller); the recording is the one
    :func:`perfect_forecast` documents. The .out is removed, the .rpt is left next to ``inp``.
    ``save_state`` (elapsed s, file): SWMM's hot start file saved after the first routing step
    that reaches that time (the next run-off starts from it).
    """
    links = sorted({link for w in network.inflows for link in w.links})
    subs = sorted({sc for w in network.inflows for sc in w.subcatchments})
    with open_swmm(inp) as run:
        idx = [run.index("LINK", name) for name in links]
        set_setting = run.setter()
        for name, s in StaticController(network).settings.items():
            set_setting(run.index("LINK", name), float(s))
        duration = run.duration
        read = run.reader(flows=idx, runoff=[run.index("SUBCATCH", name) for name in subs])
        # one sample per routing step (about 10^6 for a year at 30 s): kept in a numpy buffer
        # that doubles when full, 8 bytes a value instead of a Python float in a list
        buf = np.empty((4096, len(idx) + len(subs) + 1))
        buf[0, 0] = 0.0
        buf[0, 1:] = read()
        n = 1
        while (elapsed := run.routing_step()) is not None:
            if save_state is not None and elapsed >= save_state[0] - 1e-6:
                run.sim.save_hotstart(str(save_state[1]))
                save_state = None
            if n == buf.shape[0]:
                buf = np.concatenate([buf, np.empty_like(buf)])
            buf[n, 0] = elapsed
            buf[n, 1:] = read()
            n += 1
        # the last step (the one that reached the end) reports 0 instead of its time
        row = read()
        if duration > buf[n - 1, 0] + 1e-6:
            if n == buf.shape[0]:
                buf = np.concatenate([buf, np.empty((1, buf.shape[1]))])
            buf[n, 0] = duration
            buf[n, 1:] = row
            n += 1
    names = [*links, *(_runoff(sc) for sc in subs)]
    return _mean_inflows(network, names, buf[:n], duration)


def _runoff(subcatchment: str) -> str:
    """The column name of a subcatchment's run-off among the link flows."""
    return f"subcatchment {subcatchment}"


def _mean_inflows(
    network: Network, links: list[str], samples: np.ndarray, duration: float
) -> np.ndarray:
    """Per-step mean inflows from ``samples`` (time | flow of each of ``links``, then the
    run-off of the subcatchments)."""
    t = samples[:, 0].copy()
    if (np.diff(t) <= 0).any():
        raise SimulationError("SWMM's elapsed time did not increase while recording the forecast")
    q = samples[:, 1:]  # (samples, links)
    seg = 0.5 * (q[1:] + q[:-1]) * np.diff(t)[:, None]  # trapezoid volume per routing step
    cum = np.concatenate([np.zeros((1, q.shape[1])), np.cumsum(seg, axis=0)])
    steps = int(math.ceil(duration / network.dt - 1e-9))
    edges = np.minimum(np.arange(steps + 1) * network.dt, duration)
    vol = np.empty((len(edges), q.shape[1]))  # also for a network without inflows
    for j in range(q.shape[1]):
        vol[:, j] = np.interp(edges, t, cum[:, j])
    per_link = np.diff(vol, axis=0) / np.diff(edges)[:, None]  # mean flow per step and link
    col = {name: j for j, name in enumerate(links)}

    def cols(w: Inflow) -> list[int]:
        return [col[link] for link in w.links] + [col[_runoff(sc)] for sc in w.subcatchments]

    out = np.zeros((steps, len(network.inflows)))
    for i, w in enumerate(network.inflows):
        out[:, i] = per_link[:, cols(w)].sum(axis=1)
    return out
