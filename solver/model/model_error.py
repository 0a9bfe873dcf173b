"""The model error of the chance constraints: each tank's identified sigma and its variance
propagated over the horizon.

The paper's sigma (eq. 50) treats the internal model as exact; against SWMM it is not. Each tank
has a model-error standard deviation ``e_i`` (m3 per step, the description's ``[[tanks]]
model_error``, identified by :mod:`solver.studies.calibration`). In the QP it enters as
independent process noise on each tank's volume at every step, propagated by the model:
``Var_e V[k+1] = sum_{m<=k} (A^m E)^2 e^2`` (E: the tank columns). It widens only the upper
limits (11)/(26); the lower ones (10)/(29) keep the paper's sigma.
"""

from __future__ import annotations

import numpy as np

from solver.model.linear import LinearModel
from solver.network import Network


def model_error_std(network: Network) -> np.ndarray:
    """The identified ``e_i`` of ``network``'s tanks (m3, the description's ``[[tanks]]
    model_error``; zeros where none is identified)."""
    return np.array([float(t.model_error or 0.0) for t in network.tanks])


def model_error_variance(model: LinearModel, horizon: int, std: np.ndarray) -> np.ndarray:
    """``Var_e`` of V[k+1] for k = 0..horizon-1, stacked like ``MPCProblem.tank_std`` (N*nt,),
    m3^2: process noise of variance ``std**2`` on every tank volume at every step."""
    nt = model.nt
    std = np.asarray(std, dtype=float)
    if std.shape != (nt,):
        raise ValueError(f"model error: one standard deviation per tank ({nt}), got {std.shape}")
    if np.any(~np.isfinite(std)) or np.any(std < 0.0):
        raise ValueError("model error: standard deviations must be finite and >= 0")
    power = np.eye(model.nx)[:, :nt]  # A^m E
    acc = np.zeros(nt)
    out = np.zeros((horizon, nt))
    for k in range(horizon):
        acc = acc + (power[:nt] ** 2) @ (std**2)
        out[k] = acc
        power = model.A @ power
    return out.reshape(-1)
