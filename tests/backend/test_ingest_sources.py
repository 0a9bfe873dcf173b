"""Ingestion sources reviewed as an attacker with a forecast feed (issue 31): where a URL source
may go (redirects, schemes, addresses, size, time), what a folder source reads (no links out of
the folder), what an outcome may repeat of a file, and which credentials are never shown.

Local HTTP servers on 127.0.0.1 (a thread each); a source that should reach them says
``allow_private = true``. Each pass is run on demand (``POST /ingestions/{source}/run``) and
read back with the read token (``GET /ingestions``)."""

from __future__ import annotations

import http.server
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from backend.app import create_app
from backend.config import IngestSource
from backend.ingest import reading
from backend.ingest.reading import FetchError, Skipped, fetch, read_regular, refuse_outside
from backend.services import ingestions
from storage import repository as repo
from tests.backend.conftest import Api, _tokens, forecast_bytes, make_settings

V1 = "/api/v1"
Handler = http.server.BaseHTTPRequestHandler
Route = Callable[[Handler], None]


class Feed:
    """A local HTTP server: a route per path; every request's path and headers are kept."""

    def __init__(self) -> None:
        self.routes: dict[str, Route] = {}
        self.got: list[tuple[str, dict[str, str]]] = []
        feed = self

        class H(Handler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                feed.got.append((self.path, {k.lower(): v for k, v in self.headers.items()}))
                route = feed.routes.get(urlsplit(self.path).path)
                try:
                    if route is None:
                        self.send_error(404)
                    else:
                        route(self)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *args: object) -> None:
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    @property
    def port(self) -> int:
        return int(self.server.server_address[1])

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def body(data: bytes, status: int = 200) -> Route:
    def route(h: Handler) -> None:
        h.send_response(status)
        h.send_header("Content-Type", "text/csv")
        h.send_header("Content-Length", str(len(data)))
        h.end_headers()
        h.wfile.write(data)

    return route


def redirect(location: str, status: int = 302) -> Route:
    def route(h: Handler) -> None:
        h.send_response(status)
        h.send_header("Location", location)
        h.send_header("Content-Length", "0")
        h.end_headers()

    return route


@pytest.fixture
def feeds() -> Iterator[Callable[[], Feed]]:
    made: list[Feed] = []

    def make() -> Feed:
        made.append(Feed())
        return made[-1]

    yield make
    for f in made:
        f.close()


@contextmanager
def served(tmp_path: Path, *sources: IngestSource, **settings: Any) -> Iterator[Api]:
    app = create_app(make_settings(tmp_path, workers=0, ingest=list(sources), **settings))
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def run(api: Api, source: str) -> list[dict[str, Any]]:
    r = api.post(f"{V1}/ingestions/{source}/run")
    assert r.status_code == 200, r.text
    return list(r.json())


# --- 1. where a URL source may go -------------------------------------------------------------


@pytest.mark.parametrize("redirects", ["none", "same-origin"])
def test_a_redirect_to_another_port_is_refused(
    tmp_path: Path, feeds: Callable[[], Feed], redirects: str
) -> None:
    inner = feeds()  # another service on the same host: never asked
    inner.routes["/secret.csv"] = body(b"time,INTERNAL-SECRET-COLUMN\n2005-10-19T00:00:00Z,1\n")
    outer = feeds()
    outer.routes["/latest.csv"] = redirect(inner.url("/secret.csv"))
    src = IngestSource(
        name="feed", url=outer.url("/latest.csv"), allow_private=True, redirects=redirects
    )
    with served(tmp_path, src) as api:
        [out] = run(api, "feed")
        listing = api.get(f"{V1}/ingestions").text
    assert out["status"] == "error", out
    assert f"HTTP 302: a redirect to {inner.url('/secret.csv')} refused: " in out["detail"]
    why = 'follows none (redirects = "none")' if redirects == "none" else "another origin than"
    assert why in out["detail"]
    assert inner.got == [] and len(outer.got) == 1
    assert "INTERNAL-SECRET" not in listing


