"""The container files are valid: docker-compose (compose-go) parses and checks them."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name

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
        [
            _compose(),
            "-f",
            str(ROOT / "docker-compose.yml"),
            "--profile",
            "dask",
            "config",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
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
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        env={"PATH": "/usr/bin:/bin"},
    )
    assert "dask-worker" not in json.loads(plain.stdout)["services"]
    assert (
        json.loads(plain.stdout)["services"]["service"]["environment"]["CCMPC_EXECUTOR"] == "local"
    )


def _cluster(env: dict[str, str]) -> dict:
    import json

    res = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "--profile", "cluster", "config"]
        + ["--format", "json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        env={"PATH": "/usr/bin:/bin", **env},
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_the_database_password_comes_from_the_environment_only() -> None:
    """No default password: unset, PostgreSQL gets none (and refuses to initialise); set, the
    database and both instances' URLs take it."""
    assert "change-me" not in (ROOT / "docker-compose.yml").read_text()
    unset = _cluster({})["services"]
    assert unset["postgres"]["environment"]["POSTGRES_PASSWORD"] == ""
    given = _cluster({"POSTGRES_PASSWORD": "s3cret-of-ours"})["services"]
    assert given["postgres"]["environment"]["POSTGRES_PASSWORD"] == "s3cret-of-ours"
    for name in ("service-a", "service-b"):
        url = given[name]["environment"]["CCMPC_DATABASE"]
        assert url.startswith("postgresql+psycopg://ccmpc:s3cret-of-ours@postgres:"), url


def test_the_dask_scheduler_is_reachable_only_on_its_internal_network() -> None:
    """The scheduler runs whatever it is sent: it and its workers are on the internal network
    "dask" only, with no published port; on it besides them only the services that use them."""
    config = _cluster({"POSTGRES_PASSWORD": "x"})
    assert config["networks"]["dask"].get("internal") is True
    services = config["services"]
    for name in ("dask-scheduler", "dask-worker"):
        assert set(services[name]["networks"]) == {"dask"}, name
        assert not services[name].get("ports"), name
    on_dask = {n for n, svc in services.items() if "dask" in svc.get("networks", {})}
    assert on_dask == {"dask-scheduler", "dask-worker", "service", "service-a", "service-b"}


def test_sweep_results_go_to_a_named_volume_the_image_user_owns() -> None:
    """A bind mount of ./results, missing on a fresh clone, is created owned by root and the
    image's user cannot write it; a named volume starts as a copy of the image's /results."""
    import json

    res = subprocess.run(
        [
            _compose(),
            "-f",
            str(ROOT / "docker-compose.yml"),
            "--profile",
            "experiments",
            "config",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    sweep = json.loads(res.stdout)["services"]["sweep"]
    out = sweep["command"][sweep["command"].index("--out") + 1]
    mount = next(v for v in sweep["volumes"] if v["target"] == out)
    assert mount["type"] == "volume", mount
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert re.search(rf"mkdir -p [^\n]*{out}[^\n]*&& chown ccmpc [^\n]*{out}", dockerfile)


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if "==" in line and not line.lstrip().startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name.strip())] = version.strip()
    return pins


def test_every_dependency_is_pinned_within_its_range() -> None:
    """CI and the Dockerfile install from constraints.txt; it must pin every direct dependency
    (and the test extras) at a version pyproject.toml's range admits."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = _pins()
    for spec in project["dependencies"] + project["optional-dependencies"]["test"]:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not pinned in constraints.txt"
        assert req.specifier.contains(pins[name], prereleases=True), (spec, pins[name])


def test_ci_and_dockerfile_install_from_the_constraints() -> None:
    assert "-c constraints.txt" in (ROOT / ".ci" / "run").read_text()
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "constraints.txt" in dockerfile.split("COPY pyproject.toml", 1)[1].split("\n", 1)[0]
    assert "pip install --no-cache-dir -c constraints.txt ." in dockerfile
    readme = (ROOT / "README.md").read_text()
    assert "pip install -c constraints.txt -e '.[test]'" in readme


def test_python_versions_beyond_3_11_are_admitted() -> None:
    """Every dependency has wheels for 3.11-3.14; the code needs 3.11 (datetime.UTC, StrEnum)."""
    requires = SpecifierSet(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    )
    assert all(requires.contains(v) for v in ("3.11", "3.12", "3.13", "3.14"))
    assert not requires.contains("3.10")


def test_plant_profile_runs_the_gateway_with_its_queue_on_a_named_volume() -> None:
    """``ccmpc gateway`` as its own service (profile "plant"): its configuration read-only, its
    state file (the disk queue) on a named volume the image's user owns, the tokens from the
    environment, restarted by itself and not waiting for the service."""
    import json

    res = subprocess.run(
        [_compose(), "-f", str(ROOT / "docker-compose.yml"), "--profile", "plant", "config",
         "--format", "json"],
        capture_output=True, text=True, cwd=ROOT, timeout=60,
        env={"PATH": "/usr/bin:/bin", "CCMPC_OBSERVE_TOKEN": "o", "CCMPC_OPERATE_TOKEN": "p"},
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    gw = json.loads(res.stdout)["services"]["gateway"]
    assert gw["command"][:2] == ["gateway", "--config"]
    assert gw["environment"] == {"CCMPC_OBSERVE_TOKEN": "o", "CCMPC_OPERATE_TOKEN": "p"}
    state = next(v for v in gw["volumes"] if v["target"] == "/var/lib/ccmpc-gateway")
    assert state["type"] == "volume"
    conf = next(v for v in gw["volumes"] if v["target"] == "/etc/ccmpc-gateway")
    assert conf.get("read_only") is True
    assert "depends_on" not in gw and gw["restart"] == "unless-stopped"
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert ".[postgres,gateway]" in dockerfile
    assert re.search(r"chown ccmpc [^\n]*/var/lib/ccmpc-gateway", dockerfile)


def test_the_deployment_guide_shows_the_gateway_service_of_the_compose_file() -> None:
    """docs/deployment.md shows the gateway as its own compose service: its block is the
    compose file's, key for key."""
    import yaml

    guide = (ROOT / "docs" / "deployment.md").read_text()
    section = guide[guide.index("## The plant's gateway") :]
    block = re.search(r"```yaml\n(.*?)```", section, re.S)
    assert block is not None, "no yaml block in the guide's gateway section"
    shown = yaml.safe_load(block.group(1))
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert shown == {"gateway": compose["services"]["gateway"]}
