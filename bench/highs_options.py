"""HiGHS's options on recorded LPs: simplex variants, the interior point, presolve, scaling.

Records the LPs that a closed loop's controller passes to HiGHS (``--network astlingen`` with
``--event``, or ``--network scale:K``, bench/scale.py's generated tree of K tanks; the default
controller and formulation; the first ``--solves`` solves, or all with 0), then solves the
recorded sequence in order once per option set (``--configs``), each with one HighsBackend as in
the loop (so a simplex run starts from the previous solve's basis), the back end's ``solve``
timed alone. Option sets go round-robin for ``--repeat`` rounds. It prints the LP's size and how
much of it changes from step to step, then per option set: the solve median and p95, the
simplex iterations (median, total), and against the first option set (the project's default):
the largest relative difference of the objective and of the first step's settings (the
controlled flows the plant would get, relative to the largest of them).

    python bench/highs_options.py --network scale:96 --solves 40
    python bench/highs_options.py --network astlingen --event oct2005 --controller mpc
    python bench/highs_options.py --blas-threads 1 ...   # set before numpy loads

The option sets ``dual-shift`` and ``primal-shift`` start each solve from the last solve's
basis moved along the horizon by the steps since it (:func:`shifted_basis`; its reading and
setting timed with the solve) instead of the basis as it was.

The certificate (solver/qp/lp.py) is not in the timed part: it is the same work for every
option set that ends at the same vertex.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any

if __name__ == "__main__":  # before numpy loads
    for i, a in enumerate(sys.argv):
        if a == "--blas-threads" and i + 1 < len(sys.argv) and sys.argv[i + 1] != "0":
            os.environ["OPENBLAS_NUM_THREADS"] = sys.argv[i + 1]

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

#: option set name -> (HiGHS options over the project's, warm start)
CONFIGS: dict[str, tuple[dict[str, Any], bool]] = {
    "dual": ({}, True),  # the project's default: dual simplex from the kept basis
    "primal": ({"simplex_strategy": 4}, True),
    "dual-cold": ({}, False),
    "dual-cold-presolve": ({"presolve": "on"}, False),
    "dual-presolve": ({"presolve": "on"}, True),
    "dual-noscale": ({"simplex_scale_strategy": 0}, True),
    "dual-devex": ({"simplex_dual_edge_weight_strategy": 1}, True),
    # the kept basis moved along the horizon by the steps since the last solve (shifted_basis)
    "dual-shift": ({}, True),
    "primal-shift": ({"simplex_strategy": 4}, True),
    "dual-scale4": ({"simplex_scale_strategy": 4}, True),
    "ipm": ({"solver": "ipm", "run_crossover": "on"}, False),
    "ipm-presolve": ({"solver": "ipm", "run_crossover": "on", "presolve": "on"}, False),
}
#: the option sets that start each solve from the shifted basis
SHIFTED = frozenset({"dual-shift", "primal-shift"})


class _Enough(BaseException):
    """Raised from the recording wrapper once enough solves are recorded."""


def record(spec: str, event: str | None, controller: str, solves: int, workdir: Path) -> Any:
    """The controller's problem, the recorded LPs (QPData, as HiGHS got them) and the control
    step of each (the steps between two solves: the skip rule's gaps)."""
    from _common import bench_network

    from solver.controllers import make_controller
    from solver.plant import RunParams, closed_loop, perfect_forecast
    from solver.plant.params import forecast_for
    from solver.qp.data import QPData
    from solver.swmm import write_event_copy

    net = bench_network(spec, workdir)
    if event is None:
        event = "model" if spec.startswith("scale:") else RunParams().for_network(net).event
    ev = str(event)
    actual = perfect_forecast(net, ev, workdir)
    steer_by = forecast_for(RunParams(event=ev, controller=controller), actual)
    ctl: Any = make_controller(controller, net)
    backend = ctl.problem.backend
    got: list[QPData] = []
    steps: list[int] = []
    step = [0]
    solve, act = backend.solve, ctl.act

    def counting(*args: Any, **kwargs: Any) -> Any:
        step[0] += 1
        return act(*args, **kwargs)

    ctl.act = counting

    def recording(qp: QPData) -> Any:
        if solves and len(got) >= solves:
            raise _Enough
        got.append(
            QPData(
                qp.P, qp.q.copy(), qp.Aeq, qp.beq.copy(), qp.G, qp.h.copy(),
                qp.lb.copy(), qp.ub.copy(), qp.const,
            )
        )  # fmt: skip
        steps.append(step[0])
        return solve(qp)

    backend.solve = recording
    inp = write_event_copy(net.inp_path, workdir / f"{controller}.inp", net.event(ev))
    t0 = time.perf_counter()
    with contextlib.suppress(_Enough):
        closed_loop(net, ctl, inp, steer_by, actual=actual)
    print(f"recorded {len(got)} LPs in {time.perf_counter() - t0:.1f} s", flush=True)
    return ctl.problem, got, steps


def shifted_basis(layout: Any, col: np.ndarray, row: np.ndarray, g: int) -> Any:
    """A HiGHS basis from the statuses ``col``, ``row`` of the last solve moved ``g`` steps
    earlier along the fine horizon: each fine block's step k takes step k+g's statuses (the
    last step's kept where k+g is past it), the dynamics', L1 differences' and fine inequality
    rows' likewise, the coarse tail's kept; the count of basic variables then repaired with
    row slacks from the horizon's end (made nonbasic at their upper bound, or basic)."""
    import highspy

    src = np.arange(col.size)
    for name, b in layout.blocks.items():
        if name.endswith("T"):  # the coarse tail's blocks
            continue
        for k in range(b.steps):
            kk = min(k + g, b.steps - 1)
            src[b.step(k)] = np.arange(b.at(kk), b.at(kk) + b.width)
    rsrc = np.arange(row.size)

    def move(start: int, per: int, n: int) -> None:
        for k in range(n):
            kk = min(k + g, n - 1)
            rsrc[start + k * per : start + (k + 1) * per] = start + kk * per + np.arange(per)

    move(0, layout.nx, layout.N)
    if layout.l1:
        move(layout.eq_l1.start, layout.nu, layout.N)
    move(layout.n_eq, layout.ineq_fine.stop // layout.N, layout.N)
    c, r = col[src], row[rsrc]
    basic = int(highspy.HighsBasisStatus.kBasic)
    excess = int((c == basic).sum() + (r == basic).sum()) - r.size
    if excess > 0:
        r[np.flatnonzero(r == basic)[::-1][:excess]] = int(highspy.HighsBasisStatus.kUpper)
    elif excess < 0:
        r[np.flatnonzero(r != basic)[::-1][:-excess]] = basic
    out = highspy.HighsBasis()
    out.col_status = [highspy.HighsBasisStatus(int(v)) for v in c]
    out.row_status = [highspy.HighsBasisStatus(int(v)) for v in r]
    out.valid = True
    return out


def replay(problem: Any, lps: list[Any], name: str, steps: list[int]) -> dict[str, Any]:
    from solver.qp.highs import HighsBackend

    options, warm = CONFIGS[name]
    b0 = problem.backend
    be = HighsBackend(b0.primal_tol, b0.dual_tol, warm=warm, options=options)
    u0 = problem.layout.blocks["u"].step(0)
    times, iters, objs, first, ok = [], [], [], [], []
    statuses: set[str] = set()
    for i, qp in enumerate(lps):
        t0 = time.perf_counter()
        if name in SHIFTED and i:
            be._update(qp)
            basis = be._h.getBasis()
            col = np.array([int(v) for v in basis.col_status])
            row = np.array([int(v) for v in basis.row_status])
            be._h.setBasis(shifted_basis(problem.layout, col, row, steps[i] - steps[i - 1]))
            sol = be._run()
        else:
            sol = be.solve(qp)
        times.append(time.perf_counter() - t0)
        extra = 0
        if not warm:  # the interior point's and crossover's iterations
            for key in ("ipm_iteration_count", "crossover_iteration_count"):
                extra += max(int(be._h.getInfoValue(key)[1]), 0)
        iters.append(sol.iterations + extra)
        ok.append(sol.ok)
        if not sol.ok:
            statuses.add(sol.status)
        z = sol.z if sol.z is not None else np.full(qp.n, np.nan)
        objs.append(float(qp.q @ z + qp.const))
        first.append(z[u0].copy())
    return {
        "t": np.array(times),
        "it": np.array(iters),
        "obj": np.array(objs),
        "u0": np.array(first),
        "ok": np.array(ok),
        "statuses": statuses,
    }


def describe(lps: list[Any]) -> None:
    qp = lps[0]
    A = qp.Aeq.nnz + qp.G.nnz
    print(
        f"LP: {qp.n:,} columns, {qp.Aeq.shape[0]:,} equality + {qp.G.shape[0]:,} inequality "
        f"rows, {A:,} nonzeros ({A / qp.n:.2f} a column)"
    )
    ch: dict[str, list[int]] = {"beq": [], "h": [], "bounds": [], "cost": []}
    for a, b in zip(lps, lps[1:], strict=False):
        ch["beq"].append(int(np.count_nonzero(a.beq != b.beq)))
        ch["h"].append(int(np.count_nonzero(a.h != b.h)))
        ch["bounds"].append(int(np.count_nonzero((a.lb != b.lb) | (a.ub != b.ub))))
        ch["cost"].append(int(np.count_nonzero(a.q != b.q)))
    if len(lps) > 1:
        print(
            "changed from one solve to the next (median): "
            + ", ".join(f"{k} {int(np.median(v)):,}" for k, v in ch.items())
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--network", default="scale:96", help="astlingen, a .toml, or scale:K")
    ap.add_argument("--event", default=None, help="default: the network's model event")
    ap.add_argument("--controller", default="ccmpc")
    ap.add_argument("--solves", type=int, default=40, help="LPs recorded (0: all)")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--blas-threads", default="0", help="OPENBLAS_NUM_THREADS (0: default)")
    ap.add_argument("--workdir", default=None)
    args = ap.parse_args(argv)
    import tempfile

    names = [c for c in args.configs.split(",") if c]
    for n in names:
        if n not in CONFIGS:
            ap.error(f"unknown option set {n!r}; choose from {', '.join(CONFIGS)}")
    print(f"load average: {', '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    with tempfile.TemporaryDirectory(prefix="ccmpc-highs-") as tmp:
        wd = Path(args.workdir or tmp)
        wd.mkdir(parents=True, exist_ok=True)
        problem, lps, steps = record(args.network, args.event, args.controller, args.solves, wd)
    describe(lps)
    runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for _ in range(args.repeat):
        for n in names:
            runs[n].append(replay(problem, lps, n, steps))
            r = runs[n][-1]
            print(f"  {n}: {np.median(r['t']) * 1e3:.2f} ms median", flush=True)
    ref = runs[names[0]][0]
    scale_u = max(float(np.nanmax(np.abs(ref["u0"]))), 1e-12)
    print()
    print(f"- `python bench/highs_options.py {' '.join(sys.argv[1:] if argv is None else argv)}`")
    print(f"- load average after: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print()
    print(
        "| options | solve med ms | solve p95 ms | total s | iterations med | iterations total |"
        " not optimal | objective max rel diff | first step max rel diff |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n in names:
        t = np.median(np.array([r["t"] for r in runs[n]]), axis=0)
        r = runs[n][0]
        dobj = np.abs(r["obj"] - ref["obj"]) / np.maximum(1.0, np.abs(ref["obj"]))
        du = np.abs(r["u0"] - ref["u0"]).max(axis=1) / scale_u
        print(
            f"| {n} | {np.median(t) * 1e3:.2f} | {np.percentile(t, 95) * 1e3:.2f} | "
            f"{t.sum():.2f} | {np.median(r['it']):.0f} | {r['it'].sum():,} | "
            f"{int((~r['ok']).sum())} | {np.nanmax(dobj):.1e} | {np.nanmax(du):.1e} |"
        )
    for n in names:
        if runs[n][0]["statuses"]:
            print(f"- {n}, not optimal: {', '.join(sorted(runs[n][0]['statuses']))}")
    print(
        "\niterations: simplex, plus the interior point's and crossover's for a cold start; "
        "differences against the first option set, over the steps both solved"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
