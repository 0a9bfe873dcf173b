"""Steering by the learned error model: a controller wrapped so that every step it learns from
the inflows that came and acts on the corrected forecast (``--uncertainty learned``).

Step k (time ``k dt``): the realized inflows of the step just ended (row k - 1) meet the
forecasts issued for that row at every lead time (rows of the windows of steps k - 1, k - 2,
...), the error model is updated (:class:`~solver.uncertainty.error_model.ErrorModel`), and the
window of step k is corrected (:meth:`ErrorModel.correct`) before the wrapped controller acts on
it. In a closed loop the realized inflows are known (``realized``: the actual inflow, the perfect
forecast); in operations they are reconstructed from the levels
(:mod:`solver.uncertainty.realized`) and given with :meth:`LearnedController.observe`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from solver.forecast import ForecastWindow, InflowForecast
from solver.model import truncated_quantile
from solver.uncertainty.error_model import ErrorModel, Learned, LearningSettings

if TYPE_CHECKING:
    from solver.controllers import Action, Controller


class ForecastLearner:
    """The error model with the windows issued, by step: :meth:`steer` corrects step k's
    window (and remembers it), :meth:`observe` pairs a realized row with the windows issued
    for it. ``horizon``: the lead times learned (the window's rows); ``quantile``: Q(gamma) of
    the chance constraints whose coverage is tracked (None: none)."""

    def __init__(
        self,
        names: tuple[str, ...] | list[str],
        horizon: int,
        settings: LearningSettings | None = None,
        quantile: float | None = None,
    ) -> None:
        self.names = tuple(names)
        self.horizon = int(horizon)
        self.settings = settings if settings is not None else LearningSettings()
        self.model = ErrorModel(self.names, self.horizon, self.settings)
        self.quantile = quantile
        self.reset()

    def reset(self) -> None:
        h, n = self.horizon, len(self.names)
        self.model.reset()
        # per step issued (ring by k mod H): the raw mean, the steered mean and quantile
        self._raw = np.full((h, h, n), np.nan)
        self._steered = np.full((h, h, n), np.nan)
        self._upper = np.full((h, h, n), np.nan)
        self._issued = np.full(h, -1, dtype=int)  # the step of each slot
        self.next_row = 0  # the next row whose realized inflows are due

    def observe(self, row: int, flows: np.ndarray) -> None:
        """The realized inflows (m3/s, in ``names`` order; NaN: unknown) of step ``row``:
        pairs them with the forecasts issued for it at every lead and updates the error
        model. Rows come in order; a row already observed is ignored, rows skipped are lost."""
        if row < self.next_row:
            return
        h = self.horizon
        leads = np.arange(h)
        k = row - leads
        slots = k % h
        mine = (k >= 0) & (self._issued[slots] == k)  # the windows issued for this row
        f = np.where(mine[:, None], self._raw[slots, leads], np.nan)
        g = np.where(mine[:, None], self._steered[slots, leads], np.nan)
        u = np.where(mine[:, None], self._upper[slots, leads], np.nan)
        y = np.asarray(flows, dtype=float)
        self.model.update(f, y, g, u if self.quantile is not None else None)
        self.next_row = row + 1

    def steer(self, k: int, forecast: ForecastWindow) -> ForecastWindow:
        """The window of step ``k`` corrected by what was learned (and remembered, to pair
        with the inflows that come)."""
        h = self.horizon
        mean = np.asarray(forecast.mean, dtype=float)
        std = np.asarray(forecast.std, dtype=float)
        new_mean, new_std = self.model.correct(mean, std)
        slot = k % h
        rows = min(h, mean.shape[0])
        self._raw[slot] = np.nan
        self._steered[slot] = np.nan
        self._upper[slot] = np.nan
        self._raw[slot, :rows] = mean[:rows]
        self._steered[slot, :rows] = new_mean[:rows]
        if self.quantile is not None:
            self._upper[slot, :rows] = new_mean[:rows] + self.quantile * new_std[:rows]
        self._issued[slot] = k
        return ForecastWindow(new_mean, new_std)

    def learned(self) -> Learned:
        return self.model.learned()


class LearnedController:
    """``inner`` (a controller reading a forecast window) steered by the learned forecast error.

    ``realized``: the realized inflows on the controller's grid (row k: the mean flow of step
    k), read by :meth:`act` for the rows already past; without it, :meth:`observe` gives them.
    ``gamma``: the confidence level whose quantile's coverage is tracked (default: the inner
    controller's ``settings.gamma`` if it is chance constrained)."""

    def __init__(
        self,
        inner: Controller,
        names: tuple[str, ...] | list[str],
        dt: float,
        settings: LearningSettings | None = None,
        *,
        realized: InflowForecast | None = None,
        gamma: float | None = None,
    ) -> None:
        self.inner = inner
        self.name = inner.name
        self.horizon = int(inner.horizon)
        self.names = tuple(names)
        self.dt = float(dt)
        self.realized = realized
        if realized is not None and tuple(realized.names) != self.names:
            raise ValueError(
                f"realized inflows {list(realized.names)} differ from {list(self.names)}"
            )
        inner_settings = getattr(inner, "settings", None)
        if (
            gamma is None
            and inner_settings is not None
            and getattr(inner_settings, "chance", False)
        ):
            gamma = float(inner_settings.gamma)
        quantile = truncated_quantile(gamma) if gamma is not None else None
        self.learner = ForecastLearner(self.names, self.horizon, settings, quantile)

    def reset(self, *args: Any, **kwargs: Any) -> None:
        """Reset the wrapped controller and forget what was learned."""
        self.inner.reset(*args, **kwargs)
        self.learner.reset()

    def __getattr__(self, name: str) -> Any:  # the wrapped controller's other attributes
        if name in ("inner", "learner"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow, **kw: Any) -> Action:
        k = int(round(t / self.dt))
        if self.realized is not None:
            last = min(k, self.realized.steps)
            for j in range(self.learner.next_row, last):
                self.learner.observe(j, self.realized.mean[j])
        window = self.learner.steer(k, forecast)
        return self.inner.act(volumes, t, window, **kw)

    def observe(self, row: int, flows: np.ndarray) -> None:
        self.learner.observe(row, flows)

    def learned(self) -> Learned:
        return self.learner.learned()
