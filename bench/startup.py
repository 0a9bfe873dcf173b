"""Start-up of the command line: ``ccmpc --help``, ``ccmpc events`` and the part of
``ccmpc simulate --controller static`` spent outside the simulation.

Each command runs in a fresh interpreter (``python -m backend.cli ...``, a subprocess), round
robin, ``--repeat`` times (default 7); the table shows the median and the fastest wall time.
``python -c pass`` is the floor (the interpreter alone). For ``simulate`` the run's JSON
(``--json``) gives the closed loop's own time (``wall_s - setup_s`` of
:func:`solver.simulation.run`: opening SWMM to the KPIs); "outside" is the command's wall time
less that. The first ``simulate`` fills the perfect-forecast cache of the work directory (one
more SWMM run) and is left out of the medians. Bytecode is cached in a temporary
``PYTHONPYCACHEPREFIX`` (never in the source tree), as an installed package has its ``.pyc``;
``--no-bytecode`` compiles the sources at every start instead. Run from the repository root::

    python bench/startup.py [--repeat 7] [--event oct2005] [--out FILE]

Targets (issue 14): ``--help`` under 0.3 s, ``events`` under 1 s, ``simulate`` for static at
most 0.5 s outside the simulation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import fmt, machine_info, markdown_table, median

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"--help": 0.3, "events": 1.0, "simulate static (outside the simulation)": 0.5}


ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def timed(args: list[str]) -> float:
    """Wall time (s) of ``python args`` in a fresh interpreter, run from the repository root."""
    env = ENV
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall


def simulate(event: str, workdir: Path) -> tuple[float, float]:
    """Wall time of ``ccmpc simulate --controller static`` and its closed loop's time (s)."""
    out = workdir / "run.json"
    wall = timed(
        [
            "-m",
            "backend.cli",
            "simulate",
            "--controller",
            "static",
            "--event",
            event,
            "--workdir",
            str(workdir),
            "--json",
            str(out),
        ]
    )
    timings = json.loads(out.read_text(encoding="utf-8"))["timings"]
    return wall, float(timings["wall_s"]) - float(timings["setup_s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--out", default=None, help="also write the table as Markdown to FILE")
    ap.add_argument(
        "--no-bytecode",
        action="store_true",
        help="compile the sources at every start (as with PYTHONDONTWRITEBYTECODE) instead of "
        "caching bytecode in a temporary PYTHONPYCACHEPREFIX",
    )
    args = ap.parse_args(argv)

    rows: dict[str, list[float]] = {
        "python -c pass": [],
        "--help": [],
        "events": [],
        "simulate static (wall)": [],
        "simulate static (closed loop)": [],
        "simulate static (outside the simulation)": [],
    }
    with tempfile.TemporaryDirectory(prefix="ccmpc-startup-") as tmp:
        wd = Path(tmp)
        if args.no_bytecode:
            ENV["PYTHONDONTWRITEBYTECODE"] = "1"
        else:  # as an installed package: bytecode compiled once (here outside the source tree)
            ENV.pop("PYTHONDONTWRITEBYTECODE", None)
            ENV["PYTHONPYCACHEPREFIX"] = str(wd / "pycache")
        cold, _ = simulate(args.event, wd)  # fills the perfect-forecast cache (and bytecode)
        timed(["-m", "backend.cli", "--help"])  # warm-up: the bytecode of the lazy group
        for r in range(args.repeat):
            rows["python -c pass"].append(timed(["-c", "pass"]))
            rows["--help"].append(timed(["-m", "backend.cli", "--help"]))
            rows["events"].append(timed(["-m", "backend.cli", "events"]))
            wall, loop = simulate(args.event, wd)
            rows["simulate static (wall)"].append(wall)
            rows["simulate static (closed loop)"].append(loop)
            rows["simulate static (outside the simulation)"].append(wall - loop)
            print(
                f"round {r + 1}: help {rows['--help'][-1]:.3f} s, events "
                f"{rows['events'][-1]:.3f} s, simulate {wall:.3f} s",
                flush=True,
            )
    body = []
    for name, values in rows.items():
        target = TARGETS.get(name)
        verdict = "-" if target is None else ("met" if median(values) <= target else "missed")
        body.append(
            [
                name,
                fmt(median(values), 3),
                fmt(min(values), 3),
                "-" if target is None else f"<= {target:g}",
                verdict,
            ]
        )
    cmd = " ".join(["python bench/startup.py", *(sys.argv[1:] if argv is None else argv)])
    text = "\n".join(
        [
            "## Command-line start-up",
            "",
            *[f"- {ln}" for ln in machine_info()],
            f"- command: `{cmd}`",
            f"- medians of {args.repeat} fresh interpreters per command, round robin; the "
            f"first simulate (perfect-forecast cache cold: {cold:.3f} s) left out; "
            + (
                "sources compiled at every start (--no-bytecode)"
                if args.no_bytecode
                else "bytecode cached after the first start, as an installed package has it"
            ),
            "",
            markdown_table(["command", "median s", "fastest s", "target s", "target"], body),
            "",
        ]
    )
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
