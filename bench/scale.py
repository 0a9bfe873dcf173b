"""How the controllers' cost grows with the size of the network: generated networks of K tanks.

For each K (``--tanks 6,24,96``) it writes a SWMM 5 model in SI units (:func:`network_inp`): a
binary tree of K storage units, each drained by a controlled bottom orifice into the pipe to its
parent tank, the root's into the treatment plant's outfall through a conduit whose ``MaxFlow``
is the plant's capacity; one catchment with rain per tank (a few gauges, one storm), and on every
fourth tank's inflow pipe a junction with a weir to an outfall of the river (a pipe CSO). Each model
goes through ``ccmpc network init`` and ``ccmpc network check`` (fresh interpreters, timed), then,
each in a fresh process (its peak resident memory is that process's ``ru_maxrss``): a bare
uncontrolled SWMM run of the model's period (open, step 300 s, close) and the closed loop of
every controller (``--controllers static,mpc,ccmpc``, the default formulation, the perfect
forecast recorded once per model). It prints per K and controller: the LP (columns, rows,
nonzeros), the solves, the solve median and p95 (``Action.solve_time``), the closed loop's wall
time against the bare SWMM run, the CSO and WWTP volume (a sanity check), the peak memory,
the time inside HiGHS's ``run()`` and the loop's floor with this solver: SWMM's steps plus
those runs against the bare SWMM run (what no Python around the solver could go below).

    python bench/scale.py [--tanks 6,24,96] [--controllers static,mpc,ccmpc] [--hours 12]
    python bench/scale.py --blas-threads 0     # OpenBLAS's own default threads (project: 1)
    python bench/scale.py --blas-threads 0,1   # both, alternated run by run
    python bench/scale.py --set solver=piqp --set tail_steps=6   # MPCSettings fields changed

Targets (issue 30): the solve median at K = 96 at most 16x that at K = 6, the closed loop at
K = 96 within 10x the bare SWMM run, peak memory under 1 GB.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import queue
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: tank levels of the tree: each level up is this much higher (m), a tank this deep (m)
LEVEL_DROP, TANK_DEPTH = 5.0, 3.0


def _parent(i: int) -> int:
    """The tank that tank ``i`` (1-based, heap order) drains to; 0 for the root."""
    return i // 2


def _level(i: int) -> int:
    return int(math.floor(math.log2(i)))


def _subtree(i: int, k: int) -> int:
    """The number of tanks in the subtree of tank ``i`` (itself included)."""
    n, lo, hi = 0, i, i
    while lo <= k:
        n += min(hi, k) - lo + 1
        lo, hi = 2 * lo, 2 * hi + 1
    return n


def network_inp(k: int, hours: float = 12.0) -> str:
    """A SWMM 5 model (CMS) of ``k`` tanks in a binary tree (see the module text)."""
    if k < 1:
        raise ValueError(f"the network needs at least one tank, got {k}")
    gauges = max(1, k // 24)
    end_h = int(hours)
    opts = f"""[TITLE]
;;bench/scale.py: {k} storage units in a binary tree, controlled orifices, a plant with a
;;capacity limit, pipe CSOs to the river (SI units, a {end_h}-hour storm run)

