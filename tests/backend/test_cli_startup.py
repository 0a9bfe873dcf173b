"""``ccmpc --help`` and ``ccmpc events`` start without the heavy libraries; the lazily listed
commands are the ones that load, with the same help.

Each case runs in a fresh interpreter (a subprocess), where ``sys.modules`` shows what the
command imported. Speed itself is measured by bench/startup.py, not here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer._click.utils import make_default_short_help
from typer.testing import CliRunner

from backend.cli import LAZY, app, load

ROOT = Path(__file__).resolve().parents[2]
#: never imported by --help or events
HEAVY = ("pyswmm", "cvxpy", "fastapi", "dask", "distributed", "plotly", "sqlalchemy")

#: the modules of solver.studies but its command line (solver.studies.cli, where ``simulate`` is)
STUDIES = tuple(
    f"solver.studies.{p.stem}"
    for p in sorted((ROOT / "solver" / "studies").glob("*.py"))
    if p.stem != "__init__"
)
#: never imported by ``simulate --controller static``, from the command's import through the
#: SWMM run to its report: the heavy libraries but SWMM's, the optimization back ends and the
#: MPC's problem (only mpc and ccmpc use them), the sweeps' executors and stores (the studies),
#: and the progress bar when stderr is no terminal (of solver.qp only the names of the outflow
#: bounds, STATIC_ALLOWED, which the run parameters check)
STATIC_FREE = (
    *(m for m in HEAVY if m != "pyswmm"),
    "scipy",
    "highspy",
    "piqp",
    "clarabel",
    "osqp",
    "solver.qp",
    "solver.model",
    "solver.model.chance",
    "solver.controllers.mpc",
    *STUDIES,
    "concurrent.futures",
    "multiprocessing",
    "tqdm",
)
STATIC_ALLOWED = {"solver.qp", "solver.qp.vocabulary"}

PROBE = """
import json, sys
from backend.cli import app
try:
    app(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
else:
    code = 0
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""


def probe(*args: str) -> tuple[str, int, set[str]]:
    """Run ``ccmpc args`` in a fresh interpreter: its output, exit code and the modules it
    imported (``sys.modules``: dotted names and their top-level packages)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
        check=False,
    )
    report = json.loads(done.stderr.strip().splitlines()[-1])
    return done.stdout, int(report["code"] or 0), set(report["modules"])


def test_help_imports_typer_and_nothing_of_the_project_below_it() -> None:
    out, code, modules = probe("--help")
    assert code == 0
    for name in LAZY:
        assert f"  {name}" in out
    loaded = modules & {*HEAVY, "numpy", "scipy", "pydantic", "solver", "httpx", "tqdm"}
    assert not loaded, f"--help imported {sorted(loaded)}"


def test_events_lists_the_events_without_the_heavy_libraries() -> None:
    out, code, modules = probe("events")
    assert code == 0
    assert "oct2005" in out
    loaded = modules & set(HEAVY)
    assert not loaded, f"events imported {sorted(loaded)}"


def test_lazy_summaries_are_the_commands_own_help() -> None:
    """The short help ``--help`` shows without importing a command is the first paragraph of
    that command's own help (edit one, the other must follow)."""
    for name, spec in LAZY.items():
        command = load(name)
        first = (command.help or "").split("\n\n")[0]
        assert spec.summary == " ".join(first.split()), name
        for limit in (30, 45, 80):
            short = command.get_short_help_str(limit)
            assert make_default_short_help(spec.summary, limit) == short, (name, limit)


@pytest.mark.parametrize("name", list(LAZY))
def test_every_lazy_command_shows_its_own_help(name: str) -> None:
    result = CliRunner().invoke(app, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert f" {name} " in result.output.splitlines()[0] + " "
    assert " ".join(LAZY[name].summary.split()[:4]) in " ".join(result.output.split())


def test_simulate_static_imports_no_optimization_stack(tmp_path: Path) -> None:
    """A whole static run (parse, validation, the perfect forecast, SWMM, KPIs, report, JSON)
    in a fresh interpreter imports none of :data:`STATIC_FREE` (nor a module inside one)."""
    out_json = tmp_path / "run.json"
    out, code, modules = probe(
        "simulate", "--controller", "static", "--event", "oct2005",
        "--workdir", str(tmp_path / "work"), "--json", str(out_json),
    )  # fmt: skip
    assert code == 0, out
    assert "Timings:" in out
    assert json.loads(out_json.read_text(encoding="utf-8"))["timings"]["steps"] > 0
    assert {"pyswmm", "solver.plant.simulation", "solver.evaluation.report"} <= modules
    loaded = sorted(m for m in modules if m.startswith(tuple(f"{p}." for p in STATIC_FREE)))
    loaded += sorted(set(STATIC_FREE) & modules)
    loaded = [m for m in loaded if m not in STATIC_ALLOWED]
    assert not loaded, f"simulate --controller static imported {loaded}"


MAIN_PROBE = """
import gc, json, sys
import backend.cli
before = gc.get_freeze_count()
entry, sys.argv = sys.argv[1], ["ccmpc", *sys.argv[2:]]
try:
    backend.cli.main() if entry == "main" else backend.cli.app(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps({"before": before, "after": gc.get_freeze_count()}), file=sys.stderr)
"""


@pytest.mark.parametrize("entry", ["main", "app"])
def test_only_the_console_entry_freezes_the_loaded_command(entry: str) -> None:
    """``ccmpc`` (:func:`backend.cli.main`) moves the objects of the command it imported out of
    the collector's reach (``gc.freeze``); ``app`` called in a process that goes on (as the tests'
    CliRunner) freezes nothing."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run(
        [sys.executable, "-c", MAIN_PROBE, entry, "events"],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=120, check=False,
    )  # fmt: skip
    assert "oct2005" in done.stdout, done.stderr
    report = json.loads(done.stderr.strip().splitlines()[-1])
    assert report["before"] == 0
    if entry == "main":
        assert report["after"] > 10_000  # the modules of `events`: numpy, pydantic, solver...
    else:
        assert report["after"] == 0
