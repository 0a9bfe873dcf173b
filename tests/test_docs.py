"""The documentation says what the code does: every command and option docs/cli.md shows exists
(and every option a command has is shown), every option a benchmark's usage line shows exists,
and every relative link in the Markdown files resolves."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _help(argv: list[str]) -> str:
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", "TERM": "dumb"}
    res = subprocess.run(
        argv + ["--help"], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120
    )
    assert res.returncode == 0, (argv, res.stderr)
    return res.stdout


def _cli_usage() -> dict[str, set[str]]:
    """docs/cli.md's usage block: command (``token create``, ``sweep``) -> its options."""
    text = (ROOT / "docs" / "cli.md").read_text()
    block = text.split("# Command line", 1)[1].split("```text", 1)[1].split("```", 1)[0]
    usage: dict[str, set[str]] = {}
    current = ""
    for line in block.splitlines():
        if line.startswith("ccmpc "):
            words = line.split()
            cmd = [words[1]]
            if words[1] in ("token", "user", "forecast", "network") and len(words) > 2:
                cmd.append(words[2])
            current = " ".join(cmd)
            usage.setdefault(current, set())
        if current:
            usage[current] |= set(OPTION.findall(line))
    return usage


USAGE = _cli_usage()
CLI = [sys.executable, "-c", "from backend.cli import main; main()"]


def test_the_cli_page_lists_the_commands() -> None:
    help_text = _help(CLI)
    listed = {c.split()[0] for c in USAGE}
    shown = set(re.findall(r"^\s{2,}([a-z][a-z-]+)\s", help_text.split("Commands:", 1)[1], re.M))
    assert listed == shown, f"docs/cli.md {sorted(listed)} vs --help {sorted(shown)}"


def _command_help(command: str) -> str:
    """``ccmpc COMMAND --help`` in this process (Typer's runner, the environment of
    :func:`_help`): the same text as a process's (0.2 s a command against 1-4 s); the page's
    list of commands above is read from a real process."""
    from typer.testing import CliRunner

    from backend.cli import app

    env = {"COLUMNS": "200", "NO_COLOR": "1", "TERM": "dumb"}
    res = CliRunner().invoke(app, [*command.split(), "--help"], env=env, terminal_width=200)
    assert res.exit_code == 0, (command, res.output)
    return res.output


@pytest.mark.parametrize("command", sorted(USAGE))
def test_cli_page_options_are_the_commands_options(command: str) -> None:
    """Both ways: an option in docs/cli.md that the command lacks is a stale doc, an option of
    the command that docs/cli.md leaves out is a missing one."""
    has = set(OPTION.findall(_command_help(command))) - {"--help"}
    shown = USAGE[command]
    assert shown <= has, f"docs/cli.md shows {sorted(shown - has)} that `ccmpc {command}` lacks"
    assert has <= shown, f"`ccmpc {command}` has {sorted(has - shown)} docs/cli.md leaves out"


def _bench_usage() -> dict[str, set[str]]:
    usage: dict[str, set[str]] = {}
    for doc in [ROOT / "README.md", ROOT / "bench" / "README.md", *(ROOT / "docs").glob("*.md")]:
        for m in re.finditer(r"python (bench/\w+\.py)([^\n`#]*)", doc.read_text()):
            usage.setdefault(m.group(1), set()).update(OPTION.findall(m.group(2)))
    return usage


BENCH = _bench_usage()


@pytest.mark.parametrize("script", sorted(BENCH))
def test_benchmark_options_in_the_docs_exist(script: str) -> None:
    assert (ROOT / script).is_file(), f"{script} is documented but does not exist"
    has = set(OPTION.findall(_help([sys.executable, str(ROOT / script)])))
    missing = BENCH[script] - has
    assert not missing, f"the docs show {sorted(missing)} for {script}, which it lacks"


def _markdown_files() -> list[Path]:
    skip = {".git", ".venv", "venv", "node_modules", "results"}
    return sorted(p for p in ROOT.rglob("*.md") if not skip.intersection(p.relative_to(ROOT).parts))


@pytest.mark.parametrize("doc", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc: Path) -> None:
    broken = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue
        path = target.split("#", 1)[0]
        if path and not (doc.parent / path).exists():
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)}: links to missing files {broken}"
