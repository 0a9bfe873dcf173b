"""``ccmpc twin``'s client against a real local HTTP server that speaks the REST contract.

The server (http.server in a thread) keeps what it is sent, can refuse the first posts with 503,
and answers ``/operations/current`` by a policy: a planner (a step for the clock's time), a
stalled loop (one step valid until t_j), or a service that publishes its own fallback. The twin
runs theta (300 s steps) through its real SWMM plant.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from email import policy as email_policy
from email.parser import BytesParser
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import httpx
import numpy as np
import pytest
from typer.testing import CliRunner

import backend.cli as cli
from backend.cli.twin_client import (
    Outbox,
    Post,
    Service,
    TwinConfig,
    TwinStats,
    iso,
    parse_time,
    run_twin,
)
from backend.vocabulary import API
from solver.forecast import InflowForecast
from solver.plant import Plant, RunParams, forecast_for, perfect_forecast, shared_network

runner = CliRunner()
T0 = datetime(2018, 2, 25, tzinfo=UTC)  # theta's model period starts here
DT = timedelta(seconds=300)
PLAN = {"1": 0.25, "2": 0.75}
SAFE = {"1": 0.0399, "2": 0.0399}  # theta's safe rule: computed within its 0.5 m3/s limit
Policy = Callable[[datetime], dict[str, Any] | None]


class Fake:
    """What the server was sent, and how it answers."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.refuse_posts = 0  # the next posts answered 503
        self.refused = 0
        self.scope = "write"
        self.clock_status = 200
        self.clock: datetime | None = None
        self.clock_puts: list[dict[str, Any]] = []
        self.observations: list[dict[str, Any]] = []
        self.applied: list[dict[str, Any]] = []
        self.forecasts: list[tuple[dict[str, list[str]], dict[str, Any]]] = []
        self.queries: list[tuple[str, dict[str, list[str]]]] = []
        self.policy: Policy = planner


def planner(clock: datetime) -> dict[str, Any]:
    """A step made for the clock's time, valid two steps."""
    return {
        "network": "theta",
        "time": iso(clock),
        "valid_until": iso(clock + 2 * DT),
        "source": "plan",
        "settings": dict(PLAN),
        "expired": False,
        "step_id": 1,
    }


def _handler(fake: Fake) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive: the twin's client reuses its connection
        disable_nagle_algorithm = True  # headers and body are two writes: no 40 ms stall

        def log_message(self, format: str, *args: Any) -> None:
            pass

        def _answer(self, status: int, body: Any) -> None:
            data = json.dumps(body).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def _body(self) -> bytes:
            return self.rfile.read(int(self.headers.get("Content-Length", "0")))

        def do_GET(self) -> None:
            url = urlsplit(self.path)
            with fake.lock:
                fake.queries.append((url.path, parse_qs(url.query)))
                if url.path == f"{API}/health":
                    return self._answer(200, {"status": "ok"})
                if url.path == f"{API}/auth/me":
                    if self.headers.get("Authorization") != "Bearer secret":
                        return self._answer(401, {"detail": "bad token"})
                    return self._answer(200, {"name": "twin", "scope": fake.scope})
                if url.path == f"{API}/operations/current" and fake.clock is not None:
                    step = fake.policy(fake.clock)
                    return self._answer(200, step) if step else self._answer(503, {})
            self._answer(404, {"detail": "not found"})

        def do_PUT(self) -> None:
            body = json.loads(self._body())
            with fake.lock:
                if fake.clock_status != 200:
                    return self._answer(fake.clock_status, {"detail": "clock is 'wall'"})
                fake.clock_puts.append(body)
                fake.clock = parse_time(body["time"])
            self._answer(200, {"mode": "replay", "time": body["time"], "set": True})

        def do_POST(self) -> None:
            url = urlsplit(self.path)
            body = self._body()
            with fake.lock:
                if fake.refused < fake.refuse_posts:
                    fake.refused += 1
                    return self._answer(503, {"detail": "busy"})
                query = parse_qs(url.query)
                if url.path == f"{API}/observations":
                    fake.observations.append(json.loads(body) | {"query": query})
                elif url.path == f"{API}/operations/applied":
                    fake.applied.append(json.loads(body))
                elif url.path == f"{API}/forecasts":
                    fake.forecasts.append((query, _multipart_json(self.headers, body)))
                else:
                    return self._answer(404, {})
            self._answer(201 if url.path.endswith("forecasts") else 200, {"stored": 1})

    return Handler


