"""The digital twin against a real ``ccmpc serve`` process on oct2005.

- The twin, flat out, gives the total CSO and WWTP volume of ``ccmpc simulate`` with the same
  controller and forecast within 1 % (on the event's first storm, 48 steps). Not identical:
  the service plans each step from what it was sent and stored (observations, the uploaded
  forecast rows) with its own controller state between steps (the previous settings of its
  stored step), where the closed loop keeps one controller object for the whole event.
- Kill -9 of the service in the middle of a twin run in (accelerated) real time, then a restart
  on the same database (before the kill, the dashboard's Now page is photographed at 1440x900
  and 800x1100 in Chromium, every tank drawn with its fill): no observation is lost (the twin
  queues and retries), the loop resumes,
  past the last step's validity the twin applied the safe rule (the base case), and the gap is
  visible in the steps the service stored.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pytest

from solver.network import load_network
from tests.backend.served import Served, ccmpc
from tests.backend.test_twin_opcua import STEPS as STORM_STEPS
from tests.backend.test_twin_opcua import storm_network

pytestmark = pytest.mark.slow

STEPS = 1151  # oct2005 in 300 s steps
DT = 300.0
START = datetime(2005, 10, 19, tzinfo=UTC)
CONFIG = """
[operations]
enabled = true
network = "astlingen"
controller = "ccmpc"
gamma = 0.9
horizon = 24
clock = "replay"
tick_s = 0.02
"""


def _cli(*args: str, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    return ccmpc(*args, cwd=cwd, timeout=timeout)


@pytest.fixture
def service(tmp_path: Path, sim_workdir: Path) -> Any:
    svc = Served(tmp_path, sim_workdir, config=CONFIG)
    token = svc.token(name="twin")
    svc.start()
    yield svc, token
    svc.stop()


def _t(text: str) -> datetime:
    t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _twin_args(svc: Served, token: str, tmp: Path, *extra: str) -> list[str]:
    return [
        "twin",
        "--server",
        svc.url,
        "--token",
        token,
        "--event",
        "oct2005",
        "--controller",
        "ccmpc",
        "--horizon",
        "24",
        "--workdir",
        str(svc.workdir),
        "--json",
        str(tmp / "twin.json"),
        *extra,
    ]


def test_the_twin_gives_simulates_kpis_within_one_percent(
    tmp_path: Path, sim_workdir: Path
) -> None:
    """Flat out on oct2005's first storm (:func:`storm_network`: 48 steps, CSO), not the
    whole event (1151 steps, 380 s of the file's 520 s at load 8): the same comparison with
    ``ccmpc simulate`` on the same window. The Now page's photograph during a twin run is
    test_kill_9's (it was taken here too, at step 400)."""
    network = storm_network(tmp_path)
    svc = Served(tmp_path, sim_workdir, config=f'networks = ["{network}"]\n' + CONFIG)
    token = svc.token(name="twin")
    svc.start()
    try:
        sim = _cli(
            "simulate",
            "--network",
            str(network),
            "--event",
            "oct2005",
            "--controller",
            "ccmpc",
            "--horizon",
            "24",
            "--workdir",
            str(svc.workdir),
            "--json",
            str(tmp_path / "sim.json"),
            cwd=tmp_path,
        )
        assert sim.returncode == 0, sim.stderr
        args = _twin_args(svc, token, tmp_path, "--speed", "max", "--network", str(network))
        twin = subprocess.run(
            [sys.executable, "-m", "backend.cli", *args],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=(tmp_path / "twin.log").open("wb"),
            timeout=600,
        )
        assert twin.returncode == 0, (tmp_path / "twin.log").read_text()[-3000:]
        stored = svc.rows("SELECT count(*) FROM observations WHERE network = 'astlingen'")[0][0]
    finally:
        svc.stop()
    want = json.loads((tmp_path / "sim.json").read_text())
    got = json.loads((tmp_path / "twin.json").read_text())
    assert got.keys() == want.keys()
    assert want["kpis"]["total"] > 100  # the window spills: the comparison says something
    for kpi in ("total", "wwtp"):
        assert got["kpis"][kpi] == pytest.approx(want["kpis"][kpi], rel=0.01), kpi
    tw = got["params"]["twin"]
    assert tw["steps"] == STORM_STEPS and tw["undelivered"] == 0 and not tw["rejected"]
    assert tw["local_fallback_steps"] == 0 and tw["fallback_steps"] == 0  # every step planned
    assert stored == STORM_STEPS * 6 * 2  # every tank's volume and depth at every step


def _wait_for_model_time(
    svc: Served,
    token: str,
    until: datetime,
    first: float = 180.0,
    stall: float = 45.0,
    cap: float = 600.0,
) -> None:
    """Wait until the service's newest step is at ``until``: fail when no step came within
    ``first`` s, when the model time has not moved for ``stall`` s since (the loop is stuck)
    or after ``cap`` s in all. A loaded machine slows the twin down but keeps it moving, so no
    fixed wall-clock budget for the whole way is assumed."""
    h = {"Authorization": f"Bearer {token}"}
    start = last_move = time.monotonic()
    seen: datetime | None = None
    while (
        time.monotonic() - last_move < (first if seen is None else stall)
        and time.monotonic() - start < cap
    ):
        try:
            r = httpx.get(
                f"{svc.url}/api/v1/operations/current",
                headers=h,
                timeout=2,
                params={"network": "astlingen"},
            )
            now = r.json().get("time") if r.status_code == 200 else None
            if now is not None:  # None: no step yet
                t = _t(now)
                if t >= until:
                    return
                if seen is None or t > seen:
                    seen, last_move = t, time.monotonic()
        except (httpx.HTTPError, KeyError, TypeError):
            pass
        time.sleep(0.1)
    raise AssertionError(
        f"the service did not reach {until} (last step {seen}, "
        f"{time.monotonic() - start:.0f} s): {svc.log.read_text()[-3000:]}"
    )


def _photograph_now(svc: Served, token: str, tmp: Path, tag: str) -> None:
    """Now during the twin run, at both sizes: every tank drawn with a fill (observed)."""
    from playwright.sync_api import sync_playwright

    from tests.frontend.conftest import CHROMIUM, CHROMIUM_ARGS

    tanks = {t.name for t in load_network("astlingen").tanks}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 1440, "height": 900})
            ctx.add_init_script(f"sessionStorage.setItem('ccmpc.token', {token!r});")
            page = ctx.new_page()
            page.goto(f"{svc.url}/#/now?poll=500")
            for name in sorted(tanks):
                sel = f"#now-schematic g[data-tank='{name}'][data-fill]:not([data-fill=''])"
                page.wait_for_selector(sel, state="attached", timeout=30_000)
            # the first refresh complete (status written after the charts), not mid-render
            page.wait_for_selector("#now-updated[data-renders]", state="attached", timeout=30_000)
            for w, h in ((1440, 900), (800, 1100)):
                page.set_viewport_size({"width": w, "height": h})
                page.wait_for_timeout(700)
                shot = tmp / f"now-twin-{tag}-{w}x{h}.png"
                page.screenshot(path=str(shot))
                assert shot.stat().st_size > 10_000
            drawn = {
                g.get_attribute("data-tank"): g.get_attribute("data-source")
                for g in page.locator("#now-schematic g.sch-tank").all()
            }
            assert set(drawn) == tanks and "none" not in drawn.values(), drawn
        finally:
            browser.close()


