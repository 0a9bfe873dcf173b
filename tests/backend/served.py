"""A real ``ccmpc serve`` process on a free local port, for the tests that drive the service
over HTTP (the operator's path, kill -9 and restart, the digital twin): start and wait until
ready, kill -9, stop with SIGINT, tokens by the command line, the database read directly."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ccmpc(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """The command line in a subprocess (not checked: the caller asserts on the result)."""
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


class Served:
    """``ccmpc serve --db tmp/svc.db`` with the given extra options; the log is tmp/serve.log."""

    def __init__(
        self,
        tmp: Path,
        workdir: Path | None,
        *,
        workers: int | None = None,
        config: str | None = None,
    ) -> None:
        self.tmp, self.workdir, self.workers = tmp, workdir, workers
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.db = tmp / "svc.db"
        self.log = tmp / "serve.log"
        self.config: Path | None = None
        if config is not None:
            self.config = tmp / "ccmpc.toml"
            self.config.write_text(config)
        self.proc: subprocess.Popen[bytes] | None = None

    def _options(self) -> list[str]:
        out = ["--db", str(self.db)]
        if self.config is not None:
            out += ["--config", str(self.config)]
        return out

    def start(self, ready_s: float = 60) -> None:
        args = ["serve", *self._options(), "--port", str(self.port)]
        if self.workers is not None:
            args += ["--workers", str(self.workers)]
        if self.workdir is not None:
            args += ["--workdir", str(self.workdir)]
        out = self.log.open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", *args],
            cwd=self.tmp,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + ready_s
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/api/v1/health/ready", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                raise AssertionError(f"server exited: {self.log.read_text()}")
            time.sleep(0.2)
        raise AssertionError(f"server not ready: {self.log.read_text()}")

    def kill(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)

    def cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        """``ccmpc ARGS --db ... [--config ...]`` in the test's folder."""
        return ccmpc(*args, *self._options(), cwd=self.tmp)

    def token(self, scope: str = "write", name: str = "ops") -> str:
        r = self.cli("token", "create", "--name", name, "--scope", scope, "--create")
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    def rows(self, sql: str, *args: Any) -> list[tuple[Any, ...]]:
        with sqlite3.connect(self.db) as con:
            return con.execute(sql, args).fetchall()
