"""Studies over closed-loop runs: the paper's experiment families and grids, where they run
(local processes, dask, in-process), their members and tables, Monte Carlo over the forecast
noise, ``reproduce`` with its figures, the model-error calibration and the identification of
the internal model, an event's floor and optimum (``limit``), long rain series.
"""

from solver.studies.calibration import residuals, tail_std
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

__all__ = [
    "ALL_FAMILIES",
    "ASSUMPTIONS",
    "AllOpen",
    "DEFAULT_EVENTS",
    "Executor",
    "FAMILY_NAMES",
    "Family",
    "FamilyResult",
    "Floor",
    "MIN_VOLUME",
    "MemberResult",
    "MemberStore",
    "MonteCarloReport",
    "PAPER_LIKE",
    "Recipe",
    "Serialized",
    "StoreError",
    "TankViolations",
    "bucket_spill",
    "build_recipe",
    "build_series",
    "dask_client",
    "dask_executor",
    "describe",
    "distance",
    "distinct",
    "event_floor",
    "event_optimum",
    "executor_for",
    "families",
    "family",
    "family_report",
    "figure_tanks",
    "figure_window",
    "findings",
    "floor_of",
    "grid",
    "grid_family",
    "monte_carlo",
    "process_executor",
    "reproduce",
    "residuals",
    "results_markdown",
    "run_families",
    "run_members",
    "serial_executor",
    "tail_std",
    "violations",
    "volumes_csv",
]
