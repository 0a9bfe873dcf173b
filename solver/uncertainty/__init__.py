"""The forecast's error learned online and steered by (issue 29, ``--uncertainty learned``):
the error model per inflow and lead time (:mod:`~solver.uncertainty.error_model`) and the
controller that steers by it (:mod:`~solver.uncertainty.steering`), and the realized inflows
reconstructed from the levels where none is measured (:mod:`~solver.uncertainty.realized`).
``paper`` (the default) is the paper's forecast model as given: the controller is not wrapped.

Every name is imported from its module when first asked for: a static run checks
``UNCERTAINTIES`` without importing the steering (it brings the internal model and scipy)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from solver.uncertainty.error_model import MEMORIES, ErrorModel, Learned, LearningSettings
    from solver.uncertainty.realized import InflowReconstruction, RealizedRow
    from solver.uncertainty.steering import ForecastLearner, LearnedController
    from solver.uncertainty.vocabulary import UNCERTAINTIES, check_uncertainty

#: export -> the module that defines it
_EXPORTS = {
    "MEMORIES": "error_model",
    "ErrorModel": "error_model",
    "Learned": "error_model",
    "LearningSettings": "error_model",
    "InflowReconstruction": "realized",
    "RealizedRow": "realized",
    "UNCERTAINTIES": "vocabulary",
    "ForecastLearner": "steering",
    "LearnedController": "steering",
    "check_uncertainty": "vocabulary",
}


def __getattr__(name: str) -> object:
    """The export ``name``, from its module (imported now if it was not)."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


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
