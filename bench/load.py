"""Load on a real ``ccmpc serve``: concurrent readers of the dashboard's API while forecasts are
uploaded, plans made and two small sweeps run; then every accepted write is looked up again.

Starts the service on 127.0.0.1 (a free port, a temporary database and work directory, its log
kept there) unless ``--url`` and ``--token`` name a running one. Seeds one forecast, one plan
and one finished run, then for ``--duration`` seconds:

- ``--readers`` threads, each with its own keep-alive connection, cycle through the reads the
  dashboard makes: ``/runs``, ``/runs/{id}``, ``/runs/{id}/traces`` (three series at the
  dashboard's 2,000 points), ``/plans/latest``, ``/forecasts``, ``/jobs``;
- one writer uploads a new forecast every ``--upload-every`` seconds and makes a plan after
  every third upload;
- two sweeps (a grid over the static, BC and EFD controllers on oct2005 and its reference MPC
  run: four SWMM runs each) are queued at the start and run on the service's worker processes.

Afterwards it waits for the sweeps, checks that every write answered 201/202 is there (each
forecast byte for byte, each plan, each sweep with all its members done), optionally after a
restart of the service (``--restart``), and that the token is nowhere in the service's log.
Prints a table (requests, errors, p50/p95/p99/max latency per read) and, with ``--json``, writes
the figures. Timings are the client's (request sent to body read), on whatever else the machine
is doing: the service, its workers' SWMM runs and this script share the CPUs.

    python bench/load.py                       # 20 s, 8 readers
    python bench/load.py --duration 60 --readers 16 --restart --json load.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import socket
import statistics
import subprocess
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

V1 = "/api/v1"
INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
REF = datetime(2005, 10, 19, tzinfo=UTC)  # the oct2005 event's start
STATE = dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 100.0)


def forecast_csv(seed: int, steps: int = 48) -> bytes:
    """A distinct inflow forecast (wide layout) from ``seed``."""
    rng = np.random.default_rng(seed)
    mean = 0.2 * (1.0 + rng.random((steps, len(INFLOWS))))
    rows = ["time," + ",".join(f"{w}_mean,{w}_std" for w in INFLOWS)]
    for k in range(steps):
        t = (REF + timedelta(seconds=300 * k)).strftime("%Y-%m-%dT%H:%M:%SZ")
        rows.append(t + "," + ",".join(f"{m!r},{0.1 * m!r}" for m in mean[k].tolist()))
    return ("\n".join(rows) + "\n").encode()


# --- the service ---------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cli(*args: str, cwd: Path) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return out.stdout.strip()


class Service:
    """``ccmpc serve`` in a temporary directory (its database, work files and log)."""

    def __init__(self, root: Path, workers: int, extra: tuple[str, ...] = ()) -> None:
        self.root, self.workers, self.extra = root, workers, extra  # extra: more serve options
        self.db = root / "load.db"
        self.log = root / "serve.log"
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def token(self) -> str:
        return _cli(
            "token",
            "create",
            "--create",
            "--name",
            "load",
            "--scope",
            "write",
            "--db",
            str(self.db),
            cwd=self.root,
        )

    def start(self) -> None:
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "backend.cli",
                    "serve",
                    "--db",
                    str(self.db),
                    "--port",
                    str(self.port),
                    "--workers",
                    str(self.workers),
                    "--workdir",
                    str(self.root / "work"),
                    *self.extra,
                ],
                cwd=self.root,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}{V1}/health/ready", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                raise RuntimeError(f"the service exited:\n{self.log.read_text()[-3000:]}")
            time.sleep(0.2)
        raise RuntimeError(f"the service did not become ready:\n{self.log.read_text()[-3000:]}")

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)


# --- the load ------------------------------------------------------------------------------------


@dataclass
class Writes:
    forecasts: dict[int, str] = field(default_factory=dict)  # id -> SHA-256 of the bytes sent
    plans: list[int] = field(default_factory=list)
    sweeps: dict[int, int] = field(default_factory=dict)  # id -> members
    refused: dict[int, int] = field(default_factory=lambda: defaultdict(int))  # status -> count
    errors: list[str] = field(default_factory=list)


@dataclass
class Reads:
    latency: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    status: dict[str, dict[int, int]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(int))
    )
    failures: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # no response
    lock: threading.Lock = field(default_factory=threading.Lock)


def _seed(c: httpx.Client) -> int:
    """One forecast, one plan and one finished run for the readers; returns the run's id."""
    up = c.post(f"{V1}/forecasts", files={"file": ("seed.csv", forecast_csv(0), "text/csv")})
    up.raise_for_status()
    c.post(f"{V1}/plans", json={"volumes": STATE}).raise_for_status()
    run = c.post(f"{V1}/runs", json={"controller": "static"})
    run.raise_for_status()
    job = run.json()["id"]
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        status = c.get(f"{V1}/jobs/{job}").json()["status"]
        if status == "done":
            return int(job)
        if status in ("failed", "cancelled"):
            raise RuntimeError(f"the seed run {job} is {status}")
        time.sleep(0.3)
    raise RuntimeError("the seed run did not finish")


