"""The controller's internal model and its uncertainty: the linear model (linear reservoirs and
delay cascades) and its stacked prediction over a horizon, the truncated-normal quantile of the
chance constraints, and the model error of their upper limits.
"""

from solver.model.chance import check_gamma, truncated_quantile
from solver.model.linear import (
    LinearModel,
    Prediction,
    build_model,
    predict_std,
    stacked,
    tank_variance_maps,
)
from solver.model.model_error import model_error_std, model_error_variance

__all__ = [
    "LinearModel",
    "Prediction",
    "build_model",
    "check_gamma",
    "model_error_std",
    "model_error_variance",
    "predict_std",
    "stacked",
    "tank_variance_maps",
    "truncated_quantile",
]
