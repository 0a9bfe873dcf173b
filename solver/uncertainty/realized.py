"""Realized inflows reconstructed from the observed volumes (operations, where no inflow is
measured): the internal model's mass balance run backwards.

For tank ``i`` over control step ``k`` (volumes ``V[k]``, ``V[k+1]`` measured, the outlets at
the settings applied over the step)::

    arrived_i[k] = (V_i[k+1] - V_i[k]) / dt + out_i[k] - sum_up out_up[k - d_up]

``out`` is each outlet's flow at its setting (passive outlets fully open), the mean of the
orifice equation at the depths at the start and the end of the step; ``d_up`` the delay from an
upstream tank (as in the internal model: what leaves tank ``up`` over step ``k`` arrives over
step ``k + d_up``). What arrived is the inflow of the tank's inflow point ``delay`` steps earlier,
so inflow ``w`` with delay ``d`` into tank ``i`` is known for row ``k - d`` at the end of step
``k``; a row is complete when every inflow has it.

The error of a reconstructed flow is that of the mass balance: the tank's identified model error
(``[[tanks]] model_error``, m3 per step, :mod:`solver.model.model_error`) over the step, and that
of the upstream tanks whose outflow it subtracts, independent: ``sigma = sqrt(e_i^2 +
sum_up e_up^2) / dt`` (m3/s). A tank at its maximum volume spills what the balance cannot see:
its rows are not reconstructed (NaN), nor are those of a tank with more than one inflow point
(the balance sees only their sum).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.network import Network

#: a tank this close to its maximum volume may be spilling (the balance does not see it)
FULL = 0.995


@dataclass(frozen=True)
class RealizedRow:
    """The realized inflows of one control step (row), m3/s, in ``network.inflows`` order."""

    row: int
    flows: np.ndarray  # (n,) NaN where the balance cannot tell (a full tank)
    std: np.ndarray  # (n,) the estimated error of each, m3/s


class InflowReconstruction:
    """The realized inflows of every step from the volumes and the settings applied
    (:meth:`add`, one step at a time in order)."""

    def __init__(self, network: Network) -> None:
        self.network = network
        self.dt = float(network.dt)
        tanks = network.tanks
        self._idx = network.tank_index
        self._upstream: list[list[tuple[int, int]]] = [[] for _ in tanks]  # (tank, delay)
        for j, t in enumerate(tanks):
            if t.downstream != "WWTP":
                self._upstream[self._idx[t.downstream]].append((j, int(t.delay)))
        per_tank: dict[str, int] = {}
        for w in network.inflows:
            per_tank[w.tank] = per_tank.get(w.tank, 0) + 1
        self._inflows = [(self._idx[w.tank], int(w.delay)) for w in network.inflows]
        self._shared = [per_tank[w.tank] > 1 for w in network.inflows]
        self.lag = max((d for _, d in self._inflows), default=0)
        err = np.array([float(t.model_error or 0.0) for t in tanks])
        self._tank_std = np.array(
            [
                np.sqrt(err[i] ** 2 + sum(err[j] ** 2 for j, _ in self._upstream[i])) / self.dt
                for i in range(len(tanks))
            ]
        )
        self.reset()

    def reset(self) -> None:
        self._out: dict[int, np.ndarray] = {}  # step -> outflow per tank
        self._arrived: dict[int, np.ndarray] = {}  # step -> what arrived per tank (NaN: full)
        self._next = 0

    def outflows(self, v0: np.ndarray, v1: np.ndarray, settings: dict[str, float]) -> np.ndarray:
        """Each tank's outflow over a step from ``v0`` to ``v1`` at ``settings`` (the controlled
        outlets; one not named counts as fully open), m3/s."""
        out = np.zeros(len(self.network.tanks))
        for i, t in enumerate(self.network.tanks):
            s = float(settings.get(t.orifice.name, 1.0)) if t.controlled else 1.0
            q0 = t.orifice.flow(s, t.depth(max(float(v0[i]), 0.0)))
            q1 = t.orifice.flow(s, t.depth(max(float(v1[i]), 0.0)))
            out[i] = 0.5 * (q0 + q1)
        return out

    def add(
        self, k: int, v0: np.ndarray, v1: np.ndarray, settings: dict[str, float]
    ) -> RealizedRow | None:
        """Step ``k`` went from volumes ``v0`` to ``v1`` (m3, network order) at ``settings``.
        Returns the row completed by it (``k - lag``), or None (none yet, or a step missed:
        the steps must come in order from 0, or after :meth:`reset`, from any step on)."""
        if self._out and k != self._next:
            raise ValueError(f"reconstruction: step {k} after step {self._next - 1}")
        v0 = np.asarray(v0, dtype=float)
        v1 = np.asarray(v1, dtype=float)
        out = self.outflows(v0, v1, settings)
        self._out[k] = out
        arrived = (v1 - v0) / self.dt + out
        for i, ups in enumerate(self._upstream):
            for j, d in ups:
                past = self._out.get(k - d)
                arrived[i] = np.nan if past is None else arrived[i] - past[j]
        full = np.array(
            [float(v1[i]) >= FULL * t.max_volume for i, t in enumerate(self.network.tanks)]
        )
        arrived[full] = np.nan
        self._arrived[k] = arrived
        self._next = k + 1
        keep = max((d for ups in self._upstream for _, d in ups), default=0) + self.lag + 1
        for old in [s for s in self._out if s < k - keep]:
            del self._out[old]
            self._arrived.pop(old, None)
        row = k - self.lag
        flows = np.full(len(self._inflows), np.nan)
        std = np.full(len(self._inflows), np.nan)
        for n, (i, d) in enumerate(self._inflows):
            got = self._arrived.get(row + d)
            if got is None or self._shared[n]:
                continue
            flows[n] = got[i]
            std[n] = self._tank_std[i]
        if row < 0 or np.isnan(flows).all():
            return None
        return RealizedRow(row, flows, std)
