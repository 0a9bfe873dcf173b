"""Rain forecast -> inflow forecast, through the run-off and routing of the network's SWMM model.

An operator's rain forecast (intensity per rain gauge and step, one or more ensemble members,
optionally a standard deviation) is turned into the quantity the controllers consume: an
:class:`~solver.forecast.InflowForecast` of the inflow points ``network.inflows`` (w1..w6 for
Astlingen), expectation and standard deviation per ``network.dt`` step.

Method: for every rain scenario a copy of the network's .inp is written to the work directory
(simulation window [start, start + steps dt], every rain gauge reading the scenario from a new
time series), run uncontrolled with all controlled orifices fully open and recorded with
:func:`solver.plant.perfect.record_uncontrolled`, the same code that records the perfect forecast;
the copy and its report are removed afterwards, also when the run fails. The result therefore
contains the model's dry-weather flow, as the perfect forecast does.

- one member, no ``std`` (or an all-zero one): one run; mean = recorded inflow, std = 0;
- one member with ``std``: two runs, the mean rain and the rain mean + std; the inflow std is
  ``|q(mean + std) - q(mean)|``, a first-order (one-sided finite-difference) propagation of the
  rain deviation through the model, exact only where the response is linear in the rain (it is
  not: run-off and routing are non-linear, and gauges are perturbed together, i.e. the rain
  errors are taken as fully correlated across gauges and steps);
- an ensemble (``members > 1``): one run per member; mean = member average of the inflows,
  std = their population standard deviation (ddof 0). An ensemble with ``std`` is rejected
  (combining the two would need an assumption this module does not make).

By default every run starts from the initial state in the .inp (its initial depths; for
Astlingen empty pipes and tanks), exactly as the event copies behind the perfect forecast do, so
the first steps of a forecast show the model filling with dry-weather flow (about the first half
hour for Astlingen). An :class:`InitialState` starts it from the network's state at the
forecast's issue time instead: a warm-up of rain before ``start`` (observed rain; the simulation
starts that much earlier and the warm-up's rows are dropped) or a SWMM hot start file
(``[FILES] USE HOTSTART``). ``meta["initial_state"]`` says which.

The dry-weather flow follows the model's time patterns, so ``start`` (naive local model time)
matters through its time of day.
"""

from __future__ import annotations

import math
import os
import re
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np

from solver.forecast import InflowForecast
from solver.network import Network
from solver.plant.perfect import record_uncontrolled
from solver.swmm import InpError, model_units, read_sections

#: Simulation start when a forecast gives none (a Saturday, midnight).
DEFAULT_START = datetime(2000, 1, 1)
#: Name prefix of the time series the copies add (one per gauge).
SERIES_PREFIX = "rainforecast_"
#: [OPTIONS] entries the copies set (the window of the forecast).
_WINDOW_OPTIONS = (
    "START_DATE",
    "START_TIME",
    "REPORT_START_DATE",
    "REPORT_START_TIME",
    "END_DATE",
    "END_TIME",
)
_SECTION = re.compile(r"^\s*\[([^\]]+)\]")