def test_a_same_origin_redirect_is_followed_only_when_the_source_says_so(
    tmp_path: Path, feeds: Callable[[], Feed]
) -> None:
    feed = feeds()
    feed.routes["/latest.csv"] = redirect("/2005/10/19.csv")
    feed.routes["/2005/10/19.csv"] = body(forecast_bytes(steps=30, seed=11))
    strict = IngestSource(name="strict", url=feed.url("/latest.csv"), allow_private=True)
    same = IngestSource(
        name="same", url=feed.url("/latest.csv"), allow_private=True, redirects="same-origin"
    )
    with served(tmp_path, strict, same) as api:
        [refused] = run(api, "strict")
        [ok] = run(api, "same")
        fc = api.get(f"{V1}/forecasts/{ok['forecast_id']}").json()
    assert refused["status"] == "error" and 'redirects = "none"' in refused["detail"]
    assert ok["status"] == "ok" and fc["name"] == "19.csv"
    assert [p for p, _ in feed.got] == ["/latest.csv", "/latest.csv", "/2005/10/19.csv"]


def test_a_redirect_to_ftp_is_refused(tmp_path: Path, feeds: Callable[[], Feed]) -> None:
    feed = feeds()
    feed.routes["/latest.csv"] = redirect("ftp://127.0.0.1:2121/forecast.csv")
    src = IngestSource(
        name="feed", url=feed.url("/latest.csv"), allow_private=True, redirects="same-origin"
    )
    with served(tmp_path, src) as api:
        [out] = run(api, "feed")
    assert out["status"] == "error"
    assert (
        "HTTP 302: a redirect to ftp://127.0.0.1:2121/forecast.csv refused: only http and https"
        in out["detail"]
    )


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_a_private_address_is_refused_without_allow_private(
    tmp_path: Path, feeds: Callable[[], Feed], host: str
) -> None:
    feed = feeds()
    feed.routes["/latest.csv"] = body(forecast_bytes(steps=30, seed=12))
    url = feed.url("/latest.csv").replace("127.0.0.1", host)
    with served(tmp_path, IngestSource(name="feed", url=url)) as api:
        [out] = run(api, "feed")
        assert api.get(f"{V1}/forecasts").json()["total"] == 0
    assert out["status"] == "error"
    said = "127.0.0.1 is" if host == "127.0.0.1" else "localhost resolves to"
    assert said in out["detail"] and "loopback address: refused" in out["detail"]
    assert "allow_private = true" in out["detail"]
    assert feed.got == []


@pytest.mark.parametrize(
    ("addresses", "reason"),
    [
        (["10.1.2.3"], "10.1.2.3, a private address"),
        (["93.184.216.34", "169.254.169.254"], "169.254.169.254, a link-local address"),
        (["::ffff:127.0.0.1"], "::ffff:127.0.0.1, a loopback address"),
        (["fd00::1"], "fd00::1, a private address"),
        (["64:ff9b::a00:1"], "64:ff9b::a00:1, a private address"),  # NAT64 of 10.0.0.1
    ],
)
def test_every_address_a_name_resolves_to_is_checked(addresses: list[str], reason: str) -> None:
    src = IngestSource(name="feed", url="https://feed.invalid/latest.csv")
    with pytest.raises(FetchError, match=f"feed.invalid resolves to {reason}: refused"):
        fetch(src, 1000, resolver=lambda host, port: addresses)


def test_the_connection_goes_to_the_address_checked(
    feeds: Callable[[], Feed], monkeypatch: pytest.MonkeyPatch
) -> None:
    """No second lookup after the check (DNS rebinding): the request is sent to the address
    the resolver gave, with the source's host name in Host."""
    feed = feeds()
    feed.routes["/latest.csv"] = body(b"forecast")
    monkeypatch.setattr(reading, "not_public", lambda ip: None)  # 127.0.0.1 passes for public
    looked_up: list[tuple[str, int]] = []

    def resolver(host: str, port: int) -> list[str]:
        looked_up.append((host, port))
        return ["127.0.0.1"]

    src = IngestSource(name="feed", url=f"http://feed.invalid:{feed.port}/latest.csv")
    got = fetch(src, 1000, resolver=resolver)
    assert got.data == b"forecast" and got.media_type == "text/csv"
    assert looked_up == [("feed.invalid", feed.port)]
    assert feed.got[0][1]["host"] == f"feed.invalid:{feed.port}"


