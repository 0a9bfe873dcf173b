"""The forecast's error learned online and steered by (issue 29, ``--uncertainty learned``):
the error model per inflow and lead time (:mod:`~solver.uncertainty.error_model`) and the
controller that steers by it (:mod:`~solver.uncertainty.steering`), and the realized inflows
reconstructed from the levels where none is measured (:mod:`~solver.uncertainty.realized`).
``paper`` (the default) is the paper's forecast model as given: the controller is not wrapped."""

from solver.uncertainty.error_model import MEMORIES, ErrorModel, Learned, LearningSettings
from solver.uncertainty.realized import InflowReconstruction, RealizedRow
from solver.uncertainty.steering import (
    UNCERTAINTIES,
    ForecastLearner,
    LearnedController,
    check_uncertainty,
)

__all__ = [
    "MEMORIES",
    "UNCERTAINTIES",
    "ErrorModel",
    "ForecastLearner",
    "InflowReconstruction",
    "Learned",
    "LearnedController",
    "LearningSettings",
    "RealizedRow",
    "check_uncertainty",
]