@dataclass(frozen=True)
class RainForecast:
    """Rain intensity (mm/h) per ensemble member, step and rain gauge.

    Row k of a member is the mean intensity over [start + k dt, start + (k+1) dt). Validated on
    construction (ValueError naming the field); the arrays are stored as float copies.
    """

    gauges: tuple[str, ...]  # e.g. ("RG1", "RG2", "RG3", "RG4"); must match the .inp's gauges
    intensity: np.ndarray  # (members, steps, gauges) mm/h, members >= 1
    std: np.ndarray | None = None  # (steps, gauges) mm/h, one member only
    dt: float = 300.0  # s, a whole number of seconds
    start: datetime | None = None  # simulation start (naive local model time); None: DEFAULT_START

    def __post_init__(self) -> None:
        gauges = self.gauges
        if isinstance(gauges, str) or not all(isinstance(g, str) and g for g in gauges):
            raise ValueError(f"gauges must be a sequence of gauge names, got {gauges!r}")
        gauges = tuple(gauges)
        if not gauges:
            raise ValueError("gauges must name at least one rain gauge")
        if len(set(gauges)) != len(gauges):
            raise ValueError(f"gauges must not repeat a name, got {list(gauges)}")
        object.__setattr__(self, "gauges", gauges)

        intensity = _float_array("intensity", self.intensity)
        if intensity.ndim != 3 or min(intensity.shape[:2], default=0) < 1:
            raise ValueError(
                "intensity must have shape (members >= 1, steps >= 1, gauges), "
                f"got {intensity.shape}"
            )
        if intensity.shape[2] != len(gauges):
            raise ValueError(
                f"intensity has {intensity.shape[2]} gauge columns but gauges names "
                f"{len(gauges)}: {list(gauges)}"
            )
        _check_values("intensity", intensity)
        object.__setattr__(self, "intensity", intensity)

        if self.std is not None:
            std = _float_array("std", self.std)
            if std.shape != intensity.shape[1:]:
                raise ValueError(
                    f"std must have shape (steps, gauges) = {intensity.shape[1:]}, got {std.shape}"
                )
            _check_values("std", std)
            if intensity.shape[0] > 1:
                raise ValueError(
                    "std is only allowed with one member; an ensemble carries its own spread "
                    f"(got {intensity.shape[0]} members)"
                )
            object.__setattr__(self, "std", std)

        dt = self.dt
        if isinstance(dt, bool) or not isinstance(dt, int | float | np.integer | np.floating):
            raise ValueError(f"dt must be a number of seconds, got {dt!r}")
        if not (math.isfinite(dt) and dt >= 1.0 and float(dt).is_integer()):
            raise ValueError(f"dt must be a whole number of seconds >= 1, got {dt!r}")
        object.__setattr__(self, "dt", float(dt))

        start = self.start
        if start is not None:
            if not isinstance(start, datetime):
                raise ValueError(f"start must be a datetime or None, got {start!r}")
            if start.tzinfo is not None:
                raise ValueError(f"start must be naive local model time, got {start.isoformat()}")
            if start.microsecond:
                raise ValueError(f"start must be a whole second, got {start.isoformat()}")

    @property
    def members(self) -> int:
        return int(self.intensity.shape[0])

    @property
    def steps(self) -> int:
        return int(self.intensity.shape[1])

    @property
    def duration_s(self) -> float:
        return self.steps * self.dt

    @property
    def start_time(self) -> datetime:
        return self.start if self.start is not None else DEFAULT_START


def _float_array(name: str, value: object) -> np.ndarray:
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers ({exc})") from None


def _check_values(name: str, a: np.ndarray) -> None:
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    if (a < 0).any():
        raise ValueError(f"{name} must be >= 0 (mm/h), got a minimum of {a.min():g}")


@dataclass(frozen=True)
class InitialState:
    """Where the run-off starts: the .inp's state ("empty"), a warm-up or a hot start file."""

    warmup: np.ndarray | None = None  # (steps, gauges) mm/h on the rain's dt, ending at start
    hotstart: Path | None = None  # a SWMM hot start file (used as is: its time is not checked)
    label: str = "empty"  # what meta["initial_state"] says


# --------------------------------------------------------------------------------------------
# The forecast


def rain_to_inflow(
    network: Network,
    rain: RainForecast,
    workdir: Path,
    initial: InitialState | None = None,
    save_state: tuple[float, Path] | None = None,
) -> InflowForecast:
    """The inflow forecast of ``network.inflows`` that SWMM computes from ``rain``.

    Runs the model uncontrolled once per rain scenario (see the module docstring: one run for a
    single member, two for a member with ``std``, one per member of an ensemble), sequentially in
    this process, with its files in ``workdir`` (removed afterwards). The result is on the
    network's grid (``network.dt``, t0 = 0 at ``rain.start``) with
    ``ceil(rain.steps * rain.dt / network.dt)`` rows; a last partial step holds the mean over its
    shorter length, as in the perfect forecast.

    ``save_state`` (s after ``rain.start``, file): the first scenario's SWMM state saved there as
    a hot start file (the chain of backend/runoff/state.py).

    Raises ValueError when ``rain.gauges`` does not match the gauges of the .inp, and
    :class:`~solver.swmm.SimulationError` when SWMM fails.
    """
    sections = read_sections(network.inp_path)
    _check_gauges(rain.gauges, [row[0] for row in sections.get("RAINGAGES", [])], network)
    units = model_units(sections)  # rain is written in the model's units (in/h, mm/h)
    taken = {row[0] for row in sections.get("TIMESERIES", [])}
    series = {g: _free_name(f"{SERIES_PREFIX}{g}", taken) for g in rain.gauges}

    if rain.members > 1:
        scenarios = list(rain.intensity)
        method = "ensemble"
    elif rain.std is not None and (rain.std > 0).any():
        # std >= 0 is enforced, so mean + std needs no clipping at 0
        scenarios = [rain.intensity[0], np.maximum(rain.intensity[0] + rain.std, 0.0)]
        method = "first-order"
    else:
        scenarios = [rain.intensity[0]]
        method = "none"

    initial = initial or InitialState()
    warm, skip = _warmup(initial, rain, float(network.dt))
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    flows = []
    for i, scenario in enumerate(scenarios):
        inp = workdir / f"rain-{tag}-{i}.inp"
        full = np.concatenate([warm, scenario])
        try:
            write_rain_copy(
                network.inp_path,
                inp,
                {g: units.from_si(full[:, j], "rain") for j, g in enumerate(rain.gauges)},
                series,
                rain.start_time - timedelta(seconds=len(warm) * rain.dt),
                rain.dt,
                hotstart=initial.hotstart,
            )
            save: dict[str, tuple[float, Path]] = {}  # only asked for: the plain call otherwise
            if save_state is not None and i == 0:
                save["save_state"] = (len(warm) * rain.dt + save_state[0], save_state[1])
            flows.append(record_uncontrolled(network, inp, **save)[skip:])
        finally:
            for suffix in (".inp", ".rpt", ".out"):
                inp.with_suffix(suffix).unlink(missing_ok=True)

    q = np.stack(flows)  # (runs, steps, inflows)
    if method == "ensemble":
        mean, std = q.mean(axis=0), q.std(axis=0)
    elif method == "first-order":
        mean, std = q[0], np.abs(q[1] - q[0])
    else:
        mean, std = q[0], np.zeros_like(q[0])
    meta = {
        "source": "rain",
        "kind": "rain",
        "network": network.name,
        "members": rain.members,
        "gauges": list(rain.gauges),
        "start": rain.start_time.isoformat(),
        "rain_dt": rain.dt,
        "rain_steps": rain.steps,
        "std_method": method,
        "runs": len(scenarios),
        "initial_state": initial.label,
    }
    names = tuple(w.name for w in network.inflows)
    return InflowForecast(names, mean, std, float(network.dt), 0.0, meta)


