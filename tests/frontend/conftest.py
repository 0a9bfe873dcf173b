"""Dashboard fixtures: a real ``ccmpc serve`` subprocess and headless Chromium via Playwright.

The server runs on 127.0.0.1 (a free port) with a temporary database, work directory and two
job workers; its tokens come from ``ccmpc token create``; two baseline runs are queued as soon as
it is ready. The browser is Debian's
``/usr/bin/chromium`` (``playwright install`` cannot download one here); without it the browser
tests fail with the command that installs it. Nothing is written to the source tree.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from solver.formats import inflow_csv

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
OCT2005 = datetime(2005, 10, 19, tzinfo=UTC)  # the start of the shortest event
VIEWPORT = {"width": 1400, "height": 900}


def ccmpc_command() -> list[str]:
    """The ``ccmpc`` console script of this interpreter's environment."""
    script = Path(sys.executable).parent / "ccmpc"
    if script.exists():
        return [str(script)]
    found = shutil.which("ccmpc")
    return [found] if found else [sys.executable, "-c", "from backend.cli import main; main()"]


def _env() -> dict[str, str]:
    """The environment without CCMPC_* settings (the test gives every setting it needs)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("CCMPC_")}


def forecast_csv(steps: int = 288, seed: int = 0, level: float = 0.25) -> bytes:
    """A deterministic inflow forecast on oct2005's grid, in the wide upload format."""
    rng = np.random.default_rng(seed)
    k = np.arange(steps)[:, None]
    shape = 1.0 + np.sin(2 * np.pi * k / 96.0 + np.arange(len(INFLOWS)))
    mean = level * (0.2 + shape * rng.uniform(0.5, 1.5, (1, len(INFLOWS))))
    return inflow_csv(OCT2005, 300.0, INFLOWS, mean, 0.15 * mean)


@dataclass
class Server:
    base: str
    write_token: str
    read_token: str
    log: Path
    proc: subprocess.Popen[bytes]
    client: httpx.Client = field(init=False)
    baseline_jobs: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.client = httpx.Client(base_url=self.base, timeout=30.0)

    def headers(self, token: str | None = None) -> dict[str, str]:
        return {"Authorization": f"Bearer {token or self.write_token}"}

    def get(self, path: str, **kw: Any) -> httpx.Response:
        kw.setdefault("headers", self.headers(self.read_token))
        return self.client.get(path, **kw)

    def post(self, path: str, **kw: Any) -> httpx.Response:
        kw.setdefault("headers", self.headers())
        return self.client.post(path, **kw)

    def upload(self, data: bytes, name: str = "forecast.csv") -> dict[str, Any]:
        r = self.post("/api/v1/forecasts", files={"file": (name, data, "text/csv")})
        assert r.status_code in (200, 201), r.text
        return r.json()

    def wait(self, job_id: int, timeout: float = 120.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        job: dict[str, Any] = {}
        while time.monotonic() < deadline:
            job = self.get(f"/api/v1/jobs/{job_id}").json()
            if job["status"] in ("done", "failed", "cancelled"):
                assert job["status"] == "done", (job, self.log_tail())
                return job
            time.sleep(0.25)
        raise AssertionError(f"job {job_id} did not finish in {timeout} s: {job}")

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _token(cmd: list[str], db: Path, name: str, scope: str, cwd: Path) -> str:
    """``ccmpc token create --create`` run in this process (Typer's runner, without the
    CCMPC_* settings of :func:`_env`): the command's own code, without a Python start and its
    imports for each token (about 2 s of CPU each, 2-4 tokens a server). ``cmd`` and ``cwd``
    are those of the server's process: the database path is absolute."""
    from typer.testing import CliRunner

    from backend.cli import app

    argv = ["token", "create", "--name", name, "--scope", scope, "--db", str(db), "--create"]
    unset: dict[str, str | None] = {k: None for k in os.environ if k.startswith("CCMPC_")}
    res = CliRunner().invoke(app, argv, env=unset)
    assert res.exit_code == 0, (res.output, res.exception)
    return res.stdout.strip().splitlines()[0]


def _start(
    cmd: list[str], root: Path, db: Path, extra: tuple[str, ...] = ()
) -> tuple[subprocess.Popen[bytes], str, Path]:
    for attempt in range(3):
        port = _free_port()
        log = root / f"serve-{attempt}.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [
                    *cmd,
                    "serve",
                    "--db",
                    str(db),
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--workers",
                    "2",
                    "--workdir",
                    str(root / "work"),
                    *extra,
                ],
                cwd=root,
                env=_env(),
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(f"{base}/api/v1/health/ready", timeout=2).status_code == 200:
                    return proc, base, log
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
            raise AssertionError(f"ccmpc serve did not get ready:\n{log.read_text()[-3000:]}")
        if "address already in use" not in log.read_text().lower():
            raise AssertionError(f"ccmpc serve exited:\n{log.read_text()[-3000:]}")
    raise AssertionError("no free port for ccmpc serve")


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


