"""The SWMM adapter: one open pyswmm simulation and the toolkit calls the closed loop needs.

:func:`open_swmm` opens a model as a context (report next to the .inp, binary output removed);
the :class:`Swmm` it yields looks object indices up once (:meth:`Swmm.index`) and reads and
writes by index. Per-step reads and writes go through ``swmm.toolkit.solver`` (what pyswmm's
Node/Link objects call): pyswmm's properties look the index up by name on every access, which
costs about 2 us per value, and the node statistics (the flooded volume) are only offered by
pyswmm as a dictionary built on each call.

Every value read is converted to SI by the model's :class:`~solver.swmm.units.ModelUnits`
(``Swmm.units``: SWMM answers in the model's own units, ft3 and cfs for a CFS model); what is
written, a link's setting (an orifice's or weir's opening, a pump's speed), has no unit.

A failure of SWMM itself leaves the context as :class:`SimulationError` carrying SWMM's message
and the errors it wrote to the report. Inside, toolkit failures travel as :class:`SwmmFailure`,
kept apart from errors raised by controllers.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from solver.swmm.units import ModelUnits

Kind = Literal["NODE", "LINK", "SUBCATCH"]
Reader = Callable[[], list[float]]


class SimulationError(RuntimeError):
    """SWMM could not run a model; the message carries SWMM's own error text."""


class SwmmFailure(Exception):
    """A pyswmm/SWMM call failed; its ``__cause__`` is pyswmm's exception."""


def toolkit() -> ModuleType:
    """``swmm.toolkit.solver``, imported on first use."""
    from swmm.toolkit import solver

    return solver


def _object_type(kind: Kind) -> int:
    from pyswmm.toolkitapi import ObjectType

    return int(ObjectType[kind].value)


@dataclass
class Swmm:
    """An open, started SWMM run of ``inp`` (only one per process: pyswmm's rule)."""

    sim: Any  # pyswmm.Simulation
    inp: Path
    units: ModelUnits  # the model's: every value read is converted to SI by them

    @property
    def rpt(self) -> Path:
        return self.inp.with_suffix(".rpt")

    @property
    def duration(self) -> float:
        """Simulated seconds from the start to the end date of the model."""
        return float((self.sim.end_time - self.sim.start_time).total_seconds())

    def set_step(self, dt: float) -> None:
        """The simulated seconds :func:`advance` moves on (whole seconds, as pyswmm takes)."""
        self.sim.step_advance(int(dt))

    def index(self, kind: Kind, name: str) -> int:
        """The toolkit index of node, link or subcatchment ``name``."""
        try:
            return int(toolkit().project_get_index(_object_type(kind), name))
        except Exception as exc:
            raise SimulationError(f"{kind.lower()} {name!r} not found in the SWMM model") from exc

    def node_names(self) -> list[str]:
        """Every node of the model, in toolkit order."""
        tk, kind = toolkit(), _object_type("NODE")
        return [tk.project_get_id(kind, i) for i in range(tk.project_get_count(kind))]

    def single_outlet(self, link: int, node: int) -> bool:
        """True when ``link`` is the only link that leaves ``node``."""
        tk = toolkit()
        count = tk.project_get_count(_object_type("LINK"))
        leaving = [i for i in range(count) if tk.link_get_connections(i)[0] == node]
        return leaving == [link]

    def reader(
        self,
        volumes: Sequence[int] = (),
        flows: Sequence[int] = (),
        inflows: Sequence[int] = (),
        flooded: Sequence[int] = (),
        runoff: Sequence[int] = (),
    ) -> Reader:
        """A function returning, in this order, the current volume (m3) of the ``volumes``
        nodes, the flow (m3/s) of the ``flows`` links, the run-off (m3/s) of the ``runoff``
        subcatchments, the cumulative inflow volume (m3) of the ``inflows`` nodes and the
        cumulative flooded volume (m3) of the ``flooded`` nodes (of an outfall: its cumulative
        inflow, the volume an overflow weir spilled to that receiving water)."""
        from pyswmm.toolkitapi import LinkResults, NodeResults, SubcResults

        tk = toolkit()
        get_node, get_link = tk.node_get_result, tk.link_get_result
        node_stats, total_inflow = tk.node_get_stats, tk.node_get_total_inflow
        vol, flow = NodeResults.newVolume.value, LinkResults.newFlow.value
        probes = [(get_node, i, vol) for i in volumes] + [(get_link, i, flow) for i in flows]
        probes += [(tk.subcatch_get_result, i, SubcResults.newRunoff.value) for i in runoff]
        inflow_idx, flooded_idx = list(inflows), list(flooded)
        outfalls = {i for i in flooded_idx if self._is_outfall(i)}

        def read() -> list[float]:
            row = [f(i, what) for f, i, what in probes]
            row += [total_inflow(i) for i in inflow_idx]
            row += [
                total_inflow(i) if i in outfalls else node_stats(i).volFlooded for i in flooded_idx
            ]
            return row

        if self.units.identity:
            return read
        fv, fq = self.units.factor("volume"), self.units.factor("flow")
        scale = [fv] * len(volumes) + [fq] * (len(flows) + len(runoff))
        scale += [fv] * (len(inflow_idx) + len(flooded_idx))

        def read_si() -> list[float]:
            return [x * f for x, f in zip(read(), scale, strict=True)]

        return read_si

    def depth_reader(self, nodes: Sequence[int]) -> Reader:
        """A function returning the current depth (m) of the ``nodes``."""
        from pyswmm.toolkitapi import NodeResults

        get, depth, f = toolkit().node_get_result, NodeResults.newDepth.value, self.units
        idx = list(nodes)

        def read() -> list[float]:
            return [f.to_si(float(get(i, depth)), "length") for i in idx]

        return read

    def rain_reader(self, gauges: Sequence[str]) -> Reader:
        """A function returning the current rain intensity (mm/h) of the rain ``gauges``."""
        from pyswmm.toolkitapi import ObjectType
        from swmm.toolkit.shared_enum import RainResult

        tk, total, f = toolkit(), RainResult.TOTAL, self.units
        idx = []
        for g in gauges:
            try:
                idx.append(int(tk.project_get_index(int(ObjectType.GAGE.value), g)))
            except Exception as exc:
                raise SimulationError(f"rain gauge {g!r} not found in the SWMM model") from exc

        def read() -> list[float]:
            return [f.to_si(float(tk.raingage_get_precipitation(i, total)), "rain") for i in idx]

        return read

    def setter(self) -> Callable[[int, float], None]:
        """``set(link, setting)``: the target setting of a link (an orifice's opening)."""
        set_setting: Callable[[int, float], None] = toolkit().link_set_target_setting
        return set_setting

    def total_inflow(self, node: int) -> float:
        """The cumulative inflow volume (m3) of ``node`` so far."""
        return self.units.to_si(float(toolkit().node_get_total_inflow(node)), "volume")

    def _is_outfall(self, node: int) -> bool:
        from pyswmm.toolkitapi import NodeType

        kind = toolkit().node_get_type(node)  # an enum of swmm.toolkit's
        return bool(getattr(kind, "value", kind) == NodeType.outfall.value)

    def flooding(self, structures: Sequence[str] = ()) -> dict[str, float]:
        """The cumulative flooded volume (m3) of every node so far; of an outfall among the
        overflow ``structures``, its cumulative inflow (what an overflow weir spilled to it)."""
        tk = toolkit()
        out = {}
        for i, name in enumerate(self.node_names()):
            spill = name in structures and self._is_outfall(i)
            vol = tk.node_get_total_inflow(i) if spill else tk.node_get_stats(i).volFlooded
            out[name] = self.units.to_si(vol, "volume")
        return out

    def outfalls(self, names: Sequence[str]) -> set[str]:
        """Those of ``names`` that are outfalls (their volume is inflow, which SWMM's
        continuity counts as external outflow, not as flooding)."""
        return {n for i, n in enumerate(self.node_names()) if n in names and self._is_outfall(i)}

    def routing_step(self) -> float | None:
        """One SWMM routing step; the elapsed time (s) after it, None at the end.

        pyswmm's own iteration does not expose the elapsed time with sub-second precision.
        """
        try:
            days = toolkit().swmm_step()
        except Exception as exc:
            raise SwmmFailure(exc) from exc
        return None if days <= 0.0 else float(days) * 86400.0


