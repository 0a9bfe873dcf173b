"""Every data file of a package is in its wheel: each non-Python file under solver/, storage/ and
frontend/ matches a ``[tool.setuptools.package-data]`` pattern of its package (a page's module
that no pattern names is missing from an installed service, though a checkout serves it)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]


@pytest.mark.parametrize("package", ["solver", "storage", "frontend"])
def test_every_data_file_is_packaged(package: str) -> None:
    base = ROOT / package
    packaged = {p for pattern in DATA.get(package, []) for p in base.glob(pattern)}
    data = {
        p
        for p in base.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }
    missing = sorted(str(p.relative_to(ROOT)) for p in data - packaged)
    assert not missing, f"not in {package}'s package-data: {missing}"


def test_the_patterns_match_files() -> None:
    """A pattern that matches nothing is a stale one (a moved folder)."""
    stale = [
        f"{package}: {pattern}"
        for package, patterns in DATA.items()
        for pattern in patterns
        if not list((ROOT / package).glob(pattern))
    ]
    assert not stale, stale