[OPTIONS]
FLOW_UNITS           CMS
INFILTRATION         HORTON
FLOW_ROUTING         DYNWAVE
LINK_OFFSETS         DEPTH
MIN_SLOPE            0
ALLOW_PONDING        NO
SKIP_STEADY_STATE    NO
START_DATE           06/01/2020
START_TIME           00:00:00
REPORT_START_DATE    06/01/2020
REPORT_START_TIME    00:00:00
END_DATE             06/{1 + end_h // 24:02d}/2020
END_TIME             {end_h % 24:02d}:00:00
SWEEP_START          01/01
SWEEP_END            12/31
DRY_DAYS             0
REPORT_STEP          00:05:00
WET_STEP             00:01:00
DRY_STEP             00:05:00
ROUTING_STEP         0:00:10
INERTIAL_DAMPING     PARTIAL
NORMAL_FLOW_LIMITED  BOTH
FORCE_MAIN_EQUATION  H-W
VARIABLE_STEP        0.75
LENGTHENING_STEP     0
MIN_SURFAREA         1.14
MAX_TRIALS           8
HEAD_TOLERANCE       0.0015
SYS_FLOW_TOL         5
LAT_FLOW_TOL         5
MINIMUM_STEP         0.5
THREADS              1

[EVAPORATION]
CONSTANT         0.0
DRY_ONLY         NO
"""
    top = _level(k)  # the highest level's index
    base = 100.0

    def bottom(i: int) -> float:  # a tank's invert: the root lowest
        return base + LEVEL_DROP * _level(i)

    rg = ["[RAINGAGES]", ";;Name Format Interval SCF Source"]
    rg += [f"G{g + 1} INTENSITY 0:05 1.0 TIMESERIES STORM{g + 1}" for g in range(gauges)]
    sub = ["[SUBCATCHMENTS]", ";;Name RainGage Outlet Area %Imperv Width %Slope CurbLen"]
    sar = ["[SUBAREAS]", ";;Sub N-Imperv N-Perv S-Imperv S-Perv PctZero RouteTo"]
    inf = ["[INFILTRATION]", ";;Sub MaxRate MinRate Decay DryTime MaxInfil"]
    jun = ["[JUNCTIONS]", ";;Name Elevation MaxDepth InitDepth SurDepth Aponded"]
    outf = ["[OUTFALLS]", ";;Name Elevation Type Stage Gated"]
    sto = ["[STORAGE]", ";;Name Elev MaxDepth InitDepth Shape Curve N/A Fevap"]
    con = ["[CONDUITS]", ";;Name From To Length Roughness InOffset OutOffset InitFlow MaxFlow"]
    ori = ["[ORIFICES]", ";;Name From To Type Offset Qcoeff Gated CloseTime"]
    wei = ["[WEIRS]", ";;Name From To Type CrestHt Qcoeff Gated EndCon EndCoeff"]
    xs = ["[XSECTIONS]", ";;Link Shape Geom1 Geom2 Geom3 Geom4 Barrels"]
    cur = ["[CURVES]", ";;Name Type Depth Area"]
    ts = ["[TIMESERIES]", ";;Name Date Time Value"]
    outf.append(f"WWTP {base - 6.0:.1f} FREE NO")
    area_total = 0.0
    for i in range(1, k + 1):
        n_sub = _subtree(i, k)
        b = bottom(i)
        area = 400.0 + 100.0 * ((i * 37) % 7)  # m2: 400..1000, varied
        ha = 10.0 + (i * 13) % 15  # catchment ha: 10..24
        area_total += ha
        side = min(0.25 * math.sqrt(n_sub), 1.5)  # the orifice grows with what it drains
        g = 1 + (i - 1) % gauges
        sto.append(f"T{i} {b:.1f} {TANK_DEPTH} 0 TABULAR CT{i} 0 0")
        cur += [f"CT{i} Storage 0 {area:.0f}", f"CT{i} {TANK_DEPTH} {area:.0f}"]
        # the tank's outlet: orifice -> junction -> conduit to the parent tank (or the plant)
        jun.append(f"J{i} {b - 1.0:.1f} 2 0 0 0")
        ori.append(f"O{i} T{i} J{i} SIDE 0 0.65 NO 0")
        xs.append(f"O{i} RECT_CLOSED {side:.3f} {side:.3f} 0 0")
        if i == 1:
            con.append(f"C{i} J{i} WWTP 300 0.013 0 0 0 PLANT_MAXFLOW")
        else:
            con.append(f"C{i} J{i} T{_parent(i)} 200 0.013 0 0 0 0")
        xs.append(f"C{i} CIRCULAR {max(1.0, 1.3 * side):.2f} 0 0 0 1")
        # the catchment: straight onto the tank, or through a pipe with a CSO weir (every 4th)
        if i % 4 == 0:
            jun.append(f"K{i} {b + 4.0:.1f} 3 0 0 0")
            con.append(f"P{i} K{i} T{i} 150 0.013 0 0 0 0")
            xs.append(f"P{i} CIRCULAR 0.6 0 0 0 1")
            wei.append(f"W{i} K{i} R{i} TRANSVERSE 0.45 1.84 NO 0 0")
            outf.append(f"R{i} {b + 2.0:.1f} FREE NO")  # one inlet per outfall (SWMM)
            xs.append(f"W{i} RECT_OPEN 1.0 2.0 0 0")
            outlet = f"K{i}"
        else:
            outlet = f"T{i}"
        sub.append(f"S{i} G{g} {outlet} {ha:.1f} 60 {100 * math.sqrt(ha):.0f} 1.0 0")
        sar.append(f"S{i} 0.013 0.1 1.5 5 25 OUTLET")
        inf.append(f"S{i} 50 5 4 7 0")
    # the plant takes about what the whole network sends in a moderate rain
    plant = 0.08 * area_total / 10.0
    con = [ln.replace("PLANT_MAXFLOW", f"{plant:.3f}") for ln in con]
    # one storm per gauge, shifted by 10 minutes from gauge to gauge; dry after it
    for g in range(gauges):
        shift = 2 * (g % 4)
        prof = [0, 5, 15, 35, 60, 90, 75, 60, 45, 30, 20, 15, 10, 8, 5, 3, 0]
        for j, v in enumerate([0] * shift + prof):
            m = 30 + 5 * j
            ts.append(f"STORM{g + 1} {m // 60}:{m % 60:02d} {v}")
    tail = ["[REPORT]", "INPUT NO", "CONTROLS NO", "NODES ALL", "LINKS ALL"]
    del top
    parts = [opts, rg, sub, sar, inf, jun, outf, sto, con, ori, wei, xs, cur, ts, tail]
    text = []
    for p in parts:
        text.append(p if isinstance(p, str) else "\n".join(p) + "\n")
    return "\n".join(text)


# ------------------------------------------------------------------------------ the steps
def _cli(*args: str) -> tuple[float, subprocess.CompletedProcess[str]]:
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "backend.cli", *args], capture_output=True, text=True, check=False
    )
    return time.perf_counter() - t0, r


def _bare(task: tuple[str, str], q: Any) -> None:
    """A bare uncontrolled SWMM run of the model's event copy, in this (fresh) process."""
    toml, workdir = task
    from pyswmm import Simulation

    from solver.network import load_network
    from solver.swmm import write_event_copy

    net = load_network(toml)
    inp = write_event_copy(net.inp_path, Path(workdir) / "bare.inp", net.event("model"))
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        with Simulation(str(inp), str(inp.with_suffix(".rpt")), str(inp.with_suffix(".out"))) as s:
            s.step_advance(int(net.dt))
            for _ in s:
                pass
        walls.append(time.perf_counter() - t0)
        inp.with_suffix(".out").unlink(missing_ok=True)
    walls.sort()
    q.put(
        {"wall_s": walls[1], "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    )


def _loop(task: tuple[str, str, str, dict[str, Any]], q: Any) -> None:
    """One closed loop of ``controller`` in this (fresh) process, as ``solver.plant.run`` makes
    it (the default formulation, the forecast of the default RunParams; ``options``: MPCSettings
    fields over the formulation's, ``--set``); the controller's build and the perfect forecast
    are not timed."""
    toml, controller, workdir, options = task
    import numpy as np
    from _common import highs_run_timer

    from solver.controllers import make_controller
    from solver.network import load_network
    from solver.plant import RunParams, closed_loop, perfect_forecast
    from solver.plant.params import forecast_for
    from solver.swmm import write_event_copy

    net = load_network(toml)
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    actual = perfect_forecast(net, "model", wd)
    steer_by = forecast_for(RunParams(network=toml, event="model", controller=controller), actual)
    t0 = time.perf_counter()
    ctl: Any = make_controller(controller, net, **(options if controller != "static" else {}))
    build = time.perf_counter() - t0
    retried = [0]
    act = ctl.act

    def counting(*args: Any, **kwargs: Any) -> Any:
        action = act(*args, **kwargs)
        retried[0] += action.solver is not None and action.solver.retried
        return action

    ctl.act = counting
    inp = write_event_copy(net.inp_path, wd / f"{controller}.inp", net.event("model"))
    in_run = highs_run_timer()  # the time inside HiGHS's run()
    r = closed_loop(net, ctl, inp, steer_by, actual=actual)
    solved = r.traces["solved"] > 0
    st = r.traces["solve_time"][solved]
    out: dict[str, Any] = {
        "loop_s": r.timings["wall_s"],
        "build_s": build,
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "steps": int(r.timings["steps"]),
        "solves": int(r.timings["solves"]),
        "solver_s": r.timings["solver_s"],
        "highs_s": in_run[0],
        "swmm_s": r.timings["swmm_s"],
        "solve_med": float(np.median(st)) if st.size else math.nan,
        "solve_p95": float(np.percentile(st, 95)) if st.size else math.nan,
        "fallbacks": int(r.timings.get("fallbacks", 0)),
        "retried": retried[0],
        "traces": _traces_hash(r.traces),
        "cso": r.kpis.total,
        "wwtp": r.kpis.wwtp,
    }
    p = getattr(ctl, "problem", None)
    if p is not None:
        out["lp"] = (p.nz, p.Aeq.shape[0] + p.G.shape[0], p.Aeq.nnz + p.G.nnz)
    q.put(out)


def _traces_hash(traces: dict[str, Any]) -> str:
    """A short hash of every trace but the times (settings, volumes, flows, plans): equal
    hashes, bit-identical runs."""
    import hashlib

    import numpy as np

    h = hashlib.sha256()
    for key in sorted(traces):
        if "time" not in key:
            h.update(key.encode())
            h.update(np.ascontiguousarray(traces[key]).tobytes())
    return h.hexdigest()[:10]


def _guarded(target: Any, task: Any, q: Any, blas_threads: int) -> None:
    """``target(task, q)``; an exception is put on ``q`` as its traceback. ``blas_threads``:
    OpenBLAS's threads in this fresh process (the solver's setting ``CCMPC_BLAS_THREADS``,
    set before numpy is imported; 0: the library's default)."""
    os.environ["CCMPC_BLAS_THREADS"] = str(blas_threads)
    os.environ.pop("OPENBLAS_NUM_THREADS", None)
    if blas_threads > 0:
        os.environ["OPENBLAS_NUM_THREADS"] = str(blas_threads)
    try:
        target(task, q)
    except BaseException:  # noqa: BLE001 - reported to the parent, which stops
        import traceback

        q.put({"error": traceback.format_exc()})


#: OpenBLAS threads in the children (0: the library's default); set by --blas-threads
BLAS_THREADS = [1]


def _in_child(target: Any, task: Any, blas_threads: int | None = None) -> dict[str, Any]:
    """``target(task, q)`` in a fresh interpreter; its result, or RuntimeError with its
    traceback."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    threads = BLAS_THREADS[0] if blas_threads is None else blas_threads
    p = ctx.Process(target=_guarded, args=(target, task, q, threads))
    p.start()
    out: dict[str, Any] | None = None
    while out is None:
        try:
            out = q.get(timeout=5.0)
        except queue.Empty:
            if not p.is_alive():
                raise RuntimeError(
                    f"{target.__name__}{task}: the process ended with no result"
                ) from None
    p.join()
    if "error" in out:
        raise RuntimeError(f"{target.__name__}{task} failed:\n{out['error']}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tanks", default="6,24,96", help="comma-separated K")
    ap.add_argument("--controllers", default="static,mpc,ccmpc")
    ap.add_argument("--hours", type=float, default=12.0, help="the model's simulated period")
    ap.add_argument("--workdir", default=None, help="kept if given; default a temporary one")
    ap.add_argument(
        "--blas-threads",
        default="1",
        help="OpenBLAS's threads in the timed processes (CCMPC_BLAS_THREADS: default 1, as the "
        "project sets it; 0: the library's own); a comma list runs each controller once per "
        "value, alternated",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an MPCSettings field for the MPC controllers (e.g. solver=piqp, tail_steps=6); "
        "repeatable",
    )
    args = ap.parse_args(argv)
    try:
        options = _settings(args.set)
    except ValueError as e:
        ap.error(str(e))
    threads = [int(x) for x in str(args.blas_threads).split(",") if x]
    BLAS_THREADS[0] = threads[0]
    sizes = [int(x) for x in args.tanks.split(",") if x]
    controllers = [c for c in args.controllers.split(",") if c]
    t_start = time.perf_counter()
    load0 = _load()
    with tempfile.TemporaryDirectory(prefix="ccmpc-scale-") as tmp:
        root = Path(args.workdir) if args.workdir else Path(tmp)
        rows: list[list[str]] = []
        summary: dict[tuple[int, str], dict[str, Any]] = {}
        for k in sizes:
            folder = root / f"k{k}"
            folder.mkdir(parents=True, exist_ok=True)
            inp = folder / f"scale{k}.inp"
            inp.write_text(network_inp(k, args.hours), encoding="utf-8")
            toml = folder / f"scale{k}.toml"
            t_init, r = _cli("network", "init", str(inp), "--out", str(toml), "--force")
            if r.returncode != 0:
                print(f"K={k}: network init failed:\n{r.stdout}\n{r.stderr}")
                return 1
            t_check, r = _cli("network", "check", str(toml))
            if r.returncode != 0:
                print(f"K={k}: network check failed:\n{r.stdout}\n{r.stderr}")
                return 1
            bare = _in_child(_bare, (str(toml), str(folder)))
            summary[(k, "bare")] = bare
            print(
                f"K={k}: init {t_init:.2f} s, check {t_check:.2f} s, bare SWMM "
                f"{bare['wall_s']:.3f} s (peak {bare['peak_mib']:.0f} MiB)",
                flush=True,
            )
            for c, bt in [(c, bt) for c in controllers for bt in threads]:
                res = _in_child(_loop, (str(toml), c, str(folder / "work"), options), bt)
                label = c if len(threads) == 1 else f"{c} (blas {bt or 'default'})"
                if bt == threads[0]:
                    summary[(k, c)] = res
                lp = res.get("lp")
                rows.append(
                    [
                        str(k),
                        label,
                        "-" if lp is None else f"{lp[0]:,} x {lp[1]:,} ({lp[2]:,} nnz)",
                        f"{res['solves']} / {res['steps']}",
                        _ms(res["solve_med"]),
                        _ms(res["solve_p95"]),
                        f"{res['loop_s']:.2f}",
                        f"{res['loop_s'] / bare['wall_s']:.2f}",
                        f"{res['peak_mib']:.0f}",
                        f"{res['retried']} / {res['fallbacks']}",
                        f"{res['solver_s']:.2f}",
                        f"{res['highs_s']:.2f}",
                        f"{(res['swmm_s'] + res['highs_s']) / bare['wall_s']:.2f}",
                        f"{res['build_s']:.2f}",
                        f"{res['cso']:,.0f}",
                        f"{res['wwtp']:,.0f}",
                        res["traces"],
                    ]
                )
                x = res["loop_s"] / bare["wall_s"]
                print(
                    f"  {label}: loop {res['loop_s']:.2f} s ({x:.2f}x), "
                    f"solve median {_ms(res['solve_med'])} ms, peak {res['peak_mib']:.0f} MiB",
                    flush=True,
                )
    print()
    print(f"- command: `python bench/scale.py {' '.join(sys.argv[1:] if argv is None else argv)}`")
    print(f"- load average before the run: {load0}")
    print(f"- OpenBLAS threads: {', '.join(str(t) if t else 'the default' for t in threads)}")
    if options:
        print(f"- MPCSettings changed: {', '.join(f'{k} = {v!r}' for k, v in options.items())}")
    print()
    head = (
        "| K | run | LP columns x rows | solves / steps | solve med ms | solve p95 ms | "
        "closed loop s | x bare SWMM | peak MiB | retried / fallbacks | solver s | "
        "HiGHS run s | floor x bare SWMM | build s | "
        "CSO m3 | WWTP m3 | traces |"
    )
    print(head)
    print(
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        " ---: | ---: | ---: | ---: | --- |"
    )
    for k in sizes:
        b = summary[(k, "bare")]
        print(
            f"| {k} | bare SWMM | - | - | - | - | {b['wall_s']:.2f} | 1.00 | {b['peak_mib']:.0f} |"
            " - | - | - | - | - | - | - | - |"
        )
        for r_ in rows:
            if r_[0] == str(k):
                print("| " + " | ".join(r_) + " |")
    print()
    for c in controllers:
        if c == "static" or (sizes[0], c) not in summary or (sizes[-1], c) not in summary:
            continue
        lo, hi = summary[(sizes[0], c)], summary[(sizes[-1], c)]
        ratio = hi["solve_med"] / lo["solve_med"]
        loop = hi["loop_s"] / summary[(sizes[-1], "bare")]["wall_s"]
        floor = (hi["swmm_s"] + hi["highs_s"]) / summary[(sizes[-1], "bare")]["wall_s"]
        growth = (  # the growth with K needs two sizes
            f"solve median at K={sizes[-1]} {ratio:.1f}x that at K={sizes[0]} (target <= "
            f"{sizes[-1] / sizes[0]:.0f}x); "
            if sizes[-1] != sizes[0]
            else ""
        )
        print(
            f"- {c}: {growth}closed loop at K={sizes[-1]} {loop:.1f}x bare SWMM "
            f"(target <= 10x; its floor, SWMM and HiGHS's run()s alone, {floor:.1f}x); "
            f"peak {max(summary[(k, c)]['peak_mib'] for k in sizes):.0f} MiB "
            "(target < 1024)"
        )
    print(f"- load average after the run: {_load()}; total {time.perf_counter() - t_start:.0f} s")
    return 0


def _settings(pairs: list[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` as MPCSettings fields: a number where the value reads as one."""
    from dataclasses import fields

    from solver.qp.settings import MPCSettings

    known = {f.name for f in fields(MPCSettings)}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or key not in known:
            raise ValueError(f"--set {pair!r}: expected FIELD=VALUE with an MPCSettings field")
        value: Any = raw
        for kind in (int, float):
            try:
                value = kind(raw)
                break
            except ValueError:
                continue
        out[key] = value
    return out


def _ms(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x * 1e3:.2f}"


def _load() -> str:
    try:
        return ", ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


if __name__ == "__main__":
    raise SystemExit(main())