def _reader(
    url: str, headers: dict[str, str], run_id: int, stop: threading.Event, reads: Reads, offset: int
) -> None:
    paths = [
        ("runs", f"{V1}/runs", {"limit": 20}),
        ("run", f"{V1}/runs/{run_id}", None),
        ("traces", f"{V1}/runs/{run_id}/traces", {"names": "V_T1,V_T2,cso_T1", "max_points": 2000}),
        ("plans/latest", f"{V1}/plans/latest", None),
        ("forecasts", f"{V1}/forecasts", {"limit": 20}),
        ("jobs", f"{V1}/jobs", {"limit": 20}),
    ]
    i = offset
    with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
        while not stop.is_set():
            name, path, params = paths[i % len(paths)]
            i += 1
            t0 = time.perf_counter()
            try:
                r = c.get(path, params=params)
                r.read()
            except httpx.HTTPError:
                with reads.lock:
                    reads.failures[name] += 1
                continue
            dt = time.perf_counter() - t0
            with reads.lock:
                reads.latency[name].append(dt)
                reads.status[name][r.status_code] += 1


def _writer(
    url: str, headers: dict[str, str], stop: threading.Event, writes: Writes, every: float
) -> None:
    seed = 1
    with httpx.Client(base_url=url, headers=headers, timeout=60) as c:
        while not stop.is_set():
            data = forecast_csv(seed)
            try:
                r = c.post(f"{V1}/forecasts", files={"file": (f"f{seed}.csv", data, "text/csv")})
                if r.status_code == 201:
                    writes.forecasts[r.json()["id"]] = hashlib.sha256(data).hexdigest()
                else:
                    writes.refused[r.status_code] += 1
                if seed % 3 == 0:
                    p = c.post(f"{V1}/plans", json={"volumes": STATE})
                    if p.status_code == 201:
                        writes.plans.append(p.json()["id"])
                    else:
                        writes.refused[p.status_code] += 1
            except httpx.HTTPError as exc:
                writes.errors.append(f"{type(exc).__name__}: {exc}")
            seed += 1
            stop.wait(every)


def _sweeps(c: httpx.Client, writes: Writes, n: int, controllers: list[str]) -> None:
    for i in range(n):
        r = c.post(
            f"{V1}/sweeps",
            json={
                "family": "grid",
                "name": f"load {i + 1}",
                "axes": {"controller": controllers},
            },
        )
        if r.status_code == 202:
            writes.sweeps[r.json()["id"]] = len(r.json()["members"])
        else:
            writes.refused[r.status_code] += 1


def _wait_sweeps(c: httpx.Client, writes: Writes, timeout: float) -> dict[int, str]:
    deadline = time.monotonic() + timeout
    state: dict[int, str] = {}
    while time.monotonic() < deadline:
        state = {i: c.get(f"{V1}/sweeps/{i}").json()["status"] for i in writes.sweeps}
        if all(s not in ("queued", "running") for s in state.values()):
            break
        time.sleep(0.5)
    return state


