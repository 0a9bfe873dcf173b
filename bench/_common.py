"""Shared pieces of the benchmark scripts: event data, statistics, Markdown tables, machine info."""

from __future__ import annotations

import contextlib
import math
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from solver.forecast import InflowForecast, synthetic
from solver.network import Network, load_network
from solver.plant import perfect_forecast

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("piqp", "clarabel", "osqp", "cvxpy", "pyswmm", "swmm-toolkit", "numpy", "scipy")
#: The paper's baseline CC-MPC forecast (RunParams defaults): sigma = 0.5 * actual / 3, unbiased.
CCMPC_BOUND = 0.5


@dataclass
class EventData:
    network: Network
    event: str
    actual: InflowForecast  # the perfect forecast (uncontrolled SWMM run)
    forecasts: dict[str, InflowForecast]  # controller name -> the forecast it is given


def event_data(event: str, workdir: Path, network: str = "astlingen") -> EventData:
    """The forecasts :func:`solver.plant.simulation.run` gives MPC and CC-MPC with default
    RunParams."""
    net = load_network(network)
    actual = perfect_forecast(net, event, workdir)
    return EventData(
        net,
        event,
        actual,
        {
            "mpc": synthetic(actual, bound=0.0),
            "ccmpc": synthetic(actual, bound=CCMPC_BOUND),
        },
    )


@contextlib.contextmanager
def work_directory(path: str | None) -> Iterator[Path]:
    """``path`` if given (kept), else a temporary directory removed afterwards."""
    if path:
        p = Path(path)
        p.mkdir(parents=True, exist_ok=True)
        yield p
    else:
        with tempfile.TemporaryDirectory(prefix="ccmpc-bench-") as tmp:
            yield Path(tmp)


def bench_network(spec: str, workdir: Path) -> Network:
    """A network for a bench: a shipped name, a description file (a path, or relative to the
    repository), or ``scale:K`` (``scale:K:H``), bench/scale.py's tree of K tanks (its storm
    and H hours in all, default 12), written into ``workdir`` and taken through ``ccmpc network
    init``."""
    if not spec.startswith("scale:"):
        path = REPO / spec
        return load_network(str(path) if path.is_file() else spec)
    import scale

    k, _, hours = spec.split(":", 1)[1].partition(":")
    inp = workdir / f"scale{k}-{hours or 12}h.inp"
    inp.write_text(scale.network_inp(int(k), float(hours or 12)), encoding="utf-8")
    toml = inp.with_suffix(".toml")
    _, r = scale._cli("network", "init", str(inp), "--out", str(toml), "--force")
    if r.returncode != 0:
        raise RuntimeError(f"network init of {inp.name} failed:\n{r.stdout}\n{r.stderr}")
    return load_network(str(toml))


def highs_run_timer() -> list[float]:
    """Wrap ``highspy.Highs.run`` in this process so that every call adds its wall time to
    the returned list's one element (s): the time inside HiGHS's simplex itself, for the
    floor of the LP path (SWMM and HiGHS's run()s alone, no Python around them)."""
    import time

    import highspy

    spent = [0.0]
    run0 = highspy.Highs.run

    def timed_run(self: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return run0(self)
        finally:
            spent[0] += time.perf_counter() - t0

    highspy.Highs.run = timed_run  # type: ignore[method-assign]
    return spent


# ------------------------------------------------------------------------------ statistics
def median(x: Sequence[float] | np.ndarray) -> float:
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else math.nan


def p95(x: Sequence[float] | np.ndarray) -> float:
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, 95)) if a.size else math.nan


def fmt(x: float, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def fmt_sci(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    return "0" if x == 0 else f"{x:.1e}"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]], right: int = 1) -> str:
    """A Markdown table; columns from index ``right`` on are right-aligned."""
    cells = [list(map(str, headers))] + [list(map(str, r)) for r in rows]
    widths = [max(len(r[j]) for r in cells) for j in range(len(headers))]

    def line(r: list[str]) -> str:
        parts = [c.rjust(widths[j]) if j >= right else c.ljust(widths[j]) for j, c in enumerate(r)]
        return "| " + " | ".join(parts) + " |"

    sep = [
        ("-" * (widths[j] - 1) + ":") if j >= right else "-" * widths[j]
        for j in range(len(headers))
    ]
    return "\n".join([line(cells[0]), "| " + " | ".join(sep) + " |"] + [line(r) for r in cells[1:]])


# ------------------------------------------------------------------------------ machine
def git_state() -> str:
    """Short HEAD hash, with a note when tracked files differ from it."""

    def git(*args: str) -> str:
        out = subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, check=False
        ).stdout
        return out.rstrip()

    head = git("rev-parse", "--short", "HEAD").strip() or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    if dirty:
        files = sorted({ln[3:] for ln in dirty.splitlines() if len(ln) > 3})
        return f"{head} + uncommitted changes in {', '.join(files)}"
    return head


def machine_info() -> list[str]:
    versions = []
    for name in PACKAGES:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} (not installed)")
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    return [
        f"date: {datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"commit: {git_state()}",
        f"machine: {os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}",
        f"python: {sys.version.split()[0]}",
        "packages: " + ", ".join(versions),
    ]
