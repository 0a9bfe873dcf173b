"""The floor of an event's total CSO (:mod:`solver.studies.limit`) for the API, computed once per
network and event in this process and kept.

The all-open SWMM run behind a floor runs in a child process (pyswmm allows one simulation per
process, and the service's own process must stay free of it); it takes a few seconds once."""

from __future__ import annotations

import multiprocessing as mp
import tempfile
import threading
from pathlib import Path
from typing import Any

from backend.services.errors import Invalid
from backend.services.networks import Networks
from solver.network import NetworkError

_CACHE: dict[tuple[str, str], dict[str, Any]] = {}
_LOCK = threading.Lock()


def _compute(source: str, event: str) -> dict[str, Any]:
    """In the child: load the network and compute the floor in a temporary directory."""
    from solver.network import load_network
    from solver.studies import event_floor

    network = load_network(source)
    with tempfile.TemporaryDirectory(prefix="ccmpc-floor-") as tmp:
        return event_floor(network, event, Path(tmp)).to_dict()


def floor(networks: Networks, network: str | None, event: str) -> dict[str, Any]:
    """The floor of ``event`` on ``network`` (None: the default), as
    :meth:`solver.studies.limit.Floor.to_dict`. Raises Invalid for an unknown network or event."""
    net = networks.get(network)
    try:
        net.event(event)
    except NetworkError as exc:
        raise Invalid("event", str(exc)) from None
    key = (net.name, event)
    with _LOCK:  # one computation at a time; the second asker gets the kept result
        if key not in _CACHE:
            with mp.get_context("spawn").Pool(1) as pool:
                _CACHE[key] = pool.apply(_compute, (networks.source(net), event))
        return dict(_CACHE[key])
