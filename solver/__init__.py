"""The solver: the control problem, the SWMM loop and the studies, free of web and database code.

Its rooms, lowest first; each imports only the rooms before it, and code outside a room imports
only what the room's ``__init__`` exports (tests/test_layers.py holds both):

- :mod:`solver.swmm`: the engine and its files (.inp, the stepping adapter, the report file);
- :mod:`solver.network`: what a network is (description, outlets, curves, build, load, draft);
- :mod:`solver.forecast`: inflow forecasts as data and their alignment to a run;
- :mod:`solver.model`: the internal model and its uncertainty (chance, model error);
- :mod:`solver.qp`: the MPC / CC-MPC quadratic program, its back ends and its audit;
- :mod:`solver.controllers`: the controllers, their registry and the operational plan;
- :mod:`solver.uncertainty`: the forecast's error learned online and the controller steered by
  it, the realized inflows reconstructed from the levels;
- :mod:`solver.evaluation`: KPIs, accounting and the report tables;
- :mod:`solver.plant`: the closed loop, the twin, run parameters, traces, perfect forecasts,
  run-off;
- :mod:`solver.studies`: experiments, Monte Carlo, the paper's reproduction, calibration and
  identification, an event's floor, long series;
- :mod:`solver.formats`: the forecast and observation files (CSV, JSON, PI-XML, NetCDF), read
  and written.

This module imports none of them, so importing one room does not pull in the others.
"""

import os as _os

#: OpenBLAS's threads for every process that imports the solver before numpy, and for every
#: process it starts (they inherit the environment): the setting ``CCMPC_BLAS_THREADS``, default
#: 1 (also when empty); 0 leaves OpenBLAS its own default (one thread per core). An
#: ``OPENBLAS_NUM_THREADS`` already set wins. The solver's products are small: on 2 shared cores
#: a threaded one waits for its second thread whenever the other core is busy (a 96-tank
#: network's tail product: mean 3.1 ms against 0.13 ms on one thread); the closed loops measured
#: showed no difference beyond the noise, with identical traces (docs/benchmarks.md, "Issue 30,
#: the network's size").
BLAS_THREADS_SETTING = "CCMPC_BLAS_THREADS"


def _blas_threads() -> None:
    raw = _os.environ.get(BLAS_THREADS_SETTING, "").strip() or "1"  # empty: unset
    if not raw.isdigit():
        raise ValueError(
            f"{BLAS_THREADS_SETTING} must be a whole number >= 0 (0: OpenBLAS's own default), "
            f"got {raw!r}"
        )
    if int(raw) > 0:
        _os.environ.setdefault("OPENBLAS_NUM_THREADS", str(int(raw)))


_blas_threads()
