"""The interactive API docs work offline: Swagger UI at ``/docs`` and ReDoc at
``/redoc`` render every operation in headless Chromium from the service's own files, with no
Content-Security-Policy violation (but ReDoc's logo, below) and no request leaving the server
(every other request is aborted, as it would fail without internet)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from backend.app import create_app
from backend.config import Settings

# collects every violation the page reports, from before its first script runs
CSP_LISTENER = """
window.__csp = [];
document.addEventListener('securitypolicyviolation', (e) => {
  window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`);
});
"""

REDOC_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"


@dataclass
class DocsServer:
    base: str
    operations: set[tuple[str, str]]  # (method, path) of every operation the API documents


@pytest.fixture(scope="module")
def docs_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DocsServer]:
    root = tmp_path_factory.mktemp("docs-server")
    settings = Settings(database=root / "ccmpc.db", workdir=root / "work", workers=0)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    config = uvicorn.Config(
        create_app(settings, start_jobs=False), host="127.0.0.1", port=port, log_level="warning"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the server did not start"
        time.sleep(0.05)
    paths = httpx.get(f"{base}/openapi.json").json()["paths"]
    try:
        yield DocsServer(base, {(m.upper(), p) for p, ops in paths.items() for m in ops})
    finally:
        server.should_exit = True
        thread.join(10)


@dataclass
class Visit:
    page: Any
    outside: list[str] = field(default_factory=list)  # requests to anywhere but the server
    problems: list[str] = field(default_factory=list)  # CSP reports, page errors

    def violations(self) -> list[str]:
        return [*self.problems, *self.page.evaluate("window.__csp")]


@pytest.fixture
def visit(browser: Any, docs_server: DocsServer, tmp_path: Path) -> Iterator[Any]:
    contexts: list[Any] = []

    def open_page(path: str) -> Visit:
        ctx = browser.new_context(viewport={"width": 1400, "height": 900})
        contexts.append(ctx)
        ctx.add_init_script(CSP_LISTENER)
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        v = Visit(page)

        def route(r: Any) -> None:
            if r.request.url.startswith(docs_server.base + "/"):
                r.continue_()
            else:  # offline: nothing else answers
                v.outside.append(r.request.url)
                r.abort()

        ctx.route("**/*", route)
        page.on("pageerror", lambda exc: v.problems.append(f"page error: {exc}"))
        page.on(
            "console",
            lambda m: v.problems.append(m.text) if "Content Security Policy" in m.text else None,
        )
        page.goto(docs_server.base + path)
        return v

    yield open_page
    for ctx in contexts:
        ctx.close()


def test_swagger_ui_renders_every_operation_offline(visit: Any, docs_server: DocsServer) -> None:
    v = visit("/docs")
    v.page.wait_for_selector(".swagger-ui .opblock")
    v.page.wait_for_load_state("networkidle")
    shown = v.page.eval_on_selector_all(
        ".swagger-ui .opblock-summary",
        "els => els.map(e => [e.querySelector('.opblock-summary-method').textContent,"
        " e.querySelector('.opblock-summary-path').dataset.path])",
    )
    assert {(m, p) for m, p in shown} == docs_server.operations  # an operation may have 2 tags
    assert v.page.locator(".swagger-ui .info .title").inner_text().startswith("ccmpc")
    # an operation opens and shows its parameters and responses
    v.page.locator(".opblock-summary", has_text="/api/v1/plans/latest").first.click()
    v.page.wait_for_selector(".opblock.is-open .responses-table")
    assert v.outside == [] and v.violations() == []


def test_redoc_renders_every_operation_offline(visit: Any, docs_server: DocsServer) -> None:
    v = visit("/redoc")
    v.page.wait_for_selector("[data-section-id^='operation/']")
    v.page.wait_for_load_state("networkidle")
    ids = v.page.eval_on_selector_all(
        "[data-section-id^='operation/']", "els => els.map(e => e.dataset.sectionId)"
    )
    assert len(set(ids)) == len(docs_server.operations)
    # ReDoc's sidebar always shows Redocly's logo from its CDN (hard-coded, hidden when it does
    # not load): the policy blocks it before any request is made, and that is the only report
    assert v.outside == []
    violations = v.violations()
    assert violations and all(REDOC_LOGO in x and "img-src" in x for x in violations), violations
