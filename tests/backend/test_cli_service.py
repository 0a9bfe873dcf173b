"""The service commands: one-line errors before anything says it started (``serve``), the
database they use printed, ``token`` refusing to create a database unless ``--create``, and
``serve``'s work folder a temporary directory by default (nothing beside the database)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from typer.testing import CliRunner

import backend.cli as cli
from backend.config import Settings

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for name in ("CCMPC_CONFIG", "CCMPC_DATABASE", "CCMPC_PORT", "CCMPC_WORKDIR"):
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def no_server(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if uvicorn is ever asked to serve."""
    import uvicorn

    def started(*_: Any, **__: Any) -> None:
        raise AssertionError("the server was started")

    monkeypatch.setattr(uvicorn, "run", started)
    monkeypatch.setattr(uvicorn.Server, "run", started)


@pytest.fixture
def taken_port() -> Iterator[int]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


def _error_line(output: str) -> str:
    lines = [ln for ln in output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("Error:")]
    assert len(errors) == 1, output
    return errors[0]


@pytest.mark.parametrize(
    ("args", "option", "allowed"),
    [
        (["--port", "99999"], "--port", "less than or equal to 65535"),
        (["--port", "-1"], "--port", "greater than or equal to 0"),
        (["--workers", "65"], "--workers", "less than or equal to 64"),
    ],
)
def test_serve_bad_option_is_one_error_line(
    tmp_path: Path, no_server: None, args: list[str], option: str, allowed: str
) -> None:
    result = runner.invoke(cli.app, ["serve", "--db", "svc.db", *args])
    assert result.exit_code == 2, result.output
    assert result.output.strip() == _error_line(result.output)  # nothing but the error
    assert f"'{option}'" in result.output and allowed in result.output
    assert "ccmpc service on" not in result.output
    assert list(tmp_path.iterdir()) == []


def test_a_bad_setting_from_the_environment_names_the_setting(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_server: None
) -> None:
    monkeypatch.setenv("CCMPC_PORT", "99999")
    result = runner.invoke(cli.app, ["serve", "--db", "svc.db"])
    assert result.exit_code == 2
    error = _error_line(result.output)
    assert "setting 'port' (from the CCMPC_* environment)" in error and "65535" in error


def test_a_network_that_cannot_load_is_one_error_line_before_starting(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_server: None
) -> None:
    monkeypatch.setenv("CCMPC_NETWORKS", '["astlingen", "nosuch"]')
    result = runner.invoke(cli.app, ["serve", "--db", "svc.db"])
    assert result.exit_code == 2, result.output
    error = _error_line(result.output)
    assert error.startswith("Error: Invalid value for 'networks':")
    assert "'nosuch'" in result.output.split(error, 1)[1]  # each problem below it
    assert "Traceback" not in result.output and "ccmpc service on" not in result.output
    assert list(tmp_path.iterdir()) == []


def test_serve_on_a_port_in_use_says_so_before_starting(tmp_path: Path, taken_port: int) -> None:
    """The real command, in its own process: the socket is bound before anything is printed."""
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend.cli",
            "serve",
            "--db",
            "svc.db",
            "--port",
            str(taken_port),
            "--workers",
            "0",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert res.returncode == 2, res.stderr
    assert res.stdout == ""
    assert res.stderr.strip() == (
        f"Error: Invalid value for '--port': cannot listen on 127.0.0.1:{taken_port}: "
        "Address already in use"
    )
    assert list(tmp_path.iterdir()) == []  # no database, no work folder


