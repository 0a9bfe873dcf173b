"""Start-up of the command line: ``ccmpc --help``, ``ccmpc events`` and the part of
``ccmpc simulate --controller static`` spent outside the simulation.

Each command runs in a fresh interpreter (``python -m backend.cli ...``, a subprocess), round
robin, ``--repeat`` times (default 7); the table shows the median and the fastest wall time.
``python -c pass`` is the floor (the interpreter alone). For ``simulate`` the run's JSON
(``--json``) gives the closed loop's own time (``wall_s - setup_s`` of
:func:`solver.plant.simulation.run`: opening SWMM to the KPIs); "outside" is the command's wall
time less that. ``--baseline DIR`` times another source tree (a checkout of an earlier commit) in
the same rounds, its commands and this tree's in turn, and gives both medians and their ratio:
on a shared machine only numbers from one run compare. The first ``simulate`` fills the
perfect-forecast cache of the work directory (one more SWMM run) and is left out of the
medians. Bytecode is cached in a temporary
``PYTHONPYCACHEPREFIX`` (never in the source tree), as an installed package has its ``.pyc``;
``--no-bytecode`` compiles the sources at every start instead. Run from the repository root::

    python bench/startup.py [--repeat 7] [--event oct2005] [--baseline DIR] [--out FILE]

Targets: ``--help`` under 0.3 s, ``events`` under 1 s, ``simulate`` for static at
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
from dataclasses import dataclass, field
from pathlib import Path

from _common import fmt, machine_info, markdown_table, median

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"--help": 0.3, "events": 1.0, "simulate static (outside the simulation)": 0.5}
NAMES = (
    "python -c pass",
    "--help",
    "events",
    "simulate static (wall)",
    "simulate static (closed loop)",
    "simulate static (outside the simulation)",
)


@dataclass
class Tree:
    """A source tree whose commands are timed: its root, environment and work directory."""

    root: Path
    env: dict[str, str]
    workdir: Path
    rows: dict[str, list[float]] = field(default_factory=lambda: {n: [] for n in NAMES})


def tree(root: Path, workdir: Path, bytecode: bool) -> Tree:
    env = dict(os.environ, PYTHONPATH=str(root))
    if not bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    else:  # as an installed package: bytecode compiled once (here outside the source tree)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(workdir / "pycache")
    workdir.mkdir(parents=True, exist_ok=True)
    return Tree(root, env, workdir)


def timed(t: Tree, args: list[str]) -> float:
    """Wall time (s) of ``python args`` in a fresh interpreter, run from the tree's root."""
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, *args], cwd=t.root, env=t.env, capture_output=True, text=True, check=False
    )
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall


def simulate(t: Tree, event: str) -> tuple[float, float]:
    """Wall time of ``ccmpc simulate --controller static`` and its closed loop's time (s)."""
    out = t.workdir / "run.json"
    wall = timed(
        t,
        [
            "-m",
            "backend.cli",
            "simulate",
            "--controller",
            "static",
            "--event",
            event,
            "--workdir",
            str(t.workdir),
            "--json",
            str(out),
        ],
    )
    timings = json.loads(out.read_text(encoding="utf-8"))["timings"]
    return wall, float(timings["wall_s"]) - float(timings["setup_s"])


def one_round(t: Tree, event: str) -> None:
    t.rows["python -c pass"].append(timed(t, ["-c", "pass"]))
    t.rows["--help"].append(timed(t, ["-m", "backend.cli", "--help"]))
    t.rows["events"].append(timed(t, ["-m", "backend.cli", "events"]))
    wall, loop = simulate(t, event)
    t.rows["simulate static (wall)"].append(wall)
    t.rows["simulate static (closed loop)"].append(loop)
    t.rows["simulate static (outside the simulation)"].append(wall - loop)


def verdict(name: str, value: float) -> tuple[str, str]:
    target = TARGETS.get(name)
    if target is None:
        return "-", "-"
    return f"<= {target:g}", "met" if value <= target else "missed"


def table(trees: list[Tree]) -> str:
    """The medians (and fastest) of one tree, or the baseline's and this tree's with ratios."""
    if len(trees) == 1:
        rows = trees[0].rows
        body = [
            [n, fmt(median(rows[n]), 3), fmt(min(rows[n]), 3), *verdict(n, median(rows[n]))]
            for n in NAMES
        ]
        return markdown_table(["command", "median s", "fastest s", "target s", "target"], body)
    base, this = trees[0].rows, trees[1].rows
    body = [
        [
            n,
            fmt(median(base[n]), 3),
            fmt(median(this[n]), 3),
            fmt(median(this[n]) / median(base[n]), 2),
            *verdict(n, median(this[n])),
        ]
        for n in NAMES
    ]
    heads = ["command", "baseline median s", "median s", "ratio", "target s", "target"]
    return markdown_table(heads, body)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--event", default="oct2005")
    ap.add_argument("--out", default=None, help="also write the table as Markdown to FILE")
    ap.add_argument(
        "--baseline",
        default=None,
        metavar="DIR",
        help="another source tree (e.g. `git worktree add DIR <commit>`) timed in the same "
        "rounds, interleaved with this one: the table gives both medians and their ratio",
    )
    ap.add_argument(
        "--no-bytecode",
        action="store_true",
        help="compile the sources at every start (as with PYTHONDONTWRITEBYTECODE) instead of "
        "caching bytecode in a temporary PYTHONPYCACHEPREFIX",
    )
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="ccmpc-startup-") as tmp:
        roots = ([Path(args.baseline).resolve()] if args.baseline else []) + [ROOT]
        trees = [
            tree(root, Path(tmp) / f"tree{i}", not args.no_bytecode) for i, root in enumerate(roots)
        ]
        colds = []
        for t in trees:  # fills the perfect-forecast cache (and bytecode)
            colds.append(simulate(t, args.event)[0])
            timed(t, ["-m", "backend.cli", "--help"])  # warm-up: the bytecode of the lazy group
        for r in range(args.repeat):
            for t in trees:
                one_round(t, args.event)
                last = {n: v[-1] for n, v in t.rows.items()}
                print(
                    f"round {r + 1} ({t.root.name}): help {last['--help']:.3f} s, events "
                    f"{last['events']:.3f} s, simulate {last['simulate static (wall)']:.3f} s",
                    flush=True,
                )
    cmd = " ".join(["python bench/startup.py", *(sys.argv[1:] if argv is None else argv)])
    cold = ", ".join(f"{c:.3f} s" for c in colds)
    text = "\n".join(
        [
            "## Command-line start-up",
            "",
            *[f"- {ln}" for ln in machine_info()],
            f"- command: `{cmd}`",
            f"- medians of {args.repeat} fresh interpreters per command, round robin"
            + (" (the baseline's and this tree's in turn)" if args.baseline else "")
            + f"; the first simulate (perfect-forecast cache cold: {cold}) left out; "
            + (
                "sources compiled at every start (--no-bytecode)"
                if args.no_bytecode
                else "bytecode cached after the first start, as an installed package has it"
            ),
            "",
            table(trees),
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