def test_kill_9_of_the_service_in_the_middle_of_a_twin_run(
    service: tuple[Served, str], tmp_path: Path
) -> None:
    svc, token = service
    speed = 4000.0  # 0.075 wall seconds per control step: about 90 s for the event
    twin = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "backend.cli",
            *_twin_args(svc, token, tmp_path, "--speed", str(speed)),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=(tmp_path / "twin.log").open("wb"),
    )
    try:
        _wait_for_model_time(svc, token, START + timedelta(seconds=400 * DT))
        _photograph_now(svc, token, tmp_path, "before-kill")
        svc.kill()
        time.sleep(4.0)  # about 50 control steps: far past the settings' validity (2 steps)
        svc.start()
        out, _ = twin.communicate(timeout=600)
    finally:
        if twin.poll() is None:
            twin.kill()
    log = (tmp_path / "twin.log").read_text()
    assert twin.returncode == 0, log[-3000:]
    tw = json.loads((tmp_path / "twin.json").read_text())["params"]["twin"]
    assert tw["steps"] == STEPS and tw["undelivered"] == 0 and not tw["rejected"]
    assert tw["retries"] > 0 and tw["local_fallback_steps"] > 0 and tw["max_gap_s"] >= 3 * DT
    # no observation lost: every tank's volume and depth at every step, once
    count, distinct = svc.rows(
        "SELECT count(*), count(DISTINCT time) FROM observations WHERE network = 'astlingen'"
    )[0]
    assert count == STEPS * 12 and distinct == STEPS
    # the loop resumed, and the gap is visible in the steps it stored
    steps = {
        _t(str(t)): _t(str(v))
        for t, v in svc.rows(
            "SELECT time, valid_until FROM operation_steps WHERE network = 'astlingen'"
        )
    }
    times = sorted(steps)
    gaps = [
        (a, b) for a, b in zip(times, times[1:], strict=False) if (b - a).total_seconds() > 2 * DT
    ]
    assert gaps, "no gap in the stored steps"
    assert times[-1] >= START + timedelta(seconds=(STEPS - 10) * DT)
    # in the gap, past the last step's validity, the twin applied the safe rule (base case)
    # the kill's gap: the longest (a loaded machine may leave shorter ones elsewhere)
    before, after = max(gaps, key=lambda g: g[1] - g[0])
    until = steps[before]
    safe = load_network("astlingen").bc_settings
    applied = svc.rows(
        "SELECT time, settings, note FROM applied_settings "
        "WHERE network = 'astlingen' ORDER BY time"
    )
    assert len({str(r[0]) for r in applied}) == STEPS
    in_gap = [(t, json.loads(s), n) for t, s, n in applied if until <= _t(str(t)) < after]
    assert in_gap and all(s == safe for _, s, _ in in_gap)
    assert any(n.startswith("twin fallback") for _, _, n in in_gap)  # decided by the twin