def test_serve_works_in_a_temporary_folder_and_announces_after_binding(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without --workdir the work folder is a temporary directory, removed when the service
    stops; nothing is created beside the database (not `svc.db.work/`)."""
    import uvicorn

    import backend.app

    seen: dict[str, Any] = {}

    def create_app(settings: Settings, **kw: Any) -> object:
        seen["settings"] = settings
        seen["networks"] = kw.get("networks")  # loaded once, before listening
        return SimpleNamespace(state=SimpleNamespace())  # serve tells it how to see a stop

    def run(self: Any, sockets: list[socket.socket] | None = None) -> None:
        assert sockets is not None and len(sockets) == 1
        seen["port"] = sockets[0].getsockname()[1]
        seen["workdir_existed"] = Path(seen["settings"].workdir).is_dir()

    monkeypatch.setattr(backend.app, "create_app", create_app)
    monkeypatch.setattr(uvicorn.Server, "run", run)
    result = runner.invoke(cli.app, ["serve", "--db", "svc.db", "--port", "0"])
    assert result.exit_code == 0, result.output
    assert [n.name for n in seen["networks"]] == ["astlingen"]
    work = Path(seen["settings"].workdir)
    assert seen["workdir_existed"] and not work.exists()  # removed afterwards
    assert work.parent == Path(tempfile.gettempdir())
    assert f"ccmpc service on http://127.0.0.1:{seen['port']} " in result.output
    assert f"database {tmp_path / 'svc.db'}" in result.output
    assert list(tmp_path.iterdir()) == []  # the app (not called here) creates the database


def test_settings_work_path_is_never_beside_the_database(tmp_path: Path) -> None:
    settings = Settings(database=tmp_path / "svc.db")
    work = settings.work_path
    try:
        assert work.is_dir() and work.parent == Path(tempfile.gettempdir())
        assert settings.work_path == work  # one per settings
        assert list(tmp_path.iterdir()) == []
    finally:
        work.rmdir()
    assert Settings(workdir=tmp_path / "w").work_path == tmp_path / "w"


def test_serve_help_says_where_the_database_and_the_work_folder_go() -> None:
    result = runner.invoke(cli.app, ["serve", "--help"], env={"COLUMNS": "200"})
    text = " ".join(result.output.split())
    assert "ccmpc.db in the current folder" in text
    assert "a temporary directory, removed when the service stops" in text


# --- the database of a command ----------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["token", "create", "--name", "ops", "--scope", "write"],
        ["token", "list"],
        ["token", "revoke", "1"],
    ],
)
def test_token_commands_do_not_create_a_database(tmp_path: Path, args: list[str]) -> None:
    for db in ([], ["--db", str(tmp_path / "elsewhere" / "svc.db")]):
        result = runner.invoke(cli.app, [*args, *db])
        assert result.exit_code == 2, result.output
        path = Path(db[1]) if db else tmp_path / "ccmpc.db"
        assert _error_line(result.output) == (
            f"Error: no database at {path}; give --db with the service's database, or add "
            "--create to create a new one there"
        )
        assert result.stdout == ""
    assert list(tmp_path.iterdir()) == []


def test_token_commands_print_the_database_they_use(tmp_path: Path) -> None:
    db = tmp_path / "svc.db"
    made = runner.invoke(
        cli.app,
        ["token", "create", "--name", "ops", "--scope", "read", "--db", str(db), "--create"],
    )
    assert made.exit_code == 0, made.output
    assert made.stdout.startswith("ccmpc_") and len(made.stdout.splitlines()) == 1
    assert f"Database: {db}" in made.stderr.splitlines()
    listed = runner.invoke(cli.app, ["token", "list", "--db", str(db)])
    assert listed.exit_code == 0, listed.output
    assert f"Database: {db}" in listed.stderr.splitlines() and " ops" in listed.stdout
    assert runner.invoke(cli.app, ["token", "revoke", "1", "--db", str(db)]).exit_code == 0
    relative = runner.invoke(cli.app, ["token", "list", "--db", "svc.db"])  # cwd is tmp_path
    assert f"Database: {db}" in relative.stderr.splitlines()


def test_ingest_prints_its_database(tmp_path: Path) -> None:
    (tmp_path / "inbox").mkdir()
    result = runner.invoke(cli.app, ["ingest", "--once", str(tmp_path / "inbox"), "--db", "x.db"])
    assert result.exit_code == 0, result.output
    assert f"Database: {tmp_path / 'x.db'}" in result.stderr.splitlines()
