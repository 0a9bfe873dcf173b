"""Long continuous rain series built from the shipped events, for long closed-loop runs.

A series of ``days`` days starts with a dry spell, then places shipped rain events one after
the other (drawn with a seeded generator) with dry periods between them (seeded, uniform in
``dry_days``), until the length is reached (the last event is cut at the end). The rain values
are the events' own (the gauges' VOLUME per 5 min), moved in time; dry-weather flow comes from
the model's patterns as in every run.

``rain_scale`` multiplies every rain value (a milder or a wetter climate from the same storm
shapes): :data:`PAPER_LIKE` is the series that stands in for the paper's long, mild record (its
CSO is a few % of the plant's volume, where the shipped events spill 12-140 % of it, so every
tank fills whatever the controller does).

The series is written as a new model: a copy of the network's .inp with the series added to
[TIMESERIES] under the network's event naming (``<name>raingage<i>``), and a network
description (.toml) beside it that points at that copy. Loading that description gives a
network with one more event, ``name``, so every tool (the closed loop, the perfect forecast,
sweeps, the service's workers) runs it like a shipped event:
``RunParams(network=str(toml), event=name)``.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from datetime import datetime, timedelta
from importlib import resources
from pathlib import Path

import numpy as np

from solver.network import Network
from solver.swmm import read_sections

DEFAULT_START = datetime(2001, 1, 1)
DEFAULT_DRY_DAYS = (2.0, 20.0)
DT = 300  # the gauges' interval, s


@dataclass(frozen=True)
class Recipe:
    """The arguments of :func:`build_series` that make a named series."""

    days: float
    seed: int
    rain_scale: float = 1.0
    dry_days: tuple[float, float] = DEFAULT_DRY_DAYS


#: the paper-like series: 90 days of the shipped storms at a fraction of their rain
PAPER_LIKE = Recipe(days=90, seed=0, rain_scale=0.4)


@dataclass(frozen=True)
class Placement:
    event: str
    start: datetime  # where the event's first rain value lands in the series


@dataclass(frozen=True)
class Series:
    name: str
    toml: Path
    inp: Path
    start: datetime
    end: datetime
    placements: tuple[Placement, ...]

    @property
    def days(self) -> float:
        return (self.end - self.start).total_seconds() / 86400.0


def series_name(days: float, seed: int, rain_scale: float = 1.0) -> str:
    scale = "" if rain_scale == 1.0 else f"x{rain_scale:g}"
    return f"series{days:g}d{seed}{scale}".replace(".", "p")


def _event_rows(sections: dict[str, list[list[str]]], series: str) -> list[tuple[datetime, str]]:
    out = []
    for row in sections.get("TIMESERIES", []):
        if row and row[0] == series and len(row) >= 4:
            out.append((datetime.strptime(f"{row[1]} {row[2]}", "%m/%d/%Y %H:%M:%S"), row[3]))
    return out


def build_series(
    network: Network,
    days: float,
    seed: int,
    out_dir: Path,
    *,
    start: datetime = DEFAULT_START,
    dry_days: tuple[float, float] = DEFAULT_DRY_DAYS,
    events: tuple[str, ...] | None = None,
    rain_scale: float = 1.0,
) -> Series:
    """Write the series' model and description into ``out_dir`` (reused if already there)."""
    if not days > 0:
        raise ValueError(f"days must be > 0, got {days!r}")
    if not 0 < rain_scale < 100:
        raise ValueError(f"rain_scale must be > 0 (and < 100), got {rain_scale!r}")
    lo, hi = dry_days
    if not 0 <= lo <= hi:
        raise ValueError(f"dry_days must be 0 <= low <= high, got {dry_days!r}")
    name = series_name(days, seed, rain_scale)
    chosen = tuple(sorted(events or network.events))
    unknown = [e for e in chosen if e not in network.events]
    if unknown:
        raise ValueError(f"events: unknown {unknown}; known: {sorted(network.events)}")
    sections = read_sections(network.inp_path)
    gauges = list(network.gauges)
    rows = {
        e: {g: _event_rows(sections, network.event(e).series[g]) for g in gauges} for e in chosen
    }
    rng = np.random.default_rng(seed)
    end = start + timedelta(days=float(days))
    last = end - timedelta(seconds=DT)

    def on_grid(when: datetime) -> datetime:
        return start + timedelta(seconds=round((when - start).total_seconds() / DT) * DT)

    t = on_grid(start + timedelta(days=float(rng.uniform(lo, hi))))
    placements: list[Placement] = []
    lines: dict[str, list[str]] = {g: [] for g in gauges}
    while t < last:
        ev = chosen[int(rng.integers(len(chosen)))]
        e = network.event(ev)
        shift = t - e.start
        placements.append(Placement(ev, t))
        for g in gauges:
            for when, value in rows[ev][g]:
                moved = when + shift
                if moved >= last:
                    break
                if rain_scale != 1.0:
                    value = f"{float(value) * rain_scale:.6g}"
                lines[g].append(f"{moved:%m/%d/%Y} {moved:%H:%M:%S} {value}")
        t = on_grid(e.end + shift + timedelta(days=float(rng.uniform(lo, hi))))
    pattern = _pattern(network)
    text_rows = []
    for g in gauges:
        sname = pattern.format(event=name, index=re.sub(r"\D", "", g))
        text_rows.append(f"{sname} {start:%m/%d/%Y} {start:%H:%M:%S} 0.0")
        text_rows += [f"{sname} {row}" for row in lines[g]]
        # a closing zero so that the event spans the whole series
        text_rows.append(f"{sname} {last:%m/%d/%Y} {last:%H:%M:%S} 0.0")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    inp = out_dir / f"{network.name}-{name}.inp"
    src = Path(network.inp_path).read_text(encoding="utf-8", errors="replace").splitlines()
    out_lines: list[str] = []
    for line in src:
        out_lines.append(line)
        if line.strip().upper() == "[TIMESERIES]":
            out_lines += text_rows
    inp.write_text("\n".join(out_lines) + "\n", encoding="utf-8")
    toml = out_dir / f"{network.name}-{name}.toml"
    desc = _description_text(network)
    desc = re.sub(r"(?m)^inp\s*=.*$", f'inp = "{inp.resolve()}"', desc, count=1)
    desc = re.sub(r"(?m)^name\s*=.*$", f'name = "{network.name}-{name}"', desc, count=1)
    toml.write_text(desc, encoding="utf-8")
    return Series(name, toml, inp, start, end, tuple(placements))


def build_recipe(network: Network, recipe: Recipe, out_dir: Path) -> Series:
    """:func:`build_series` with the arguments of ``recipe``."""
    return build_series(
        network,
        recipe.days,
        recipe.seed,
        out_dir,
        dry_days=recipe.dry_days,
        rain_scale=recipe.rain_scale,
    )


def _description_text(network: Network) -> str:
    res = resources.files("solver.network.shipped") / f"{network.name}.toml"
    if not res.is_file():
        raise ValueError(f"series need a shipped network description, not {network.name!r}")
    return res.read_text(encoding="utf-8")


def _pattern(network: Network) -> str:
    desc = tomllib.loads(_description_text(network))
    return str(desc.get("event_series", "{event}raingage{index}"))
