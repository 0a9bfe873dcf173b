"""Shared fixtures: the network and one work directory for the whole session.

The session work directory holds the perfect-forecast cache (``cache/``), so the uncontrolled
SWMM run behind each event's perfect forecast happens once per test session, not once per test.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from solver.network import Network, load_network


@pytest.fixture(scope="session")
def network() -> Network:
    return load_network("astlingen")


@pytest.fixture(scope="session")
def sim_workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A work directory shared by the session's simulations (outside the source tree)."""
    return tmp_path_factory.mktemp("simulations")