def _warmup(initial: InitialState, rain: RainForecast, dt: float) -> tuple[np.ndarray, int]:
    """The warm-up rain (steps, gauges) and the rows of the network's step it covers."""
    if initial.warmup is None:
        return np.zeros((0, len(rain.gauges))), 0
    warm = _float_array("warmup", initial.warmup)
    if warm.ndim != 2 or warm.shape[1] != len(rain.gauges):
        raise ValueError(f"warmup must have shape (steps, {len(rain.gauges)}), got {warm.shape}")
    _check_values("warmup", warm)
    covered = len(warm) * rain.dt / dt
    if not float(covered).is_integer():
        raise ValueError(
            f"the warm-up ({len(warm)} x {rain.dt:g} s) is not a whole number of "
            f"the network's {dt:g} s steps"
        )
    return warm, int(covered)


def _check_gauges(given: Sequence[str], model_gauges: list[str], network: Network) -> None:
    unknown = [g for g in given if g not in model_gauges]
    missing = [g for g in model_gauges if g not in given]
    if unknown or missing:
        parts = [f"unknown {unknown}"] if unknown else []
        parts += [f"missing {missing}"] if missing else []
        raise ValueError(
            f"gauges must be exactly the rain gauges of {Path(network.inp_path).name} "
            f"({model_gauges}): {', '.join(parts)}"
        )


def _free_name(name: str, taken: set[str]) -> str:
    candidate, n = name, 1
    while candidate in taken:
        n += 1
        candidate = f"{name}_{n}"
    taken.add(candidate)
    return candidate


# --------------------------------------------------------------------------------------------
# The .inp copy


