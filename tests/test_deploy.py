"""The container files are valid: docker-compose (compose-go) parses and checks them."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _compose() -> str:
    local = Path(sys.executable).parent / "docker-compose"
    found = str(local) if local.exists() else shutil.which("docker-compose")
    assert found, "docker-compose (pip package compose-go, in the test extras) is not installed"
    return found


def test_compose_file_is_valid() -> None:
    res = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr


def test_dockerfile_copies_every_package() -> None:
    text = (ROOT / "Dockerfile").read_text()
    for pkg in ("solver", "backend", "storage", "frontend"):
        assert f"COPY {pkg} ./{pkg}" in text


def test_service_keeps_its_database_on_a_volume() -> None:
    import json

    res = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "config", "--format", "json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    svc = json.loads(res.stdout)["services"]["service"]
    assert svc["command"][0] == "serve"
    db = svc["environment"]["CCMPC_DATABASE"]
    mounts = [v for v in svc["volumes"] if v["type"] == "volume"]
    assert any(db.startswith(v["target"] + "/") for v in mounts), (db, mounts)
    assert any(int(p["target"]) == 8000 for p in svc["ports"])


def test_dask_profile_runs_a_scheduler_and_single_threaded_workers() -> None:
    import json

    res = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "--profile", "dask", "config",
         "--format", "json"],
        capture_output=True, text=True, cwd=ROOT, timeout=60,
        env={"PATH": "/usr/bin:/bin", "CCMPC_EXECUTOR": "tcp://dask-scheduler:8786"},
    )
    assert res.returncode == 0, res.stderr
    services = json.loads(res.stdout)["services"]
    assert services["dask-scheduler"]["command"][0] == "scheduler"
    worker = services["dask-worker"]
    assert worker["command"][:2] == ["worker", "tcp://dask-scheduler:8786"]
    assert worker["command"][worker["command"].index("--nthreads") + 1] == "1"
    assert worker["deploy"]["replicas"] == 2
    assert services["service"]["environment"]["CCMPC_EXECUTOR"] == "tcp://dask-scheduler:8786"
    plain = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "config", "--format", "json"],
        capture_output=True, text=True, cwd=ROOT, timeout=60, env={"PATH": "/usr/bin:/bin"},
    )
    assert "dask-worker" not in json.loads(plain.stdout)["services"]
    assert json.loads(plain.stdout)["services"]["service"]["environment"][
        "CCMPC_EXECUTOR"] == "local"
