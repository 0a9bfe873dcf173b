"""How soon the dashboard's Runs page shows its table, with and without Plotly loaded first.

Starts a real ``ccmpc serve`` (a temporary database with a few finished static runs) and opens
``#/runs`` in headless Chromium (Playwright, ``/usr/bin/chromium``) two ways:

- lazy: the dashboard as it is; Runs draws no chart, so plotly.min.js (~4.8 MB, ~1.4 MB gzip)
  is never fetched;
- eager: the same page with ``<script src="/static/vendor/plotly.min.js" defer>`` put back into
  the HTML (as it was before the lazy import): the app's module runs only after Plotly has been
  fetched and run.

It times from the navigation to the runs table in the DOM (``#runs-table``), cold (a new browser
context: nothing cached) and warm (a reload in the same context: plotly.min.js from the HTTP
cache), and prints medians of ``--repeat`` rounds and the eager/lazy ratios.

    python bench/runs_render.py [--repeat 7] [--runs 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.frontend.conftest import CHROMIUM, CHROMIUM_ARGS, Server, dashboard_server  # noqa: E402

PLOTLY_TAG = '<script src="/static/vendor/plotly.min.js" defer></script>\n'


def finish_runs(srv: Server, runs: int) -> None:
    """Queue ``runs`` static runs and wait until they are done (the Runs page lists them)."""
    ids = [
        srv.post("/api/v1/runs", json={"event": "oct2005", "controller": "static"}).json()["id"]
        for _ in range(runs)
    ]
    for job in ids:
        srv.wait(job)


def eager_index(route: Any) -> None:
    """The page with Plotly as a deferred script before the app, as before the lazy import."""
    response = route.fetch()
    html = response.text().replace('<script type="module"', PLOTLY_TAG + '  <script type="module"')
    route.fulfill(response=response, body=html)


def first_render(page: Any, url: str, *, reload: bool = False) -> float:
    """Seconds from the navigation to the runs table (table or empty note) in the DOM."""
    t0 = time.perf_counter()
    if reload:
        page.reload(wait_until="commit")
    else:
        page.goto(url, wait_until="commit")
    page.wait_for_selector("#runs-table, #runs-list .empty", state="attached", timeout=60_000)
    return time.perf_counter() - t0


def measure(browser: Any, base: str, token: str, eager: bool, repeat: int) -> dict[str, float]:
    cold: list[float] = []
    warm: list[float] = []
    loaded: list[bool] = []
    for _ in range(repeat):
        ctx = browser.new_context(viewport={"width": 1400, "height": 900})
        ctx.add_init_script(f"sessionStorage.setItem('ccmpc.token', {token!r});")
        page = ctx.new_page()
        if eager:
            page.route(f"{base}/", eager_index)
        cold.append(first_render(page, f"{base}/#/runs"))
        warm.append(first_render(page, f"{base}/#/runs", reload=True))
        page.wait_for_load_state("load")
        loaded.append(bool(page.evaluate("typeof window.Plotly !== 'undefined'")))
        ctx.close()
    assert all(loaded) if eager else not any(loaded), "Plotly loaded where it should not be"
    return {"cold": statistics.median(cold), "warm": statistics.median(warm)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--runs", type=int, default=3, help="finished static runs in the list")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, dashboard_server(Path(tmp), "bench") as (srv, _):
        finish_runs(srv, args.runs)
        base, token = srv.base, srv.write_token
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            measure(browser, base, token, False, 1)  # warm the server's static files
            lazy = measure(browser, base, token, False, args.repeat)
            eager = measure(browser, base, token, True, args.repeat)
            browser.close()
    print(f"Runs page first render, median of {args.repeat} (ms)")
    print("| load | lazy Plotly (not loaded) | Plotly loaded first | ratio |")
    print("| --- | ---: | ---: | ---: |")
    for k in ("cold", "warm"):
        print(f"| {k} | {lazy[k] * 1e3:,.0f} | {eager[k] * 1e3:,.0f} | {eager[k] / lazy[k]:.1f}x |")


if __name__ == "__main__":
    main()