def advance(run: Swmm) -> bool:
    """Advance ``run`` by its step (:meth:`Swmm.set_step`); False once SWMM reached the end."""
    try:
        next(run.sim)
    except StopIteration:
        return False
    except Exception as exc:
        raise SwmmFailure(exc) from exc
    return True


@contextlib.contextmanager
def open_swmm(inp: Path) -> Iterator[Swmm]:
    """An open, started SWMM run of ``inp`` (report and binary output next to it).

    Failures of SWMM itself leave as :class:`SimulationError` with SWMM's message and the errors
    it wrote to the report; the binary output file is removed in any case.
    """
    from pyswmm import Simulation

    inp = Path(inp)
    rpt, out = inp.with_suffix(".rpt"), inp.with_suffix(".out")
    if not inp.is_file():
        raise SimulationError(f"SWMM input file not found: {inp}")
    try:
        try:
            sim = Simulation(str(inp), str(rpt), str(out))
        except Exception as exc:  # pyswmm raises a bare Exception carrying SWMM's error text
            raise SwmmFailure(exc) from exc
        with sim:
            try:
                sim.start()
            except Exception as exc:
                raise SwmmFailure(exc) from exc
            yield Swmm(sim, inp, ModelUnits(str(sim.flow_units).upper()))
    except SwmmFailure as failure:
        raise report_error(inp, rpt, failure.__cause__) from failure.__cause__
    finally:
        out.unlink(missing_ok=True)


def report_error(inp: Path, rpt: Path, exc: BaseException | None) -> SimulationError:
    """A :class:`SimulationError` with ``exc``'s message and the ERROR lines of ``rpt``."""
    msg = " ".join(str(exc).split()) if exc is not None else "unknown error"
    details: list[str] = []
    if rpt.is_file():
        text = rpt.read_text(encoding="utf-8", errors="replace")
        details = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("ERROR")]
    more = "".join(f"\n  {d}" for d in details if d not in msg)
    return SimulationError(f"SWMM failed on {inp}: {msg}{more}")
