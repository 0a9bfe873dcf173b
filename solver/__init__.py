"""The solver: the control problem, the SWMM loop and the studies, free of web and database code.

Its rooms, lowest first; each imports only the rooms before it, and code outside a room imports
only what the room's ``__init__`` exports (tests/test_layers.py holds both):

- :mod:`solver.swmm`: the engine and its files (.inp, the stepping adapter, the report file);
- :mod:`solver.network`: what a network is (description, outlets, curves, build, load, draft);
- :mod:`solver.forecast`: inflow forecasts as data and their alignment to a run;
- :mod:`solver.model`: the internal model and its uncertainty (chance, model error);
- :mod:`solver.qp`: the MPC / CC-MPC quadratic program, its back ends and its audit;
- :mod:`solver.controllers`: the controllers, their registry and the operational plan;
- :mod:`solver.evaluation`: KPIs, accounting and the report tables;
- :mod:`solver.plant`: the closed loop, the twin, run parameters, traces, perfect forecasts,
  run-off;
- :mod:`solver.studies`: experiments, Monte Carlo, the paper's reproduction, calibration and
  identification, an event's floor, long series;
- :mod:`solver.formats`: the forecast and observation files (CSV, JSON, PI-XML, NetCDF), read
  and written.

This module imports none of them, so importing one room does not pull in the others.
"""