def _multipart_json(headers: Any, body: bytes) -> dict[str, Any]:
    raw = f"Content-Type: {headers['Content-Type']}\r\n\r\n".encode() + body
    msg = BytesParser(policy=email_policy.default).parsebytes(raw)
    (part,) = [
        p for p in msg.iter_parts() if p.get_param("name", header="content-disposition") == "file"
    ]
    return dict(json.loads(part.get_content()))


@pytest.fixture
def fake() -> Iterator[tuple[Fake, str]]:
    f = Fake()
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(f))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def theta_forecast(tmp_path_factory: pytest.TempPathFactory) -> InflowForecast:
    network = shared_network("theta")
    wd = tmp_path_factory.mktemp("theta")
    forecast = forecast_for(RunParams(network="theta"), perfect_forecast(network, "model", wd))
    assert forecast is not None
    return forecast


def _client(url: str) -> httpx.Client:
    return httpx.Client(base_url=url + API, headers={"Authorization": "Bearer secret"}, timeout=5.0)


def _twin(
    url: str, tmp_path: Path, forecast: InflowForecast | None, cfg: TwinConfig
) -> tuple[TwinStats, Outbox]:
    with _client(url) as client:
        outbox = Outbox(client, lambda m: None, backoff_s=0.005, backoff_max_s=0.02)
        with Plant(shared_network("theta"), "model", tmp_path) as plant:
            stats = run_twin(plant, Service(client, "theta"), outbox, cfg, forecast, lambda m: None)
            plant.finish()
        assert outbox.drain(5.0)
    return stats, outbox


def _times(posts: list[dict[str, Any]]) -> list[datetime | None]:
    return [parse_time(p["time"]) for p in posts]


