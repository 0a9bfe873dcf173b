"""The sign-in form in the browser (issue 27): a person signs in with a name and password, the
dashboard then works without a token (the session cookie, which no script can read, and the
CSRF token on writes), a reload keeps the session, signing out ends it."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.frontend.conftest import Server, Tab, ccmpc_command, dashboard_server

PASSWORD = "a long enough password"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("login-server")
    with dashboard_server(root, "login") as (srv, _):
        added = subprocess.run(
            [
                *ccmpc_command(),
                "user",
                "add",
                "anna",
                "--role",
                "admin",
                "--password-stdin",
                "--db",
                str(root / "ccmpc.db"),
            ],
            input=PASSWORD + "\n",
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert added.returncode == 0, added.stderr
        yield srv


@pytest.mark.slow
def test_sign_in_work_reload_and_sign_out(new_tab: Any, server: Server, tmp_path: Path) -> None:
    tab: Tab = new_tab(token=None)
    page = tab.open("#/runs")
    dialog = page.locator("#login-dialog")
    dialog.wait_for(state="visible")
    page.fill("#login-name", "anna")
    page.fill("#login-password", "not the password")
    page.click("#login-ok")
    page.locator("#login-error", has_text="wrong name or password").wait_for()
    assert dialog.is_visible()
    page.fill("#login-password", PASSWORD)
    page.click("#login-ok")
    page.wait_for_selector("#launch-form")  # an admin may launch runs: GET /auth/me said so
    assert not dialog.is_visible()
    assert page.locator("#auth-state").inner_text() == "anna (admin)"
    assert page.locator("#auth-logout").is_visible()
    assert "ccmpc_session" not in page.evaluate("document.cookie")  # HttpOnly
    assert page.evaluate("sessionStorage.getItem('ccmpc.token')") is None  # no token pasted
    tab.shot("signed-in")
    # a write through the dashboard's client: the session and its CSRF token pass the guard
    status = page.evaluate(
        "async () => { const m = await import('/static/js/api.js'); "
        "try { await m.api.createPlan({horizon: -1}); return 0; } "
        "catch (e) { return e.status; } }"
    )
    assert status == 422, status
    page.reload()  # the cookie lasts: no second question
    page.wait_for_selector("#launch-form")
    assert not dialog.is_visible()
    page.click("#auth-logout")
    page.locator("#auth-state", has_text="not signed in").wait_for()
    page.locator("#login-dialog").wait_for(state="visible")  # the page asks again
    me = page.evaluate("async () => (await fetch('/api/v1/auth/me')).status")
    assert me == 401
