"""Studies over closed-loop runs: the paper's experiment families and grids, where they run
(local processes, dask, in-process), their members and tables, Monte Carlo over the forecast
noise, ``reproduce`` with its figures, the model-error calibration and the identification of
the internal model, an event's floor and optimum (``limit``), long rain series; and the ``ccmpc``
commands that drive only solver code (:mod:`solver.studies.cli`), exported as ``<name>_cmd``
(``limit``, ``series`` and ``montecarlo`` are modules here), with the option types and checks
that the service's commands share.

Every name is imported from its module when first asked for: ``import solver.studies`` imports
none of them, so that ``simulate``, which needs no study, imports no executor, store or
multiprocessing.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from solver.studies.calibration import residuals, tail_std
    from solver.studies.cli.limit import limit as limit_cmd
    from solver.studies.cli.network import network_app
    from solver.studies.cli.options import (
        DEFAULTS,
        EventOpt,
        ExecutorOpt,
        FormulationOpt,
        HorizonOpt,
        NetworkOpt,
        SolverOpt,
        UncertaintyOpt,
        WorkdirOpt,
        WorkersOpt,
        check_output,
        dir_problem,
        fail,
        file_problem,
        open_workdir,
        validated,
    )
    from solver.studies.cli.research import events as events_cmd
    from solver.studies.cli.research import montecarlo as montecarlo_cmd
    from solver.studies.cli.research import reproduce as reproduce_cmd
    from solver.studies.cli.research import simulate as simulate_cmd
    from solver.studies.cli.research import sweep as sweep_cmd
    from solver.studies.cli.series import series as series_cmd
    from solver.studies.execute import (
        Executor,
        Serialized,
        dask_client,
        dask_executor,
        executor_for,
        process_executor,
        serial_executor,
    )
    from solver.studies.experiments import (
        ALL_FAMILIES,
        FAMILY_NAMES,
        Family,
        describe,
        distinct,
        families,
        family,
        grid,
        grid_family,
    )
    from solver.studies.figures import figure_tanks, figure_window, volumes_csv
    from solver.studies.limit import (
        ASSUMPTIONS,
        AllOpen,
        Floor,
        bucket_spill,
        distance,
        event_floor,
        event_optimum,
        floor_of,
    )
    from solver.studies.members import (
        FamilyResult,
        MemberResult,
        MemberStore,
        StoreError,
        family_report,
        run_families,
        run_members,
    )
    from solver.studies.montecarlo import (
        MIN_VOLUME,
        MonteCarloReport,
        TankViolations,
        monte_carlo,
        violations,
    )
    from solver.studies.paper import DEFAULT_EVENTS, findings, reproduce, results_markdown
    from solver.studies.series import PAPER_LIKE, Recipe, build_recipe, build_series

#: the modules of solver.studies and what each exports
_MODULES: dict[str, tuple[str, ...]] = {
    "calibration": ("residuals", "tail_std"),
    "execute": (
        "Executor",
        "Serialized",
        "dask_client",
        "dask_executor",
        "executor_for",
        "process_executor",
        "serial_executor",
    ),
    "experiments": (
        "ALL_FAMILIES",
        "FAMILY_NAMES",
        "Family",
        "describe",
        "distinct",
        "families",
        "family",
        "grid",
        "grid_family",
    ),
    "figures": ("figure_tanks", "figure_window", "volumes_csv"),
    "limit": (
        "ASSUMPTIONS",
        "AllOpen",
        "Floor",
        "bucket_spill",
        "distance",
        "event_floor",
        "event_optimum",
        "floor_of",
    ),
    "members": (
        "FamilyResult",
        "MemberResult",
        "MemberStore",
        "StoreError",
        "family_report",
        "run_families",
        "run_members",
    ),
    "montecarlo": ("MIN_VOLUME", "MonteCarloReport", "TankViolations", "monte_carlo", "violations"),
    "paper": ("DEFAULT_EVENTS", "findings", "reproduce", "results_markdown"),
    "series": ("PAPER_LIKE", "Recipe", "build_recipe", "build_series"),
    "cli.network": ("network_app",),
    "cli.options": (
        "DEFAULTS",
        "EventOpt",
        "ExecutorOpt",
        "FormulationOpt",
        "HorizonOpt",
        "NetworkOpt",
        "SolverOpt",
        "UncertaintyOpt",
        "WorkdirOpt",
        "WorkersOpt",
        "check_output",
        "dir_problem",
        "fail",
        "file_problem",
        "open_workdir",
        "validated",
    ),
}
#: the commands, exported as ``<name>_cmd``: name -> (module, the command's function)
_COMMANDS: dict[str, tuple[str, str]] = {
    "simulate_cmd": ("cli.research", "simulate"),
    "sweep_cmd": ("cli.research", "sweep"),
    "events_cmd": ("cli.research", "events"),
    "reproduce_cmd": ("cli.research", "reproduce"),
    "montecarlo_cmd": ("cli.research", "montecarlo"),
    "limit_cmd": ("cli.limit", "limit"),
    "series_cmd": ("cli.series", "series"),
}
#: every export -> (its module, its name there)
_EXPORTS = {name: (m, name) for m, names in _MODULES.items() for name in names} | _COMMANDS


def __getattr__(name: str) -> object:
    """The export ``name``, from its module (imported now if it was not)."""
    try:
        module, attribute = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), attribute)


__all__ = [
    "ALL_FAMILIES",
    "ASSUMPTIONS",
    "AllOpen",
    "DEFAULTS",
    "DEFAULT_EVENTS",
    "EventOpt",
    "Executor",
    "ExecutorOpt",
    "FAMILY_NAMES",
    "Family",
    "FamilyResult",
    "Floor",
    "FormulationOpt",
    "HorizonOpt",
    "MIN_VOLUME",
    "MemberResult",
    "MemberStore",
    "MonteCarloReport",
    "NetworkOpt",
    "PAPER_LIKE",
    "Recipe",
    "Serialized",
    "SolverOpt",
    "StoreError",
    "TankViolations",
    "UncertaintyOpt",
    "WorkdirOpt",
    "WorkersOpt",
    "bucket_spill",
    "build_recipe",
    "build_series",
    "check_output",
    "dask_client",
    "dask_executor",
    "describe",
    "dir_problem",
    "distance",
    "distinct",
    "event_floor",
    "event_optimum",
    "events_cmd",
    "executor_for",
    "fail",
    "families",
    "family",
    "family_report",
    "figure_tanks",
    "figure_window",
    "file_problem",
    "findings",
    "floor_of",
    "grid",
    "grid_family",
    "limit_cmd",
    "monte_carlo",
    "montecarlo_cmd",
    "network_app",
    "open_workdir",
    "process_executor",
    "reproduce",
    "reproduce_cmd",
    "residuals",
    "results_markdown",
    "run_families",
    "run_members",
    "serial_executor",
    "series_cmd",
    "simulate_cmd",
    "sweep_cmd",
    "tail_std",
    "validated",
    "violations",
    "volumes_csv",
]