def test_an_answer_over_the_cap_is_cut_and_refused(
    tmp_path: Path, feeds: Callable[[], Feed]
) -> None:
    feed = feeds()
    sent = {"bytes": 0}
    done = threading.Event()

    def endless(h: Handler) -> None:  # no Content-Length: as long as the client reads
        h.send_response(200)
        h.send_header("Content-Type", "text/csv")
        h.end_headers()
        try:
            while sent["bytes"] < 500_000_000:
                h.wfile.write(b"x" * 65536)
                sent["bytes"] += 65536
        finally:
            done.set()

    def declared(h: Handler) -> None:
        h.send_response(200)
        h.send_header("Content-Length", str(10**9))
        h.end_headers()

    feed.routes["/endless.csv"] = endless
    feed.routes["/declared.csv"] = declared
    sources = [
        IngestSource(name=n, url=feed.url(f"/{n}.csv"), allow_private=True)
        for n in ("endless", "declared")
    ]
    with served(tmp_path, *sources, max_upload_bytes=20_000) as api:
        t0 = time.monotonic()
        [cut] = run(api, "endless")
        took = time.monotonic() - t0
        [told] = run(api, "declared")
        assert api.get(f"{V1}/forecasts").json()["total"] == 0
    assert cut["status"] == "rejected", cut
    assert "larger than the limit of 20,000 bytes (cut there)" in cut["detail"]
    assert told["status"] == "rejected"
    assert "1,000,000,000 bytes, larger than the limit of 20,000 bytes (not read)" in told["detail"]
    assert took < 10
    assert done.wait(10) and sent["bytes"] < 100_000_000  # the server was cut off


def test_a_slow_answer_is_cut_at_timeout_s(tmp_path: Path, feeds: Callable[[], Feed]) -> None:
    """Each byte comes sooner than the timeout, the whole answer much later."""
    feed = feeds()

    def drip(h: Handler) -> None:
        h.send_response(200)
        h.send_header("Content-Length", "200")
        h.end_headers()
        for _ in range(200):
            h.wfile.write(b"x")
            h.wfile.flush()
            time.sleep(0.05)

    feed.routes["/slow.csv"] = drip
    src = IngestSource(name="slow", url=feed.url("/slow.csv"), allow_private=True, timeout_s=0.5)
    with served(tmp_path, src) as api:
        t0 = time.monotonic()
        [out] = run(api, "slow")
        took = time.monotonic() - t0
    assert out["status"] == "error"
    assert "timed out: not done within timeout_s = 0.5 s" in out["detail"]
    assert took < 4


def test_allowed_hosts_limit_the_url() -> None:
    ok = IngestSource(
        name="a", url="https://cdn.feeds.example.org/x.csv", allowed_hosts=["*.Example.org"]
    )
    assert ok.host_allowed("cdn.feeds.example.org") and not ok.host_allowed("example.com")
    with pytest.raises(ValueError, match="'other.example.com' is not in allowed_hosts"):
        IngestSource(name="a", url="https://other.example.com/x", allowed_hosts=["example.org"])
    with pytest.raises(ValueError, match="allow_private, redirects only for a url source"):
        IngestSource(name="a", folder=Path("."), redirects="same-origin", allow_private=True)


# --- 2. what a folder source reads, what an outcome repeats -------------------------------------


def test_links_out_of_the_inbox_are_skipped_unread(tmp_path: Path) -> None:
    inbox, outside = tmp_path / "inbox", tmp_path / "elsewhere"
    inbox.mkdir()
    outside.mkdir()
    (outside / "secret.csv").write_text("time,ROOT-SECRET-HEADER\n2005-10-19T00:00:00Z,1\n")
    (inbox / "link.csv").symlink_to(outside / "secret.csv")
    (inbox / "sub").symlink_to(outside, target_is_directory=True)
    (inbox / "good.csv").write_bytes(forecast_bytes(steps=30, seed=13))
    flat = IngestSource(name="flat", folder=inbox, glob="*.csv")
    nested = IngestSource(name="nested", folder=inbox, glob="sub/*.csv")
    up = IngestSource(name="up", folder=inbox, glob="../elsewhere/*.csv")
    with served(tmp_path, flat, nested, up) as api:
        by = {Path(o["location"]).name: o for o in run(api, "flat")}
        [through_dir] = run(api, "nested")
        [dotdot] = run(api, "up")
        assert run(api, "flat") == [] and run(api, "nested") == []  # recorded once
        listing = api.get(f"{V1}/ingestions").text
    assert by["good.csv"]["status"] == "ok"
    link = by["link.csv"]
    assert link["status"] == "rejected" and link["problems"] == []
    assert link["detail"] == "skipped, not read: a symbolic link (links are not followed)"
    for out in (through_dir, dotdot):
        assert out["status"] == "rejected" and out["problems"] == []
        assert out["detail"] == (
            "skipped, not read: its path leads outside the folder (through a linked directory)"
        )
    assert "ROOT-SECRET" not in listing


