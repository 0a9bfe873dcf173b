"""Scheduled forecast ingestion: a temporary folder and a local HTTP server on 127.0.0.1."""

from __future__ import annotations

import http.server
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import IngestSource, PlanTrigger, load_settings
from tests.backend.conftest import Api, _tokens, forecast_bytes, make_settings

V1 = "/api/v1"


def _api(settings) -> Iterator[Api]:
    app = create_app(settings)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


@pytest.fixture
def folder_api(tmp_path: Path) -> Iterator[tuple[Api, Path]]:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    src = IngestSource(
        name="inbox",
        folder=inbox,
        glob="*.csv",
        interval_s=0.3,
        plan=PlanTrigger(controller="mpc", horizon=12),
    )
    settings = make_settings(tmp_path, workers=0, ingest=[src])
    yield from ((a, inbox) for a in _api(settings))


def _outcomes(api: Api, n: int, timeout: float = 15.0) -> list[dict]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        items = api.get(f"{V1}/ingestions").json()["items"]
        if len(items) >= n:
            return items
        time.sleep(0.1)
    raise AssertionError(f"expected {n} ingestion outcomes, got {items}")


def test_folder_is_watched_on_its_interval(folder_api: tuple[Api, Path]) -> None:
    api, inbox = folder_api
    (inbox / "a.csv").write_bytes(forecast_bytes(steps=30, seed=1))
    first = _outcomes(api, 1)[0]
    assert first["status"] == "ok" and first["source"] == "inbox" and first["plan_id"]
    fc = api.get(f"{V1}/forecasts/{first['forecast_id']}").json()
    assert fc["source"] == "ingest" and fc["name"] == "a.csv"
    plan = api.get(f"{V1}/plans/latest").json()
    assert plan["id"] == first["plan_id"] and plan["forecast_id"] == fc["id"]
    assert plan["controller"] == "mpc" and plan["horizon"] == 12
    # the same content under another name is recognized; a bad file is rejected with reasons
    (inbox / "b.csv").write_bytes(forecast_bytes(steps=30, seed=1))
    (inbox / "c.csv").write_bytes(b"time,w1_mean\n2005-10-19T00:00:00Z,abc\n")
    (inbox / "ignored.txt").write_bytes(b"not matched by the glob")
    items = _outcomes(api, 3)
    by_loc = {Path(i["location"]).name: i for i in items}
    assert by_loc["b.csv"]["status"] == "unchanged"
    assert by_loc["b.csv"]["forecast_id"] == fc["id"]
    assert by_loc["c.csv"]["status"] == "rejected" and by_loc["c.csv"]["problems"]
    assert any(p["row"] == 2 for p in by_loc["c.csv"]["problems"])
    assert "ignored.txt" not in by_loc
    time.sleep(1.0)  # later passes add nothing for files already seen
    assert api.get(f"{V1}/forecasts").json()["total"] == 1
    assert api.get(f"{V1}/ingestions", params={"status": "rejected"}).json()["total"] >= 1
    assert api.get(f"{V1}/ingestions", params={"status": "unchanged"}).json()["total"] == 1
    manual = api.post(f"{V1}/ingestions/inbox/run")
    assert manual.status_code == 200


class _Handler(http.server.BaseHTTPRequestHandler):
    body = b""
    status = 200

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        self.send_response(self.status)
        self.send_header("Content-Type", "text/csv")
        self.send_header("Content-Length", str(len(self.body)))
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def http_source() -> Iterator[tuple[str, type[_Handler]]]:
    handler = type("H", (_Handler,), {"body": forecast_bytes(steps=30, seed=2)})
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}/latest.csv", handler
    srv.shutdown()


def test_http_source_polled_by_the_service(tmp_path: Path, http_source) -> None:
    url, handler = http_source
    src = IngestSource(name="provider", url=url, interval_s=0.3, allow_private=True)
    for api in _api(make_settings(tmp_path, workers=0, ingest=[src])):
        first = _outcomes(api, 1)[-1]  # the oldest: on a busy machine a second poll may be in
        assert first["status"] == "ok" and first["location"] == url
        _outcomes(api, 2)  # polled again: same content
        assert api.get(f"{V1}/ingestions").json()["items"][0]["status"] == "unchanged"
        handler.body = forecast_bytes(steps=30, seed=3)
        deadline = time.monotonic() + 10
        while api.get(f"{V1}/forecasts").json()["total"] < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert api.get(f"{V1}/forecasts").json()["total"] == 2
        handler.status = 500
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if api.get(f"{V1}/ingestions", params={"status": "error"}).json()["total"]:
                break
            time.sleep(0.1)
        err = api.get(f"{V1}/ingestions", params={"status": "error"}).json()["items"][0]
        assert "500" in err["detail"]


def test_ingest_once_from_the_command_line(tmp_path: Path, http_source) -> None:
    url, _ = http_source
    inbox = tmp_path / "in"
    inbox.mkdir()
    (inbox / "x.csv").write_bytes(forecast_bytes(steps=30, seed=4))
    db = str(tmp_path / "cli.db")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "backend.cli", "ingest", *args, "--db", db],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
            cwd=tmp_path,
        )

    r = run("--once", str(inbox))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok") and "forecast 1" in r.stdout
    again = run("--once", str(inbox / "*.csv"))
    assert again.returncode == 0 and again.stdout.startswith("unchanged")
    web = run("--once", url)
    assert web.returncode == 0 and "forecast 2" in web.stdout
    (inbox / "bad.csv").write_bytes(b"time,w1_mean\nyesterday,1\n")
    bad = run("--once", str(inbox / "bad.csv"))
    assert bad.returncode == 1 and bad.stdout.startswith("rejected")
    assert "    row 2, column time: " in bad.stdout and "column w3_mean" in bad.stdout


def test_config_file_declares_sources(tmp_path: Path) -> None:
    cfg = tmp_path / "ccmpc.toml"
    cfg.write_text(
        'workers = 1\n[[ingest]]\nname = "inbox"\nfolder = "/data/in"\ncron = "*/5 * * * *"\n'
    )
    s = load_settings(cfg, database=tmp_path / "x.db")
    assert s.workers == 1 and s.ingest[0].cron == "*/5 * * * *"
    assert s.database == tmp_path / "x.db"
    cfg.write_text('[[ingest]]\nname = "both"\nfolder = "/a"\nurl = "http://b"\n')
    with pytest.raises(ValueError, match="exactly one of folder or url"):
        load_settings(cfg)
