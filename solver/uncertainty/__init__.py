"""The forecast's error learned online and steered by (issue 29, ``--uncertainty learned``):
the error model per inflow and lead time (:mod:`~solver.uncertainty.error_model`) and the
controller that steers by it (:mod:`~solver.uncertainty.steering`). ``paper`` (the default)
is the paper's forecast model as given: the controller is not wrapped."""

from solver.uncertainty.error_model import MEMORIES, ErrorModel, Learned, LearningSettings
from solver.uncertainty.steering import UNCERTAINTIES, LearnedController, check_uncertainty

__all__ = [
    "MEMORIES",
    "UNCERTAINTIES",
    "ErrorModel",
    "Learned",
    "LearnedController",
    "LearningSettings",
    "check_uncertainty",
]