def test_a_file_swapped_for_a_link_after_the_check_is_not_read(tmp_path: Path) -> None:
    path, other = tmp_path / "a.csv", tmp_path / "b.csv"
    path.write_text("mine")
    other.write_text("not mine")
    st = path.lstat()
    refuse_outside(tmp_path, path, st)  # a regular file inside: fine
    path.unlink()
    path.symlink_to(other)
    with pytest.raises(Skipped, match="a symbolic link"):
        read_regular(path, st, 100)
    path.unlink()
    other.rename(path)  # another file under the same name
    with pytest.raises(Skipped, match="replaced while being opened"):
        read_regular(path, st, 100)
    os.mkfifo(tmp_path / "pipe.csv")
    with pytest.raises(Skipped, match="not a regular file"):
        refuse_outside(tmp_path, tmp_path / "pipe.csv", (tmp_path / "pipe.csv").lstat())


def test_problems_repeat_only_a_short_escaped_excerpt_of_the_file(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    header = "time,w1_mean," + "H" * 3000 + "HEADER-TAIL\x1b[31m\u202e"
    cell = "C" * 3000 + "CELL-TAIL"
    (inbox / "bad.csv").write_text(f"{header}\n2005-10-19T00:00:00Z,{cell},1\n")
    with served(tmp_path, IngestSource(name="inbox", folder=inbox, glob="*.csv")) as api:
        [out] = run(api, "inbox")
        listing = api.get(f"{V1}/ingestions").json()["items"]
    assert out["status"] == "rejected" and out["problems"]
    assert [p["row"] for p in out["problems"]][:1] == [1]
    assert any(p["row"] == 2 and p["column"] == "w1_mean" for p in out["problems"])
    shown = json.dumps(listing, ensure_ascii=False)
    for tail in ("HEADER-TAIL", "CELL-TAIL", "\x1b", "\u202e", "H" * 40, "C" * 40):
        assert tail not in shown
    for p in out["problems"]:
        assert len(p["msg"]) <= ingestions.MESSAGE_CHARS
        assert p["column"] is None or len(p["column"]) <= ingestions.EXCERPT_CHARS
    assert len(out["detail"]) <= ingestions.DETAIL_CHARS
    assert "'HHHHHHHHHHHHHHHHHHHHHHHHHHHHH...'" in shown  # an excerpt, quoted as it was


def test_escaped_excerpts() -> None:
    assert ingestions.excerpt("a\nb\x1bc\u202ed") == "a\\nb\\x1bc\\u202ed"
    assert ingestions.excerpt("x" * 50) == "x" * 29 + "..."
    msg = "the network's step; unknown point '" + "p" * 100 + "' in column \"it's\""
    assert ingestions.bound_message(msg) == (
        "the network's step; unknown point '" + "p" * 29 + "...' in column \"it's\""
    )
    many = [{"msg": f"problem {i}", "row": i, "loc": ["x"]} for i in range(30)]
    kept = ingestions.bound_problems(many)
    assert len(kept) == 21 and kept[-1]["msg"] == "and 10 more problems (not kept)"
    assert set(kept[0]) == {"msg", "row", "column", "field"}


# --- 3. credentials of a URL source -----------------------------------------------------------

SECRETS = {
    "FEED_TOKEN": "tok-SECRET-1",
    "FEED_KEY": "key-SECRET-2",
    "FEED_PW": "pw-SECRET-3",
}
IN_URL = "url-SECRET-4"


def test_credentials_come_from_the_environment_and_are_never_shown(
    tmp_path: Path,
    feeds: Callable[[], Feed],
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    for k, v in SECRETS.items():
        monkeypatch.setenv(k, v)
    feed = feeds()
    data = forecast_bytes(steps=30, seed=14)

    def guarded(h: Handler) -> None:
        import base64

        want = "Basic " + base64.b64encode(b"ccmpc:pw-SECRET-3").decode()
        query = urlsplit(h.path).query
        if (
            h.headers.get("X-Feed-Token") != "tok-SECRET-1"
            or h.headers.get("Authorization") != want
            or "key=key-SECRET-2" not in query
            or f"api_key={IN_URL}" not in query
        ):
            body(b"no", status=401)(h)
        else:
            body(data)(h)

    feed.routes["/latest.csv"] = guarded
    feed.routes["/moved.csv"] = redirect(
        f"http://elsewhere.invalid/x.csv?key={SECRETS['FEED_KEY']}"
    )
    creds: dict[str, Any] = {
        "allow_private": True,
        "headers_env": {"X-Feed-Token": "FEED_TOKEN"},
        "query_env": {"key": "FEED_KEY"},
        "username": "ccmpc",
        "password_env": "FEED_PW",
    }
    src = IngestSource(name="feed", url=feed.url(f"/latest.csv?api_key={IN_URL}&run=a"), **creds)
    moved = IngestSource(name="moved", url=feed.url(f"/moved.csv?api_key={IN_URL}"), **creds)
    caplog.set_level(logging.DEBUG)
    with served(tmp_path, src, moved) as api:
        [ok] = run(api, "feed")
        [refused] = run(api, "moved")
        feed.routes["/latest.csv"] = body(b"broken", status=500)
        [failed] = run(api, "feed")
        fc = api.get(f"{V1}/forecasts/{ok['forecast_id']}").json()
        shown = api.get(f"{V1}/ingestions").text + json.dumps(fc)
        with api.app.state.sessions() as s:
            stored = repr(
                s.execute(text("SELECT location, detail, problems FROM ingestions")).all()
            )
            stored += repr(s.execute(text("SELECT name, meta FROM forecasts")).all())
    assert ok["status"] == "ok", ok
    assert ok["location"] == feed.url("/latest.csv?api_key=***&run=***")
    assert fc["meta"]["location"] == ok["location"] and fc["name"] == "latest.csv"
    assert refused["status"] == "error"
    assert "a redirect to http://elsewhere.invalid/x.csv?key=*** refused" in refused["detail"]
    assert failed["status"] == "error" and failed["detail"] == (
        "cannot fetch: HTTP 500 Internal Server Error"
    )
    assert "HTTP Request: GET" in caplog.text  # httpx logged the requests, redacted
    for secret in [*SECRETS.values(), IN_URL]:
        assert secret not in shown and secret not in stored and secret not in caplog.text
    assert "tok-SECRET-1" not in repr(src) and "pw-SECRET-3" not in repr(src)


def test_credentials_in_the_url_or_unset_variables_are_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    with pytest.raises(ValueError, match="no user or password in the url .* password_env"):
        IngestSource(name="a", url="https://user:pw@feed.example.org/x.csv")
    monkeypatch.delenv("CCMPC_NOT_SET", raising=False)
    with pytest.raises(ValueError, match=r"headers_env\['Authorization'\] names 'CCMPC_NOT_SET'"):
        IngestSource(
            name="a",
            url="https://feed.example.org/x.csv",
            headers_env={"Authorization": "CCMPC_NOT_SET"},
        )
    with pytest.raises(ValueError, match="give username and password_env together"):
        IngestSource(name="a", url="https://feed.example.org/x.csv", username="u")


def test_rows_stored_before_are_shown_redacted_and_bounded(tmp_path: Path) -> None:
    with served(tmp_path) as api:
        with api.app.state.sessions.begin() as s:
            repo.add_ingestion(
                s,
                source="old",
                location="https://u:OLD-PW@feed.example.org/x.csv?api_key=OLD-SECRET",
                status="rejected",
                detail="upload rejected (1 problem): unknown point '" + "S" * 500 + "OLD-CELL'",
                problems=[{"msg": "unknown point '" + "S" * 500 + "OLD-CELL'", "row": 1}],
            )
        [item] = api.get(f"{V1}/ingestions").json()["items"]
    assert item["location"] == "https://***@feed.example.org/x.csv?api_key=***"
    shown = json.dumps(item)
    assert "OLD-" not in shown and "S" * 40 not in shown
