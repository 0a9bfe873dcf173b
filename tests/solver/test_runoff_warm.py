"""Run-off from the network's state at the issue time (solver/plant/runoff.py InitialState): a
warm-up of observed rain, or a SWMM hot start file, against the empty model, on Astlingen."""

from __future__ import annotations

from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from solver.forecast import InflowForecast
from solver.network import Network
from solver.plant import (
    InitialState,
    RainForecast,
    rain_to_inflow,
    record_uncontrolled,
    write_rain_copy,
)

GAUGES = ("RG1", "RG2", "RG3", "RG4")
ISSUE = datetime(2000, 1, 8, 6, 0)  # naive model time
STEPS = 36  # 3 h of forecast
WARM = 288  # 24 h of warm-up at 300 s


def _forecast_rain() -> np.ndarray:
    r = np.zeros((1, STEPS, 4))
    r[0, :12] = 3.0  # 1 h of 3 mm/h on every gauge, then dry
    return r


def _warm_rain(until_issue: bool = False) -> np.ndarray:
    w = np.zeros((WARM, 4))
    if until_issue:
        w[-48:] = 6.0  # 4 h of 6 mm/h up to the issue time (it is raining when issued)
    else:
        w[-72:-24] = 6.0  # 4 h of 6 mm/h ending 2 h before the issue time
    return w


def _run(network: Network, tmp: Path, initial: InitialState | None) -> InflowForecast:
    rain = RainForecast(GAUGES, _forecast_rain(), start=ISSUE)
    return rain_to_inflow(network, rain, tmp, initial)


def test_warm_start_gives_more_inflow_than_the_empty_model(
    network: Network, tmp_path: Path
) -> None:
    empty = _run(network, tmp_path / "e", None)
    warm = _run(network, tmp_path / "w", InitialState(_warm_rain(), label="warm-up test 24 h"))
    assert empty.meta["initial_state"] == "empty"
    assert warm.meta["initial_state"] == "warm-up test 24 h"
    assert warm.mean.shape == empty.mean.shape == (STEPS, len(network.inflows))
    v_empty = empty.mean.sum() * 300.0  # m3 over the 3 h, all inflow points
    v_warm = warm.mean.sum() * 300.0
    # measured: 6 134 m3 empty, 6 674 m3 warm (+540 m3, +8.8 %); every inflow point gains
    assert v_warm > 1.05 * v_empty
    assert (warm.mean.sum(axis=0) > empty.mean.sum(axis=0)).all()
    # the gain fades: measured 464, 65 and 10 m3 in the three hours
    gain = (warm.mean - empty.mean).sum(axis=1)
    assert gain[:12].sum() > 3 * gain[12:24].sum() > 3 * gain[24:].sum() > 0
    raining = _run(network, tmp_path / "r", InitialState(_warm_rain(until_issue=True)))
    # measured: 10 590 m3 (+4 455 m3, +73 %) when it rains up to the issue time
    assert raining.mean.sum() * 300.0 > 1.5 * v_empty


def test_a_dry_warm_up_only_fills_the_empty_model_with_dry_weather_flow(
    network: Network, tmp_path: Path
) -> None:
    empty = _run(network, tmp_path / "e", None)
    dry = _run(network, tmp_path / "d", InitialState(np.zeros((WARM, 4)), label="dry"))
    first = slice(0, 6)  # the empty model fills in its first half hour
    assert dry.mean[first].sum() > empty.mean[first].sum()
    # later the two agree to within 5 % (the dry-weather flow is the same)
    late = slice(24, STEPS)
    assert np.allclose(dry.mean[late].sum(), empty.mean[late].sum(), rtol=0.05)


def test_a_hot_start_file_gives_what_the_warm_up_gives(network: Network, tmp_path: Path) -> None:
    """SAVE HOTSTART at the end of the warm-up; USE HOTSTART reproduces the warm start."""
    hot = tmp_path / "warm.hsf"
    inp = tmp_path / "save.inp"
    series = {g: f"warm_{g}" for g in GAUGES}
    warm = _warm_rain()
    write_rain_copy(
        network.inp_path,
        inp,
        {g: warm[:, j] for j, g in enumerate(GAUGES)},
        series,
        ISSUE - timedelta(seconds=WARM * 300),
        300.0,
    )
    inp.write_text(inp.read_text() + f'\n[FILES]\nSAVE HOTSTART "{hot}"\n')
    record_uncontrolled(network, inp)
    assert hot.stat().st_size > 0
    label = f"hotstart {hot.name}"
    by_file = _run(network, tmp_path / "h", InitialState(hotstart=hot, label=label))
    by_rain = _run(network, tmp_path / "w", InitialState(warm, label="warm-up"))
    empty = _run(network, tmp_path / "e", None)
    assert by_file.meta["initial_state"] == "hotstart warm.hsf"
    assert by_file.mean.sum() > 1.05 * empty.mean.sum()
    assert by_file.mean.sum() == pytest.approx(by_rain.mean.sum(), rel=0.02)


def test_a_warm_up_off_the_network_step_is_refused(network: Network, tmp_path: Path) -> None:
    rain = RainForecast(GAUGES, _forecast_rain()[:, :4], dt=300.0, start=ISSUE)
    with pytest.raises(ValueError, match="warmup must have shape"):
        rain_to_inflow(network, rain, tmp_path, InitialState(np.zeros((3, 2))))
    rain60 = RainForecast(GAUGES, np.zeros((1, 10, 4)), dt=60.0, start=ISSUE)
    with pytest.raises(ValueError, match="not a whole number"):
        rain_to_inflow(network, rain60, tmp_path, InitialState(np.zeros((7, 4))))