@contextmanager
def dashboard_server(
    root: Path, name: str, extra: tuple[str, ...] = (), tokens: dict[str, str] | None = None
) -> Iterator[tuple[Server, dict[str, str]]]:
    """``ccmpc serve`` on ``root/ccmpc.db`` with tokens "<name>-writer" and "<name>-reader"
    (and one per scope of ``tokens``: scope -> token name; returned by scope), stopped on
    exit."""
    db = root / "ccmpc.db"
    cmd = ccmpc_command()
    write = _token(cmd, db, f"{name}-writer", "write", root)
    read = _token(cmd, db, f"{name}-reader", "read", root)
    more = {scope: _token(cmd, db, who, scope, root) for scope, who in (tokens or {}).items()}
    proc, base, log = _start(cmd, root, db, extra)
    srv = Server(base=base, write_token=write, read_token=read, log=log, proc=proc)
    try:
        yield srv, more
    finally:
        srv.client.close()
        stop(proc)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with dashboard_server(tmp_path_factory.mktemp("dashboard-server"), "dashboard") as (srv, _):
        # two baseline runs start now, so they run while the first browser tests do (two_runs)
        for controller in ("ccmpc", "mpc"):
            r = srv.post("/api/v1/runs", json={"event": "oct2005", "controller": controller})
            assert r.status_code == 202, r.text
            srv.baseline_jobs.append(r.json()["id"])
        yield srv


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not CHROMIUM.exists():
        pytest.fail(
            f"{CHROMIUM} is missing: the dashboard tests drive Debian's Chromium "
            "(apt-get update && apt-get install -y chromium)",
            pytrace=False,
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("playwright is missing: pip install 'playwright>=1.40'", pytrace=False)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@dataclass
class Tab:
    """A browser page on the dashboard, with what its console reported."""

    page: Any
    server: Server
    shots: Path
    errors: list[str] = field(default_factory=list)

    def open(self, route: str) -> Any:
        self.page.goto(f"{self.server.base}/{route}")
        return self.page

    def shot(self, name: str) -> Path:
        path = self.shots / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        return path


@pytest.fixture
def new_tab(browser: Any, server: Server, tmp_path: Path) -> Iterator[Callable[..., Tab]]:
    """new_tab(token=...) -> a fresh browser context (its own sessionStorage) on the server;
    token=None opens it without one. Fails the test on page errors or CSP violations."""
    contexts: list[Any] = []
    tabs: list[Tab] = []

    def make(token: str | None = "write") -> Tab:
        ctx = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
        contexts.append(ctx)
        secret = {"write": server.write_token, "read": server.read_token}.get(token or "", token)
        if secret:
            ctx.add_init_script(
                f"sessionStorage.getItem('ccmpc.token') || "
                f"sessionStorage.setItem('ccmpc.token', {secret!r});"
            )
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        tab = Tab(page=page, server=server, shots=tmp_path)
        page.on("pageerror", lambda exc: tab.errors.append(f"page error: {exc}"))

        def console(msg: Any) -> None:
            text = msg.text
            if "Content Security Policy" in text or text.startswith("CSP violation"):
                tab.errors.append(f"CSP: {text}")
            elif msg.type == "error" and "Failed to load resource" not in text:
                tab.errors.append(f"console error: {text}")

        page.on("console", console)
        tabs.append(tab)
        return tab

    yield make
    for ctx in contexts:
        ctx.close()
    problems = [e for t in tabs for e in t.errors]
    assert not problems, problems


@pytest.fixture(scope="module")
def two_runs(server: Server) -> list[dict[str, Any]]:
    """Two finished oct2005 runs (CC-MPC, then MPC), queued through the API when the server
    started."""
    for job_id in server.baseline_jobs:
        server.wait(job_id)
    return [server.get(f"/api/v1/runs/{job_id}").json() for job_id in server.baseline_jobs]
