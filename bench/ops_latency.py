"""The live step to the reader: from the last observation of a control step to its settings in
``GET /operations/current`` (and on the event stream), while two sweeps run and the API is read.

Starts a real ``ccmpc serve`` (bench/load.py's ``Service``: a temporary database, work folder
and log) with the operations loop on a replay clock (astlingen, CC-MPC, horizon 24) that runs
``300 / --step-wall`` times faster than the wall clock, one forecast covering every step, and:

- ``--sweeps`` sweeps queued at the start (bench/load.py's: four SWMM runs each) on the
  service's ``--workers`` worker processes;
- ``--reads-per-s`` reads spread over 16 threads, each paced, cycling through the Now page's
  reads (``/operations/current``, ``/alarms``, ``/observations/latest``, ``/observations``,
  ``/operations/history``, ``/plans/latest``) and bench/load.py's (``/runs``, a run's traces);
- one listener on ``GET /operations/events`` (server-sent events), if the service has it;
- for each of ``--steps`` control steps: once the replay clock has passed the step's start,
  every tank's volume at that time in one ``POST /observations`` (a SCADA gateway's batch);
  once it is answered, ``/operations/current`` is asked every ``--probe-ms`` ms until it
  shows the step (those probes come on top of the reads).

Prints the latency from sending the step's observations (p50/p95/p99/max) to their answer, to
the step's row (``created_at``, the service's wall clock: the loop's wait and its planning), to
the step in ``/operations/current`` and to its event on the stream; then the reads' rate and
latency. The machine's load average before and after is printed too: the service, its
workers, the readers and this script share the CPUs.

    python bench/ops_latency.py                       # 40 steps, 2 sweeps, 50 reads/s
    python bench/ops_latency.py --steps 80 --step-wall 1.5 --json ops.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import V1, Service, Writes, _pct, _seed, _sweeps, _wait_sweeps  # noqa: E402

NETWORK = "astlingen"
T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)  # the first step (oct2005)
DT = 300.0


def config_toml(horizon: int, tick_s: float, grace_s: float = 280.0) -> str:
    """``grace_s`` is model time: with a fast replay clock the loop must still wait for the
    step's observations (280 s of a 300 s step), or it plans without them."""
    return (
        f'networks = ["{NETWORK}"]\n\n[operations]\nenabled = true\nnetwork = "{NETWORK}"\n'
        f'clock = "replay"\ncontroller = "ccmpc"\nhorizon = {horizon}\ngrace_s = {grace_s:g}\n'
        f"tick_s = {tick_s}\n"
    )


def forecast_csv(inflows: list[str], steps: int, seed: int = 0) -> bytes:
    """An inflow forecast from one step before T0 covering ``steps`` steps (wide layout)."""
    rng = np.random.default_rng(seed)
    mean = 0.3 * rng.uniform(0.8, 1.2, (steps, len(inflows)))
    ref = T0 - timedelta(seconds=DT)
    rows = ["time," + ",".join(f"{w}_mean,{w}_std" for w in inflows)]
    for k in range(steps):
        t = (ref + timedelta(seconds=DT * k)).strftime("%Y-%m-%dT%H:%M:%SZ")
        rows.append(t + "," + ",".join(f"{m!r},{0.2 * m!r}" for m in mean[k].tolist()))
    return ("\n".join(rows) + "\n").encode()


@dataclass
class Reads:
    latency: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    errors: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


def _reader(
    url: str,
    headers: dict[str, str],
    paths: list[tuple[str, str, dict[str, Any] | None]],
    rate: float,
    stop: threading.Event,
    reads: Reads,
    offset: int,
) -> None:
    """``rate`` requests a second (paced; a slow answer is not made up for later)."""
    i = offset
    period = 1.0 / rate
    with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
        nxt = time.perf_counter()
        while not stop.is_set():
            name, path, params = paths[i % len(paths)]
            i += 1
            t0 = time.perf_counter()
            try:
                r = c.get(path, params=params)
                r.read()
                ok = r.status_code < 400
            except httpx.HTTPError:
                ok = False
            dt = time.perf_counter() - t0
            with reads.lock:
                reads.latency[name].append(dt)
                reads.errors += 0 if ok else 1
            nxt = max(nxt + period, time.perf_counter())
            stop.wait(max(0.0, nxt - time.perf_counter()))


def _listener(
    url: str, headers: dict[str, str], stop: threading.Event, seen: dict[str, float], state: dict
) -> None:
    """Every step event's arrival (``time.time()``) by the step's time; ``state['status']``:
    the stream's HTTP status (404: the service has no event stream)."""
    while not stop.is_set():
        try:
            with (
                httpx.Client(base_url=url, headers=headers, timeout=httpx.Timeout(5, read=60)) as c,
                c.stream("GET", f"{V1}/operations/events", params={"network": NETWORK}) as r,
            ):
                state["status"] = r.status_code
                if r.status_code != 200:
                    return
                for line in r.iter_lines():
                    if stop.is_set():
                        return
                    if line.startswith("data:"):
                        data = json.loads(line[5:])
                        if data.get("time"):
                            seen.setdefault(data["time"], time.time())
        except httpx.HTTPError:
            time.sleep(0.2)


