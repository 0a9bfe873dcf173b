"""The plant: SWMM closed loop with a controller (``run``, ``SimulationResult``), the digital
twin stepped from outside, every run parameter with its default and bounds (``RunParams``),
the trace-name contract, perfect forecasts and rain to inflow through SWMM's run-off.
"""

from solver.plant.params import (
    Bound,
    Gamma,
    Horizon,
    Must,
    Offset,
    ParamError,
    RunParams,
    Scale,
    Seed,
    forecast_for,
    rules,
)
from solver.plant.perfect import perfect_forecast, record_uncontrolled
from solver.plant.runoff import (
    DEFAULT_START,
    InitialState,
    RainForecast,
    rain_to_inflow,
    write_rain_copy,
)
from solver.plant.simulation import (
    Progress,
    SimulationResult,
    closed_loop,
    json_safe,
    run,
    shared_network,
)
from solver.plant.twin import Plant, Reading, safe_settings

__all__ = [
    "Bound",
    "DEFAULT_START",
    "Gamma",
    "Horizon",
    "InitialState",
    "Must",
    "Offset",
    "ParamError",
    "Plant",
    "Progress",
    "RainForecast",
    "Reading",
    "RunParams",
    "Scale",
    "Seed",
    "SimulationResult",
    "closed_loop",
    "forecast_for",
    "json_safe",
    "perfect_forecast",
    "rain_to_inflow",
    "record_uncontrolled",
    "rules",
    "run",
    "safe_settings",
    "shared_network",
    "write_rain_copy",
]