def write_rain_copy(
    src: str | Path,
    dst: str | Path,
    rain: dict[str, np.ndarray],
    series: dict[str, str],
    start: datetime,
    dt: float,
    *,
    hotstart: Path | None = None,
) -> Path:
    """Write a copy of ``src`` whose gauges read ``rain`` and whose window is the forecast's.

    ``rain[g]`` is the intensity of gauge g per step of ``dt`` seconds from ``start``, already in
    the model's rainfall unit (mm/h for SI flow units, in/h for US ones); it becomes the time
    series ``series[g]``, one row per step, added at the top of [TIMESERIES].

    The gauge rows are rewritten as ``INTENSITY`` with the interval ``dt`` and source
    ``TIMESERIES series[g]``, whatever their format and source were (the gauge's snow catch
    factor is kept). INTENSITY rather than the VOLUME of the Astlingen gauges because the
    forecast is an intensity: SWMM uses the values as written, with no conversion that depends
    on the gauge interval (VOLUME mm per interval would be divided by the interval again), and the
    copy stays right for any step ``dt`` and any original gauge format (CUMULATIVE included).
    SWMM holds each value for one interval, so a step function with the forecast's steps results.

    [OPTIONS] START, REPORT_START (both ``start``) and END (``start + len * dt``) are set (added
    when absent); every other line is copied byte for byte. ``hotstart``: a [FILES] row
    ``USE HOTSTART "<file>"`` is added (SWMM starts from the state saved in that file).
    """
    steps = {len(v) for v in rain.values()}
    if len(steps) != 1 or not set(rain) <= set(series):
        raise ValueError("rain must give every gauge the same number of steps and a series name")
    n = steps.pop()
    options = _window_options(start, start + timedelta(seconds=n * dt))
    secs = int(round(dt))
    interval = f"{secs // 3600}:{secs // 60 % 60:02d}:{secs % 60:02d}"
    out, at, seen_options = _rewrite_rows(
        Path(src), options, interval, {g: series[g] for g in rain}
    )
    absent = [f"{k:<20} {options[k]}" for k in _WINDOW_OPTIONS if k not in seen_options]
    ts_rows = _series_rows(rain, series, start, dt)
    inserts: list[tuple[int, list[str]]] = []
    files = [f'USE HOTSTART "{Path(hotstart).resolve()}"'] if hotstart is not None else []
    for section, rows in (("OPTIONS", absent), ("TIMESERIES", ts_rows), ("FILES", files)):
        if section in at:
            inserts.append((at[section], rows))
        elif rows:  # no such section: add it at the end
            out += ["", f"[{section}]", *rows]
    for pos, rows in sorted(inserts, key=lambda x: x[0], reverse=True):  # back to front
        out[pos:pos] = rows
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(out) + "\n", encoding="utf-8")
    return dst


def _window_options(start: datetime, end: datetime) -> dict[str, str]:
    return {
        "START_DATE": _fmt_date(start),
        "START_TIME": _fmt_time(start),
        "REPORT_START_DATE": _fmt_date(start),
        "REPORT_START_TIME": _fmt_time(start),
        "END_DATE": _fmt_date(end),
        "END_TIME": _fmt_time(end),
    }


def _series_rows(
    rain: dict[str, np.ndarray], series: dict[str, str], start: datetime, dt: float
) -> list[str]:
    """The [TIMESERIES] rows of every gauge's series, one per step."""
    n = len(next(iter(rain.values())))
    stamps = [
        f"{_fmt_date(t)}  {_fmt_time(t)}"
        for t in (start + timedelta(seconds=k * dt) for k in range(n))
    ]
    return [
        f"{series[g]:<24} {stamp}  {float(v)!r}"
        for g in rain
        for stamp, v in zip(stamps, rain[g], strict=True)
    ]


def _rewrite_rows(
    src: Path, options: dict[str, str], interval: str, series: dict[str, str]
) -> tuple[list[str], dict[str, int], set[str]]:
    """The lines of ``src`` with the window ``options`` set and each gauge of ``series``
    reading its series as INTENSITY every ``interval`` (its snow catch factor kept); also where
    the first [OPTIONS] and [TIMESERIES] rows go, and which options were present."""
    out: list[str] = []
    current: str | None = None
    seen_options: set[str] = set()
    seen_gauges: set[str] = set()
    at: dict[str, int] = {}
    for raw in src.read_text(encoding="utf-8", errors="replace").splitlines():
        m = _SECTION.match(raw)
        if m:
            current = m.group(1).strip().upper()
            out.append(raw)
            if current in ("OPTIONS", "TIMESERIES", "FILES"):
                at.setdefault(current, len(out))
            continue
        tokens = raw.split(";", 1)[0].split()
        if current == "OPTIONS" and tokens and tokens[0].upper() in options:
            key = tokens[0].upper()
            seen_options.add(key)
            out.append(f"{tokens[0]:<20} {options[key]}")
            continue
        if current == "RAINGAGES" and tokens and tokens[0] in series:
            if len(tokens) < 5:
                raise InpError(f"rain gauge row of {tokens[0]} in {src} is incomplete: {raw!r}")
            g = tokens[0]
            seen_gauges.add(g)
            out.append(f"{g:<16} INTENSITY  {interval}  {tokens[3]}  TIMESERIES  {series[g]}")
            continue
        out.append(raw)
    missing = set(series) - seen_gauges
    if missing:
        raise InpError(f"rain gauges {sorted(missing)} not found in [RAINGAGES] of {src}")
    return out, at, seen_options


def _fmt_date(t: datetime) -> str:
    return t.strftime("%m/%d/%Y")


def _fmt_time(t: datetime) -> str:
    return t.strftime("%H:%M:%S")