def verify(c: httpx.Client, writes: Writes) -> list[str]:
    """Every accepted write, looked up again: what is missing or different."""
    lost = []
    for fid, digest in writes.forecasts.items():
        r = c.get(f"{V1}/forecasts/{fid}/raw")
        if r.status_code != 200 or hashlib.sha256(r.content).hexdigest() != digest:
            lost.append(f"forecast {fid}: {r.status_code}")
    for pid in writes.plans:
        if (r := c.get(f"{V1}/plans/{pid}")).status_code != 200:
            lost.append(f"plan {pid}: {r.status_code}")
    for sid, members in writes.sweeps.items():
        r = c.get(f"{V1}/sweeps/{sid}")
        if r.status_code != 200 or len(r.json()["members"]) != members:
            lost.append(f"sweep {sid}: {r.status_code}")
            continue
        for m in r.json()["members"]:
            if m["status"] != "done":
                lost.append(f"sweep {sid} member {m['id']}: {m['status']} {m['error']}")
    return lost


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    if len(values) == 1:
        return values[0]
    return statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1]


def run_load(
    *,
    duration: float,
    readers: int,
    upload_every: float,
    sweeps: int,
    sweep_controllers: list[str],
    workers: int,
    restart: bool,
    url: str | None = None,
    token: str | None = None,
    workdir: Path | None = None,
) -> dict[str, Any]:
    wall0 = time.perf_counter()
    tmp = None
    service = None
    if url is None:
        if workdir is None:
            tmp = tempfile.TemporaryDirectory(prefix="ccmpc-load-")
            workdir = Path(tmp.name)
        workdir.mkdir(parents=True, exist_ok=True)
        service = Service(workdir, workers)
        token = service.token()
        service.start()
        url = service.url
    assert token is not None
    headers = {"Authorization": f"Bearer {token}"}
    try:
        phases: dict[str, float] = {"start_s": time.perf_counter() - wall0}
        with httpx.Client(base_url=url, headers=headers, timeout=60) as c:
            run_id = _seed(c)
            phases["seed_s"] = time.perf_counter() - wall0 - phases["start_s"]
            reads, writes, stop = Reads(), Writes(), threading.Event()
            threads = [
                threading.Thread(
                    target=_reader, args=(url, headers, run_id, stop, reads, i), daemon=True
                )
                for i in range(readers)
            ]
            threads.append(
                threading.Thread(
                    target=_writer, args=(url, headers, stop, writes, upload_every), daemon=True
                )
            )
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            _sweeps(c, writes, sweeps, sweep_controllers)
            stop.wait(duration)
            stop.set()
            for t in threads:
                t.join(60)
            elapsed = time.perf_counter() - t0
            t1 = time.perf_counter()
            sweep_state = _wait_sweeps(c, writes, timeout=300)
            phases["sweeps_after_load_s"] = time.perf_counter() - t1
            lost = verify(c, writes)
        lost_after_restart: list[str] | None = None
        if restart and service is not None:
            t2 = time.perf_counter()
            service.stop()
            service.start()
            with httpx.Client(base_url=url, headers=headers, timeout=60) as c:
                lost_after_restart = verify(c, writes)
            phases["restart_and_verify_s"] = time.perf_counter() - t2
        token_logged = service is not None and token in service.log.read_text(errors="replace")
    finally:
        if service is not None:
            service.stop()
        if tmp is not None:
            tmp.cleanup()

    rows = []
    all_lat: list[float] = []
    total = errors = server_errors = 0
    for name in reads.latency.keys() | reads.failures.keys():
        lat = sorted(reads.latency.get(name, []))
        st = reads.status.get(name, {})
        n = len(lat) + reads.failures.get(name, 0)
        err = sum(v for k, v in st.items() if k >= 400) + reads.failures.get(name, 0)
        s5 = sum(v for k, v in st.items() if k >= 500)
        rows.append(
            {
                "read": name,
                "requests": n,
                "errors": err,
                "5xx": s5,
                "p50_ms": 1000 * _pct(lat, 50),
                "p95_ms": 1000 * _pct(lat, 95),
                "p99_ms": 1000 * _pct(lat, 99),
                "max_ms": 1000 * max(lat, default=0.0),
            }
        )
        all_lat += lat
        total, errors, server_errors = total + n, errors + err, server_errors + s5
    all_lat.sort()
    rows.sort(key=lambda r: r["read"])
    summary = {
        "duration_s": elapsed,
        "readers": readers,
        "reads": total,
        "reads_per_s": total / elapsed if elapsed > 0 else 0.0,
        "read_errors": errors,
        "read_5xx": server_errors,
        "p50_ms": 1000 * _pct(all_lat, 50),
        "p95_ms": 1000 * _pct(all_lat, 95),
        "p99_ms": 1000 * _pct(all_lat, 99),
        "max_ms": 1000 * max(all_lat, default=0.0),
        "uploads_accepted": len(writes.forecasts),
        "plans_accepted": len(writes.plans),
        "sweeps_accepted": len(writes.sweeps),
        "sweep_jobs": sum(writes.sweeps.values()),
        "sweep_state": {str(k): v for k, v in sweep_state.items()},
        "writes_refused": dict(writes.refused),
        "write_5xx": sum(v for k, v in writes.refused.items() if k >= 500),
        "write_errors": writes.errors,
        "writes_lost": lost,
        "writes_lost_after_restart": lost_after_restart,
        "token_in_server_log": token_logged,
        "cpus": os.cpu_count(),
        "phases": phases,
    }
    return {"summary": summary, "reads": rows}