def test_refused_posts_are_retried_until_each_arrives_once_in_order(
    fake: tuple[Fake, str], tmp_path: Path, theta_forecast: InflowForecast
) -> None:
    f, url = fake
    f.refuse_posts = 7
    cfg = TwinConfig(speed=None, forecast_every=1, rows=24, wait_s=2.0, max_steps=20)
    stats, outbox = _twin(url, tmp_path, theta_forecast, cfg)
    steps = [T0 + k * DT for k in range(20)]
    assert f.refused == 7 and outbox.retries >= 7
    # every observation batch once, in order: volume and depth of both tanks at t_k
    assert [parse_time(b["observations"][0]["time"]) for b in f.observations] == steps
    for batch in f.observations:
        assert batch["query"] == {"network": ["theta"]} and batch["source"] == "twin"
        assert {(o["sensor"], o["quantity"], o["unit"]) for o in batch["observations"]} == {
            ("P1", "volume", "m3"),
            ("P1", "depth", "m"),
            ("P2", "volume", "m3"),
            ("P2", "depth", "m"),
        }
        assert len({o["time"] for o in batch["observations"]}) == 1
    # the settings of the service's step for t_k, applied at t_k and reported, in order
    assert _times(f.applied) == steps
    assert all(a["settings"] == PLAN for a in f.applied)
    assert stats.fresh_steps == 20 and stats.fallback_steps == 0 and stats.max_gap_s == 0
    # one forecast per step: rows k..k+23 of simulate's synthetic forecast, issued at t_k
    assert [parse_time(doc["reference_time"]) for _, doc in f.forecasts] == steps
    for k, (query, doc) in enumerate(f.forecasts):
        assert query["kind"] == ["inflow"] and query["min_steps"] == ["24"]
        win = theta_forecast.window(k, 24)
        for i, name in enumerate(theta_forecast.names):
            np.testing.assert_array_equal(doc["inflows"][name]["mean"], win.mean[:, i])
            np.testing.assert_array_equal(doc["inflows"][name]["std"], win.std[:, i])
    # the clock was set to t_k each step, at speed 1 when the twin runs flat out
    assert [parse_time(p["time"]) for p in f.clock_puts] == steps
    assert {p["speed"] for p in f.clock_puts} == {1.0}
    assert outbox.sent == {"observations": 20, "forecast": 20, "applied": 20}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_posts_to_a_service_that_is_down_wait_for_it_and_keep_their_order() -> None:
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    with _client(url) as client:
        outbox = Outbox(client, lambda m: None, backoff_s=0.005, backoff_max_s=0.02)
        for k in range(5):
            body = {
                "source": "twin",
                "observations": [
                    {
                        "time": iso(T0 + k * DT),
                        "sensor": "P1",
                        "quantity": "volume",
                        "value": k,
                        "unit": "m3",
                    }
                ],
            }
            outbox.put(Post("observations", "/observations", {}, json=body))
            assert not outbox.flush()  # connection refused: queued
        assert len(outbox.pending) == 5 and outbox.retries >= 1
        f = Fake()
        server = ThreadingHTTPServer(("127.0.0.1", port), _handler(f))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            assert outbox.drain(5.0)
        finally:
            server.shutdown()
            server.server_close()
    assert [b["observations"][0]["value"] for b in f.observations] == [0, 1, 2, 3, 4]


def test_a_post_the_service_rejects_for_good_is_dropped_and_named(
    fake: tuple[Fake, str],
) -> None:
    _, url = fake
    with _client(url) as client:
        outbox = Outbox(client, lambda m: None)
        outbox.put(Post("observations", "/nosuch", {}, json={}))
        outbox.put(Post("observations", "/observations", {}, json={"observations": []}))
        assert outbox.flush()
    assert outbox.sent == {"observations": 1}
    assert len(outbox.rejected) == 1 and "HTTP 404" in outbox.rejected[0]


def _stalled(valid_until: datetime) -> Policy:
    """A loop that made one step at T0 and no other; it does not judge the expiry itself."""

    def policy(clock: datetime) -> dict[str, Any]:
        return {
            "time": iso(T0),
            "valid_until": iso(valid_until),
            "source": "plan",
            "settings": dict(PLAN),
            "expired": False,
            "step_id": 7,
        }

    return policy


def test_past_the_last_valid_until_the_twin_applies_the_safe_rule(
    fake: tuple[Fake, str], tmp_path: Path
) -> None:
    f, url = fake
    t_j = T0 + 5 * DT
    f.policy = _stalled(t_j)
    cfg = TwinConfig(speed=None, forecast_every=1, rows=24, wait_s=0.03, max_steps=10)
    stats, _ = _twin(url, tmp_path, None, cfg)
    assert _times(f.applied) == [T0 + k * DT for k in range(10)]
    times = [t for t in _times(f.applied) if t is not None]
    before = [a for a, t in zip(f.applied, times, strict=True) if t < t_j]
    after = [a for a, t in zip(f.applied, times, strict=True) if t >= t_j]
    assert len(before) == 5 and all(a["settings"] == PLAN for a in before)
    assert len(after) == 5 and all(a["settings"] == SAFE for a in after)
    assert all(a["note"].startswith("twin fallback") for a in after)
    assert iso(t_j) in after[0]["note"]
    assert stats.fresh_steps == 1 and stats.held_steps == 4
    assert stats.local_fallback_steps == stats.fallback_steps == 5
    assert stats.max_gap_s == 9 * 300.0
    assert any("twin fallback" in e for e in stats.events)


