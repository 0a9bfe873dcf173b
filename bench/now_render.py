"""How fast the Now page draws and follows the operations loop.

Starts a real ``ccmpc serve`` with the operations loop on a replay clock (astlingen, 12-step
horizon), posts a forecast and every tank's observation, and drives headless Chromium:

* first render, cold: a fresh browser context (no cache) opening ``#/now`` until the
  schematic, the tank table and every tank's timeline are drawn (the light SVG timeline, or
  Plotly's chart of a version before it: the script measures both);
* first render, warm: the same context opening it again (static files cached);
* update latency: after a new step is posted (observations, then the clock moved), wall time
  until the page shows that step: from the step's row (its ``created_at``, the service's wall
  clock) to the page's own time of showing it (``#now-updated[data-shown-at]``), and from the
  posting to this script seeing it, with the page polling every ``--poll`` ms (default 60 s: the
  step comes by the event stream, ``GET /operations/events``; ``--poll 1000`` and a service
  without the stream measure the polling); and the time one refresh takes (load + draw,
  measured by the page itself).

Prints medians over ``--repeat`` rounds (the machine is noisy) and the load average.

    python bench/now_render.py [--repeat 5] [--poll 60000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.frontend.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.frontend.ops_server import OpsServer, ops_server, step_time  # noqa: E402

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)


def drawn(page: Any, ops: OpsServer) -> None:
    page.wait_for_selector("#now-updated[data-step-id]:not([data-step-id=''])", state="attached")
    for t in ops.tanks:  # a timeline drawn: light SVG (since issue 30), or Plotly's (before)
        box = f"#chart-now-{t['name']}"
        page.wait_for_selector(f"{box} svg.timeline, {box} .main-svg", state="attached")


def open_now(ctx: Any, ops: OpsServer, poll: int) -> tuple[Any, float]:
    page = ctx.new_page()
    t0 = time.perf_counter()
    page.goto(f"{ops.srv.base}/#/now?poll={poll}")
    drawn(page, ops)
    return page, time.perf_counter() - t0


def context(browser: Any, ops: OpsServer) -> Any:
    ctx = browser.new_context(viewport={"width": 1440, "height": 900})
    ctx.add_init_script(f"sessionStorage.setItem('ccmpc.token', {ops.srv.read_token!r});")
    return ctx


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--poll", type=int, default=60000, help="the page's polling interval (ms)")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    cold: list[float] = []
    warm: list[float] = []
    update: list[float] = []
    from_row: list[float] = []
    load = [os.getloadavg()[0]]
    refresh: list[float] = []
    kinds: set[str] = set()
    with (
        tempfile.TemporaryDirectory() as tmp,
        ops_server(Path(tmp), "astlingen") as ops,
        sync_playwright() as pw,
    ):
        ops.forecast(step_time(T0, -2), level=0.05, steps=48 + args.repeat)
        ops.step_at(T0, {t["name"]: 0.5 for t in ops.tanks})
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        for k in range(args.repeat):
            ctx = context(browser, ops)
            page, s = open_now(ctx, ops, args.poll)
            cold.append(s)
            page.close()
            page, s = open_now(ctx, ops, args.poll)
            warm.append(s)
            svg = page.locator("#now-timelines svg.timeline").count()
            kinds.add("light SVG" if svg else "Plotly")
            t = step_time(T0, k + 1)
            t0 = time.perf_counter()
            cur = ops.step_at(t, {tk["name"]: 0.5 + 0.04 * (k + 1) for tk in ops.tanks})
            sid = cur["step_id"]  # its settings pushed by the event stream, or the whole page
            page.wait_for_selector(
                f"#now-updated[data-pushed='{sid}'], #now-updated[data-step-id='{sid}']",
                state="attached",
                timeout=60_000,
            )
            update.append(time.perf_counter() - t0)
            # when the page showed it (its own wall clock, ms: the same machine's clock)
            shown = float(page.get_attribute("#now-updated", "data-shown-at") or "nan") / 1000
            hist = ops.srv.get(
                "/api/v1/operations/history", params={"network": ops.network, "limit": 1}
            ).json()
            made = datetime.fromisoformat(hist["steps"]["items"][0]["created_at"]).timestamp()
            from_row.append(shown - made)
            refresh.append(float(page.get_attribute("#now-updated", "data-ms") or "nan") / 1000)
            ctx.close()
        browser.close()
    load.append(os.getloadavg()[0])
    med = statistics.median
    print(
        f"rounds: {args.repeat}, page polling every {args.poll} ms, astlingen (6 tanks); "
        f"load average {load[0]:.2f} before, {load[1]:.2f} after; "
        f"timelines drawn as {' and '.join(sorted(kinds))}"
    )
    print("| measure | median (s) | min (s) | max (s) |")
    print("| --- | ---: | ---: | ---: |")
    for name, xs in (
        ("first render, cold", cold),
        ("first render, warm", warm),
        ("update latency (step posted -> shown)", update),
        ("update latency (step's row -> shown)", from_row),
        ("one refresh (load + draw)", refresh),
    ):
        print(f"| {name} | {med(xs):.3f} | {min(xs):.3f} | {max(xs):.3f} |")


if __name__ == "__main__":
    main()