def _iso(t: datetime) -> str:
    return t.isoformat()


def run(args: argparse.Namespace) -> dict[str, Any]:
    tmp = tempfile.TemporaryDirectory(prefix="ccmpc-opslat-")
    root = Path(tmp.name) if args.workdir is None else args.workdir
    root.mkdir(parents=True, exist_ok=True)
    cfg = root / "ccmpc.toml"
    cfg.write_text(config_toml(args.horizon, args.tick_s))
    service = Service(root, args.workers, extra=("--config", str(cfg)))
    token = service.token()
    service.start()
    url, headers = service.url, {"Authorization": f"Bearer {token}"}
    load_before = os.getloadavg()
    out: dict[str, Any] = {}
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=60) as c:
            desc = c.get(f"{V1}/networks/{NETWORK}").json()
            tanks = [(t["name"], float(t["max_volume"])) for t in desc["tanks"]]
            run_id = _seed(c)  # a finished run for the traces reads (and a plan)
            up = c.post(
                f"{V1}/forecasts",
                params={"network": NETWORK},
                files={
                    "file": (
                        "ops.csv",
                        forecast_csv(list(desc["inflows"]), args.steps + 2 * args.horizon + 4),
                        "text/csv",
                    )
                },
            )
            up.raise_for_status()
            paths: list[tuple[str, str, dict[str, Any] | None]] = [
                ("operations/current", f"{V1}/operations/current", {"network": NETWORK}),
                ("alarms", f"{V1}/alarms", {"network": NETWORK, "limit": 200}),
                ("observations/latest", f"{V1}/observations/latest", {"network": NETWORK}),
                ("observations", f"{V1}/observations", {"network": NETWORK, "limit": 500}),
                ("operations/history", f"{V1}/operations/history", {"network": NETWORK}),
                ("plans/latest", f"{V1}/plans/latest", {"network": NETWORK}),
                ("runs", f"{V1}/runs", {"limit": 20}),
                (
                    "traces",
                    f"{V1}/runs/{run_id}/traces",
                    {"names": "V_T1,V_T2,cso_T1", "max_points": 2000},
                ),
            ]
            stop = threading.Event()
            reads = Reads()
            events: dict[str, float] = {}
            stream: dict[str, Any] = {}
            nthreads = 16  # paced: each at most one request in flight
            threads = [
                threading.Thread(
                    target=_reader,
                    args=(url, headers, paths, args.reads_per_s / nthreads, stop, reads, i),
                    daemon=True,
                )
                for i in range(nthreads)
            ]
            threads.append(
                threading.Thread(
                    target=_listener, args=(url, headers, stop, events, stream), daemon=True
                )
            )
            writes = Writes()
            _sweeps(c, writes, args.sweeps, args.sweep_controllers.split(","))
            # the replay clock: model time T0 - 1 step at wall w0, 300 model s per step_wall s
            speed = DT / args.step_wall
            start = T0 - timedelta(seconds=DT)
            c.put(f"{V1}/clock", json={"time": _iso(start), "speed": speed}).raise_for_status()
            w0 = time.monotonic()
            for t in threads:
                t.start()
            t_load = time.perf_counter()
            rows: list[dict[str, Any]] = []
            rng = np.random.default_rng(1)
            for k in range(args.steps):
                tk = T0 + timedelta(seconds=DT * k)
                due = w0 + (tk - start).total_seconds() / speed + args.obs_after
                time.sleep(max(0.0, due - time.monotonic()))
                fills = rng.uniform(0.2, 0.6, len(tanks))
                body = {
                    "source": "scada-bench",
                    "observations": [
                        {
                            "time": _iso(tk),
                            "sensor": name,
                            "quantity": "volume",
                            "value": float(f * vmax),
                            "unit": "m3",
                        }
                        for (name, vmax), f in zip(tanks, fills, strict=True)
                    ],
                }
                t_obs, w_obs = time.perf_counter(), time.time()  # the batch is sent
                r = c.post(f"{V1}/observations", params={"network": NETWORK}, json=body)
                r.raise_for_status()
                posted = time.perf_counter() - t_obs
                seen = None
                deadline = t_obs + 30
                while time.perf_counter() < deadline:
                    cur = c.get(f"{V1}/operations/current", params={"network": NETWORK}).json()
                    if cur["time"] is not None and datetime.fromisoformat(cur["time"]) >= tk:
                        seen = time.perf_counter() - t_obs
                        break
                    time.sleep(args.probe_ms / 1000)
                rows.append(
                    {
                        "time": _iso(tk),
                        "obs_wall": w_obs,
                        "current_s": seen,
                        "posted_s": posted,
                        "source": cur.get("source"),
                        "why": (cur.get("inputs") or {}).get("fallback_reason"),
                        # the step planned from this batch: every tank observed at its start
                        "from_batch": all(
                            (cur.get("state") or {}).get(name, {}).get("source") == "observed"
                            and datetime.fromisoformat(cur["state"][name]["time"]) == tk
                            for name, _ in tanks
                        ),
                    }
                )
            time.sleep(1.0)  # the last events
            stop.set()
            for t in threads:
                t.join(30)
            elapsed = time.perf_counter() - t_load
            hist = c.get(
                f"{V1}/operations/history", params={"network": NETWORK, "limit": 500}
            ).json()
            created = {
                s["time"]: datetime.fromisoformat(s["created_at"]).timestamp()
                for s in hist["steps"]["items"]
            }
            sweep_state = _wait_sweeps(c, writes, timeout=300)
    finally:
        load_after = os.getloadavg()
        service.stop()
        if args.workdir is None:
            tmp.cleanup()
    for row in rows:
        made = created.get(row["time"])
        row["row_s"] = None if made is None else made - row["obs_wall"]
        ev = events.get(row["time"])
        row["event_s"] = None if ev is None else ev - row["obs_wall"]
    lat = [x for r in reads.latency.values() for x in r]
    out = {
        "steps": rows,
        "stream_status": stream.get("status"),
        "reads": sum(len(v) for v in reads.latency.values()),
        "reads_per_s": sum(len(v) for v in reads.latency.values()) / elapsed,
        "read_errors": reads.errors,
        "read_p50_ms": 1000 * _pct(sorted(lat), 50),
        "read_p95_ms": 1000 * _pct(sorted(lat), 95),
        "read_p99_ms": 1000 * _pct(sorted(lat), 99),
        "per_read": {
            k: {
                "n": len(v),
                "p50_ms": 1000 * _pct(sorted(v), 50),
                "p99_ms": 1000 * _pct(sorted(v), 99),
            }
            for k, v in sorted(reads.latency.items())
        },
        "sweep_state": {str(k): v for k, v in sweep_state.items()},
        "load_before": load_before,
        "load_after": load_after,
        "cpus": os.cpu_count(),
    }
    return out