def test_a_service_that_does_not_answer_the_step_leaves_the_held_settings_then_the_safe_rule(
    fake: tuple[Fake, str], tmp_path: Path
) -> None:
    f, url = fake
    answered: list[datetime] = []

    def policy(clock: datetime) -> dict[str, Any] | None:
        if clock >= T0 + 2 * DT:  # from step 2 on: 503
            return None
        answered.append(clock)
        return planner(clock)

    f.policy = policy
    cfg = TwinConfig(speed=None, forecast_every=1, rows=24, wait_s=0.03, max_steps=8)
    stats, _ = _twin(url, tmp_path, None, cfg)
    got = [a["settings"] for a in f.applied]
    # steps 0, 1 planned; step 1's settings hold until T0 + 3 dt; then the safe rule
    assert got == [PLAN, PLAN, PLAN] + [SAFE] * 5
    assert stats.fresh_steps == 2 and stats.held_steps == 1 and stats.local_fallback_steps == 5


def test_the_services_own_fallback_is_applied_and_counted(
    fake: tuple[Fake, str], tmp_path: Path
) -> None:
    f, url = fake
    theirs = {"1": 0.5, "2": 0.5}
    f.policy = lambda clock: {
        "time": iso(clock),
        "valid_until": iso(clock),
        "expired": True,
        "source": "fallback",
        "settings": theirs,
        "step_id": None,
    }
    cfg = TwinConfig(speed=None, forecast_every=1, rows=24, wait_s=0.03, max_steps=4)
    stats, _ = _twin(url, tmp_path, None, cfg)
    assert [a["settings"] for a in f.applied] == [theirs] * 4
    assert stats.fallback_steps == 4 and stats.local_fallback_steps == 0


def test_the_twin_keeps_its_speed(fake: tuple[Fake, str], tmp_path: Path) -> None:
    f, url = fake
    speed = 300.0 * 40  # 40 control steps per wall second
    cfg = TwinConfig(speed=speed, forecast_every=1, rows=24, wait_s=0.05, max_steps=9)
    t0 = time.monotonic()
    _twin(url, tmp_path, None, cfg)
    took = time.monotonic() - t0
    assert took >= 8 / 40  # step 8 starts 8 / 40 s after step 0
    assert {p["speed"] for p in f.clock_puts} == {speed}


# --------------------------------------------------------------------------------------------
# The command


BAD = [
    (["--speed", "-1"], "--speed", ">= 0 or 'max'"),
    (["--speed", "fast"], "--speed", "'max'"),
    (["--forecast-every", "100"], "--forecast-every", "300 s"),
    (["--controller", "static"], "--controller", "mpc or ccmpc"),
    (["--event", "nosuch"], "--event", "oct2005"),
    (["--horizon", "0"], "--horizon", ">= 1"),
    (["--server", "ftp://host"], "--server", "http(s) URL"),
]


@pytest.mark.parametrize(("args", "option", "words"), BAD)
def test_bad_arguments_exit_2_naming_the_option(
    tmp_path: Path, args: list[str], option: str, words: str
) -> None:
    base = {"--server": "http://127.0.0.1:9", "--token": "secret"}
    given = dict(zip(args[::2], args[1::2], strict=True))
    argv = [x for k, v in (base | given).items() for x in (k, v)]
    js = tmp_path / "out.json"
    result = runner.invoke(cli.app, ["twin", *argv, "--json", str(js)])
    assert result.exit_code == 2, result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1, result.output
    assert f"'{option}'" in errors[0] and words in errors[0]
    assert not js.exists()


def test_a_json_path_that_is_a_directory_exits_2(tmp_path: Path) -> None:
    argv = ["twin", "--server", "http://127.0.0.1:9", "--token", "t", "--json", str(tmp_path)]
    result = runner.invoke(cli.app, argv)
    assert result.exit_code == 2 and "'--json'" in result.output


