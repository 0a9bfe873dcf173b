"""Load: ``bench/load.py`` briefly against a real ``ccmpc serve`` on 127.0.0.1 (it
starts the service itself, in a temporary directory): concurrent readers while forecasts are
uploaded, plans made and two sweeps run. No server error, every accepted write there afterwards
(also after a restart), the token nowhere in the service's log. Speed is reported by the
script (docs/reliability.md), never asserted here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def test_load_loses_nothing_and_never_fails(tmp_path: Path) -> None:
    out = tmp_path / "load.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "bench" / "load.py"),
            "--duration",
            "6",
            "--readers",
            "4",
            "--upload-every",
            "0.3",
            "--sweep-controllers",
            "static",
            "--restart",
            "--workdir",
            str(tmp_path / "svc"),
            "--json",
            str(out),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.exists(), proc.stdout + proc.stderr
    s = json.loads(out.read_text())["summary"]
    assert s["reads"] > 50 and s["read_5xx"] == 0 and s["read_errors"] == 0, s
    assert s["uploads_accepted"] >= 5 and s["plans_accepted"] >= 1, s
    assert s["sweeps_accepted"] == 2 and set(s["sweep_state"].values()) == {"done"}, s
    assert s["write_5xx"] == 0 and s["write_errors"] == [] and s["writes_refused"] == {}, s
    assert s["writes_lost"] == [] and s["writes_lost_after_restart"] == [], s
    assert s["token_in_server_log"] is False
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "writes lost: 0; after a restart: 0" in proc.stdout
    log = (tmp_path / "svc" / "serve.log").read_text()
    assert '"GET /api/v1/runs' in log  # the access log was written (and holds no token)