def _stats(xs: list[float | None]) -> str:
    got = sorted(x for x in xs if x is not None)
    missing = sum(1 for x in xs if x is None)
    if not got:
        return f"| - | - | - | - | {missing} |"
    return (
        f"| {1000 * _pct(got, 50):.0f} | {1000 * _pct(got, 95):.0f} | {1000 * _pct(got, 99):.0f} "
        f"| {1000 * max(got):.0f} | {missing} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40, help="control steps [40]")
    ap.add_argument("--step-wall", type=float, default=2.0, help="wall s per 300 s step [2]")
    ap.add_argument("--obs-after", type=float, default=0.1, help="wall s after the step's start")
    ap.add_argument("--reads-per-s", type=float, default=50.0, help="background reads [50]")
    ap.add_argument("--probe-ms", type=float, default=20.0, help="current's probe interval")
    ap.add_argument("--sweeps", type=int, default=2)
    ap.add_argument("--sweep-controllers", default="static,bc,efd")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=24)
    ap.add_argument("--tick-s", type=float, default=0.2, help="[operations] tick_s [0.2]")
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    res = run(args)
    rows = res["steps"]
    lb, la = res["load_before"], res["load_after"]
    print(
        f"{len(rows)} steps, one every {args.step_wall:g} s wall, {args.sweeps} sweeps on "
        f"{args.workers} workers, {res['reads']} reads ({res['reads_per_s']:.1f}/s) on "
        f"{res['cpus']} CPUs; load average {lb[0]:.2f} before, {la[0]:.2f} after"
    )
    print("| from the last observation sent to | p50 ms | p95 ms | p99 ms | max ms | missing |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    print("| its answer (POST /observations) " + _stats([r["posted_s"] for r in rows]))
    print("| the step's row (created_at) " + _stats([r["row_s"] for r in rows]))
    print("| the step in /operations/current " + _stats([r["current_s"] for r in rows]))
    ev = "the step's event" + ("" if res["stream_status"] == 200 else " (no stream)")
    print(f"| {ev} " + _stats([r["event_s"] for r in rows]))
    print(
        f"steps planned from their own batch: {sum(r['from_batch'] for r in rows)} of {len(rows)}"
    )
    sources = sorted({f"{r['source']}" + (f" ({r['why']})" if r["why"] else "") for r in rows})
    print(f"step sources: {', '.join(sources)}; sweeps: {sorted(set(res['sweep_state'].values()))}")
    print(
        f"reads: p50 {res['read_p50_ms']:.0f} ms, p95 {res['read_p95_ms']:.0f} ms, "
        f"p99 {res['read_p99_ms']:.0f} ms, errors {res['read_errors']}"
    )
    for k, v in res["per_read"].items():
        print(f"  {k:<22} {v['n']:>5} p50 {v['p50_ms']:7.1f} ms  p99 {v['p99_ms']:7.1f} ms")
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2))
    p99 = _pct(sorted(r["current_s"] for r in rows if r["current_s"] is not None), 99)
    print(f"target p99 <= 1 s: {'met' if p99 <= 1.0 else 'NOT met'} ({p99:.3f} s)")


if __name__ == "__main__":
    main()