def test_no_token_exits_2() -> None:
    result = runner.invoke(cli.app, ["twin", "--server", "http://127.0.0.1:9"], env={})
    assert result.exit_code == 2 and "--token" in result.output


def test_a_service_that_cannot_be_reached_exits_1(tmp_path: Path) -> None:
    url = f"http://127.0.0.1:{_free_port()}"
    js = tmp_path / "out.json"
    result = runner.invoke(cli.app, ["twin", "--server", url, "--token", "t", "--json", str(js)])
    assert result.exit_code == 1, result.output
    assert "cannot reach the service" in result.output and not js.exists()


@pytest.mark.parametrize(
    ("setup", "token", "words"),
    [
        (lambda f: None, "wrong", "refused the token"),
        (lambda f: setattr(f, "scope", "read"), "secret", "needs 'write'"),
        (lambda f: setattr(f, "clock_status", 409), "secret", 'clock = "replay"'),
    ],
    ids=["token", "scope", "wall-clock"],
)
def test_a_service_the_twin_cannot_use_exits_1(
    fake: tuple[Fake, str],
    tmp_path: Path,
    setup: Callable[[Fake], None],
    token: str,
    words: str,
) -> None:
    f, url = fake
    setup(f)
    argv = ["twin", "--server", url, "--token", token, "--network", "theta"]
    result = runner.invoke(cli.app, [*argv, "--workdir", str(tmp_path / "w")])
    assert result.exit_code == 1, result.output
    assert words in result.output
    assert not f.observations


def test_a_whole_run_writes_the_json_of_simulate(fake: tuple[Fake, str], tmp_path: Path) -> None:
    """theta's 936 steps flat out against the planner (a few seconds)."""
    f, url = fake
    js = tmp_path / "twin.json"
    argv = [
        "twin",
        "--server",
        url,
        "--token",
        "secret",
        "--network",
        "theta",
        "--controller",
        "mpc",
        "--horizon",
        "6",
        "--forecast-every",
        "3600",
        "--workdir",
        str(tmp_path / "w"),
        "--json",
        str(js),
    ]
    result = runner.invoke(cli.app, argv)
    assert result.exit_code == 0, result.output
    assert "Twin: total CSO" in result.output and "936 with the service's plan" in result.output
    doc = json.loads(js.read_text())
    simulated = runner.invoke(
        cli.app,
        [
            "simulate",
            "--network",
            "theta",
            "--controller",
            "mpc",
            "--horizon",
            "6",
            "--json",
            str(tmp_path / "sim.json"),
            "--workdir",
            str(tmp_path / "w"),
        ],
    )
    assert simulated.exit_code == 0, simulated.output
    sim = json.loads((tmp_path / "sim.json").read_text())
    assert doc.keys() == sim.keys()
    assert doc["kpis"].keys() == sim["kpis"].keys()
    assert {k: v for k, v in doc["params"].items() if k != "twin"} == sim["params"]
    tw = doc["params"]["twin"]
    assert tw["server"] == url and tw["speed"] == "max" and tw["forecast_every"] == 3600.0
    assert tw["steps"] == 936 and tw["fallback_steps"] == 0 and tw["retries"] == 0
    assert tw["max_gap_s"] == 0.0 and tw["undelivered"] == 0
    assert len(f.observations) == len(f.applied) == 936 and len(f.forecasts) == 78
    assert all(q == {"network": ["theta"]} for p, q in f.queries if p.endswith("current"))
    # a forecast every 12 steps covers the horizon and the coarse tail of each step until the
    # next one (what ccmpc simulate's controller reads): 6 + 12 x 6 + 11 rows
    assert {len(doc_["inflows"]["w1"]["mean"]) for _, doc_ in f.forecasts} == {6 + 72 + 11}
    assert not list((tmp_path / "w").glob("*.inp"))
