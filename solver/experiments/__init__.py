"""Experiments over closed-loop runs: the paper's families and grids, running them, Monte Carlo.

- :mod:`.families`: which runs make up an experiment (the paper's families, generic grids);
- :mod:`.execute`: where runs are executed (local processes, a dask cluster, in-process);
- :mod:`.members`: running members and families, their results and tables;
- :mod:`.montecarlo`: seeded realizations of the forecast noise;
- :mod:`.reproduce`: the paper's four families on the shipped events, with the findings.

The submodules are imported by name (``from solver.experiments.members import run_members``);
this package imports none of them, so importing one does not pull in the others.
"""
