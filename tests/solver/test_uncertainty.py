"""The forecast error model learned online (solver/uncertainty): on constructed series with a
known bias and spread it recovers them; dry weather divides by nothing; nothing is used before
the minimum of evidence; the steering wrapper pairs each realized row with the forecasts issued
for it; in a closed loop a biased forecast's learned correction lowers the CSO the bias costs;
the inflows reconstructed from the volumes meet the twin's truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver.controllers import Action
from solver.forecast import ForecastWindow, InflowForecast
from solver.network import Network
from solver.plant import ParamError, Plant, RunParams, perfect_forecast, run
from solver.uncertainty import (
    ErrorModel,
    InflowReconstruction,
    LearnedController,
    LearningSettings,
    RealizedRow,
)

NAMES = ("w1", "w2")


def _storm_series(rng: np.random.Generator, steps: int) -> np.ndarray:
    """Realized flows (steps, 2): a dry-weather base of 0.01-0.03 m3/s and storms up to ~1."""
    t = np.arange(steps)
    base = np.stack([0.02 + 0.01 * np.sin(t / 40.0), 0.015 + 0.005 * np.cos(t / 30.0)], axis=1)
    storm = np.zeros((steps, 2))
    for start in range(20, steps, 150):
        peak = rng.uniform(0.3, 1.2, size=2)
        shape = np.exp(-0.5 * ((t - start - 25) / 10.0) ** 2)
        storm += shape[:, None] * peak[None, :]
    return base + storm


def _feed(model: ErrorModel, y: np.ndarray, f: np.ndarray, steered: np.ndarray) -> None:
    h = model.horizon
    for j in range(y.shape[0]):
        model.update(np.repeat(f[j][None, :], h, axis=0), y[j], np.repeat(steered[j][None], h, 0))


@pytest.mark.parametrize("memory", ["forgetting", "window"])
def test_recovers_a_known_bias_and_spread(memory: str) -> None:
    rng = np.random.default_rng(7)
    y = _storm_series(rng, 900)
    a_true, b_true, r_true = np.array([0.8, 1.2]), np.array([0.02, -0.005]), 0.1
    noise = rng.standard_normal(y.shape)
    # f = a y + b + e, e of deviation a r y: the correction (f - b) / a errs by r y
    f = a_true * y + b_true + a_true * r_true * y * noise
    settings = LearningSettings(memory=memory, forgetting=0.999, window=600)
    model = ErrorModel(NAMES, 3, settings)
    _feed(model, y, f, (f - b_true) / a_true)
    lr = model.learned()
    assert lr.used.all() and lr.spread_used.all()
    np.testing.assert_allclose(lr.scale, np.broadcast_to(a_true, (3, 2)), rtol=0.03)
    np.testing.assert_allclose(lr.offset, np.broadcast_to(b_true, (3, 2)), atol=0.004)
    np.testing.assert_allclose(lr.spread, r_true, rtol=0.15)
    mean, std = model.correct(f[-3:], np.zeros((3, 2)))
    np.testing.assert_allclose(mean, np.maximum((f[-3:] - lr.offset) / lr.scale, 0.0))
    np.testing.assert_allclose(std, lr.spread * mean)


def test_an_unbiased_forecast_learns_no_bias() -> None:
    rng = np.random.default_rng(3)
    y = _storm_series(rng, 600)
    model = ErrorModel(NAMES, 2, LearningSettings())
    _feed(model, y, y, y)
    lr = model.learned()
    np.testing.assert_allclose(lr.scale, 1.0, atol=1e-9)
    np.testing.assert_allclose(lr.offset, 0.0, atol=1e-9)
    np.testing.assert_allclose(lr.spread, 0.0, atol=1e-9)
    mean, _ = model.correct(y[:2], np.zeros((2, 2)))
    np.testing.assert_allclose(mean, y[:2], atol=1e-9)


def test_dry_weather_takes_the_bias_as_an_offset_and_divides_by_nothing() -> None:
    model = ErrorModel(NAMES, 2, LearningSettings())
    for _ in range(200):  # constant dry flows (one of them zero) and a forecast 0.1 too high
        y = np.array([0.01, 0.0])
        model.update(np.full((2, 2), 0.0) + (y + 0.1), y)
    lr = model.learned()
    for a in (lr.scale, lr.offset, lr.spread):
        assert np.isfinite(a).all()
    np.testing.assert_allclose(lr.scale, 1.0, atol=1e-3)
    np.testing.assert_allclose(lr.offset, 0.1, atol=1e-3)
    assert not lr.spread_used.any()  # no wet pair: the spread is not used
    assert np.isnan(lr.coverage).all()
    mean, std = model.correct(np.full((2, 2), 0.11), np.full((2, 2), 0.5))
    np.testing.assert_allclose(mean, [[0.01, 0.01]] * 2, atol=1e-3)
    np.testing.assert_array_equal(std, 0.5)  # the paper's deviation until wet evidence


def _coverage(bias: float, spread: float, steps: int = 2000, h: int = 4) -> np.ndarray:
    """The coverage (h, 2) a ForecastLearner reports for forecasts whose errors are seeded
    N(0, s_l) by lead l (s_l = 0.02 (l + 1) m3/s), issued with the mean ``bias`` s_l below the
    expected and the deviation ``spread`` s_l, at gamma 0.9. Its minimum of evidence is never
    reached, so every window is steered as issued (the quantile mean + Q(gamma) std). Every
    third row is dry weather (below the wet floor outside the storms): it must not count."""
    from solver.model import truncated_quantile
    from solver.uncertainty import ForecastLearner

    rng = np.random.default_rng(11)
    t = np.arange(steps + h)
    y = _storm_series(rng, steps + h) + np.where(t % 3 == 0, 0.0, 0.1)[:, None]
    s = 0.02 * (np.arange(h) + 1.0)[:, None] * np.ones((1, 2))
    settings = LearningSettings(min_pairs=1e12, forgetting=1.0)
    learner = ForecastLearner(NAMES, h, settings, quantile=truncated_quantile(0.9))
    for k in range(steps):
        if k > 0:
            learner.observe(k - 1, y[k - 1])
        # y = mean + s z for the forecast's row k + l: the mean is y - s z, less the bias
        mean = y[k : k + h] - s * rng.standard_normal((h, 2)) - bias * s
        window = learner.steer(k, ForecastWindow(mean, spread * s))
        np.testing.assert_array_equal(window.mean, mean)  # steered as issued
    lr = learner.learned()
    wet = (y[: steps - 1] > settings.flow_floor).sum(axis=0)  # the pairs at lead 0
    np.testing.assert_array_equal(lr.wet[0], wet)
    assert (wet > 1400).all() and (wet < steps - 300).all()  # 400 dry pairs or more
    return lr.coverage


def test_the_coverage_of_the_gamma_quantile_is_gamma_for_well_spread_errors() -> None:
    """Normally distributed errors with the deviation the forecast states: the share of wet
    pairs under the steered gamma-quantile is near gamma at every lead (Q(0.9) of N(0, 1)
    truncated at 3 covers 0.8988; 1,400 pairs a cell or more: a binomial deviation of 0.008). An
    under-spread forecast (a third of the deviation) covers about Phi(Q / 3) = 0.66, one biased
    low by a deviation Phi(Q - 1) = 0.61: both clearly short of it."""
    from scipy.special import ndtr

    from solver.model import truncated_quantile

    q = truncated_quantile(0.9)
    right = _coverage(0.0, 1.0)
    assert np.all(np.abs(right - 0.9) < 0.035), right
    assert np.all(np.abs(right - ndtr(q)) < 0.035), right
    under = _coverage(0.0, 1.0 / 3.0)
    assert np.all(np.abs(under - ndtr(q / 3.0)) < 0.035) and np.all(under < 0.75), under
    biased = _coverage(1.0, 1.0)
    assert np.all(np.abs(biased - ndtr(q - 1.0)) < 0.035) and np.all(biased < 0.75), biased


def test_nothing_is_used_before_the_minimum_of_evidence() -> None:
    model = ErrorModel(NAMES, 4, LearningSettings(min_pairs=6.0, forgetting=1.0))
    f = np.full((4, 2), np.nan)
    f[0] = [0.5, 0.5]  # one lead's pair per step
    mean, std = np.full((4, 2), 0.5), np.full((4, 2), 0.05)
    for step in range(5):
        model.update(f, np.array([0.25, 0.25]))
        assert not model.learned().used.any(), step
        out_mean, out_std = model.correct(mean, std)
        np.testing.assert_array_equal(out_mean, mean)
        np.testing.assert_array_equal(out_std, std)
    model.update(f, np.array([0.25, 0.25]))
    assert model.learned().used.all()
    assert model.learned().pairs[0, 0] == 6.0
    assert model.learned().pairs[1:].sum() == 0.0  # the other leads borrow the pooled sums
    out_mean, _ = model.correct(mean, std)
    assert (out_mean < 0.5).all()


def test_the_window_forgets_what_left_it() -> None:
    model = ErrorModel(NAMES, 1, LearningSettings(memory="window", window=50))
    y = np.array([0.5, 0.5])
    for _ in range(50):
        model.update(np.array([[1.0, 1.0]]), y)  # a forecast 0.5 too high
    for _ in range(50):
        model.update(np.array([[0.5, 0.5]]), y)  # then a perfect one
    lr = model.learned()
    np.testing.assert_allclose(lr.offset, 0.0, atol=1e-9)
    np.testing.assert_allclose(lr.pairs, 50.0)


def test_settings_are_checked_by_name() -> None:
    with pytest.raises(ValueError, match="learning.forgetting"):
        LearningSettings(forgetting=1.5)
    with pytest.raises(ValueError, match="learning.window"):
        LearningSettings(window=0)
    with pytest.raises(ValueError, match="memory"):
        LearningSettings(memory="forever")  # type: ignore[arg-type]


class _Recorder:
    """A controller that records the windows it is given."""

    name = "mpc"
    horizon = 3

    def __init__(self) -> None:
        self.seen: list[ForecastWindow] = []

    def reset(self) -> None:
        self.seen.clear()

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        self.seen.append(forecast)
        return Action({})


def test_the_wrapper_pairs_each_row_with_the_forecasts_issued_for_it() -> None:
    steps = 120
    rng = np.random.default_rng(1)
    y = _storm_series(rng, steps)
    actual = InflowForecast(NAMES, y, np.zeros_like(y))
    biased = 1.25 * y + 0.01  # the forecast table: E = a actual + b
    inner = _Recorder()
    ctrl = LearnedController(inner, NAMES, 300.0, LearningSettings(), realized=actual)
    ctrl.reset()
    for k in range(steps):
        rows = np.minimum(np.arange(k, k + 3), steps - 1)
        ctrl.act(np.zeros(1), k * 300.0, ForecastWindow(biased[rows], 0.1 * y[rows]))
    assert len(inner.seen) == steps
    np.testing.assert_array_equal(inner.seen[0].mean, biased[0:3])  # nothing learned yet
    lr = ctrl.learned()
    # rows 0..118 realized; row j is forecast at leads 0, 1, 2 (from steps j, j-1, j-2)
    np.testing.assert_allclose(lr.pairs[:, 0].max(), lr.pairs[0, 0])
    np.testing.assert_allclose(lr.scale, 1.25, rtol=0.02)
    np.testing.assert_allclose(lr.offset, 0.01, atol=0.003)
    last = inner.seen[-10]
    k = steps - 10
    np.testing.assert_allclose(last.mean, y[k : k + 3], rtol=0.02, atol=0.003)


def test_run_params_take_uncertainty_and_keep_their_keys() -> None:
    assert "uncertainty" not in RunParams().to_dict()  # stored members keep their keys
    p = RunParams(uncertainty="learned")
    assert p.to_dict()["uncertainty"] == "learned"
    assert RunParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParamError, match="uncertainty must be one of paper, learned"):
        RunParams(uncertainty="guess").check()


@pytest.mark.slow
def test_a_biased_forecasts_learned_correction_lowers_its_cso(sim_workdir: Path) -> None:
    """oct2005, CC-MPC with the offset b = 0.1 m3/s: the paper's controller spills more than
    with a perfect forecast; the learned one recovers at least half of that."""
    base = RunParams(event="oct2005", controller="ccmpc")
    perfect = run(base, sim_workdir).kpis.total
    biased = run(RunParams(event="oct2005", controller="ccmpc", offset=0.1), sim_workdir)
    learned = run(
        RunParams(event="oct2005", controller="ccmpc", offset=0.1, uncertainty="learned"),
        sim_workdir,
    )
    loss = biased.kpis.total - perfect
    assert loss > 0.005 * perfect
    assert learned.kpis.total - perfect < 0.5 * loss
    assert learned.params["uncertainty"] == "learned"


@pytest.mark.slow
def test_the_reconstruction_meets_the_twins_truth(network: Network, sim_workdir: Path) -> None:
    """oct2005 in the twin at fixed settings: the inflows reconstructed from the volumes by the
    mass balance against the twin's truth (the actual inflow of the event)."""
    actual = perfect_forecast(network, "oct2005", sim_workdir)
    rec = InflowReconstruction(network)
    got: dict[int, RealizedRow] = {}
    settings = {t.orifice.name: 0.5 for t in network.controlled}
    with Plant(network, "oct2005", sim_workdir) as plant:
        k, more = 0, True
        while more:
            v0 = plant.volumes()
            plant.apply(settings)
            more = plant.advance()
            row = rec.add(k, v0, plant.volumes(), settings)
            if row is not None:
                got[row.row] = row
            k += 1
    assert rec.lag == 2 and min(got) == 0  # w1 reaches T1 two steps after its inflow point
    flows = np.array([got[j].flows if j in got else [np.nan] * 6 for j in range(actual.steps)])
    std = np.array([got[j].std if j in got else [np.nan] * 6 for j in range(actual.steps)])
    for i, name in enumerate(actual.names):
        ok = np.isfinite(flows[:, i])
        assert ok.mean() > 0.8, name  # a full tank's rows are left out
        e = flows[ok, i] - actual.mean[ok, i]
        assert np.median(np.abs(e)) < 0.01, name
        assert (np.abs(e) <= 2 * std[ok, i]).mean() > 0.85, name  # the error estimate holds
        ratio = flows[ok, i].sum() / actual.mean[ok, i].sum()
        assert 0.8 < ratio < 1.25, (name, ratio)
    with pytest.raises(ValueError, match="step 5 after step"):
        rec.add(5, np.zeros(6), np.zeros(6), settings)