def print_table(result: dict[str, Any]) -> None:
    s = result["summary"]
    print(
        f"{s['readers']} readers for {s['duration_s']:.1f} s on {s['cpus']} CPUs: "
        f"{s['reads']} reads, {s['reads_per_s']:.0f}/s"
    )
    head = (
        f"{'read':<14}{'requests':>9}{'errors':>7}{'5xx':>5}"
        f"{'p50 ms':>9}{'p95 ms':>9}{'p99 ms':>9}{'max ms':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in [
        *result["reads"],
        {
            "read": "all",
            "requests": s["reads"],
            "errors": s["read_errors"],
            "5xx": s["read_5xx"],
            **{k: s[k] for k in ("p50_ms", "p95_ms", "p99_ms", "max_ms")},
        },
    ]:
        print(
            f"{r['read']:<14}{r['requests']:>9}{r['errors']:>7}{r['5xx']:>5}"
            f"{r['p50_ms']:>9.1f}{r['p95_ms']:>9.1f}{r['p99_ms']:>9.1f}{r['max_ms']:>9.1f}"
        )
    print(
        f"writes accepted: {s['uploads_accepted']} uploads (201), {s['plans_accepted']} plans "
        f"(201), {s['sweeps_accepted']} sweeps (202) with {s['sweep_jobs']} SWMM runs "
        f"({', '.join(sorted(set(s['sweep_state'].values()))) or '-'})"
    )
    print(
        f"writes refused: {s['writes_refused'] or 'none'}; transport errors: "
        f"{len(s['write_errors'])}"
    )
    print(
        f"writes lost: {len(s['writes_lost'])}"
        + (
            ""
            if s["writes_lost_after_restart"] is None
            else f"; after a restart: {len(s['writes_lost_after_restart'])}"
        )
    )
    print(f"token in the service's log: {'YES' if s['token_in_server_log'] else 'no'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of load [20]")
    ap.add_argument("--readers", type=int, default=8, help="reader threads [8]")
    ap.add_argument("--upload-every", type=float, default=0.5, help="seconds between uploads")
    ap.add_argument("--sweeps", type=int, default=2, help="sweeps queued at the start [2]")
    ap.add_argument(
        "--sweep-controllers",
        default="static,bc,efd",
        help="each sweep: a grid over these (plus its reference MPC run)",
    )
    ap.add_argument("--workers", type=int, default=2, help="the service's worker processes [2]")
    ap.add_argument("--restart", action="store_true", help="restart the service, verify again")
    ap.add_argument("--url", help="a running service instead of starting one")
    ap.add_argument("--token", help="a write token for --url")
    ap.add_argument("--workdir", type=Path, help="keep the database and log here")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    if (args.url is None) != (args.token is None):
        ap.error("--url and --token go together")
    result = run_load(
        duration=args.duration,
        readers=args.readers,
        upload_every=args.upload_every,
        sweeps=args.sweeps,
        sweep_controllers=args.sweep_controllers.split(","),
        workers=args.workers,
        restart=args.restart,
        url=args.url,
        token=args.token,
        workdir=args.workdir,
    )
    print_table(result)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2))
    s = result["summary"]
    bad = s["read_5xx"] or s["write_5xx"] or s["writes_lost"] or s["writes_lost_after_restart"]
    sys.exit(1 if bad or s["token_in_server_log"] else 0)


if __name__ == "__main__":
    main()
