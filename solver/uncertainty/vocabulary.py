"""The names of the uncertainties a run may take, apart from the modules that steer by them
(a static run checks its parameters without importing the internal model)."""

from __future__ import annotations

#: "paper": the forecast as given, sigma from the bound p; "learned": its bias and spread
#: learned online (:mod:`solver.uncertainty.steering`)
UNCERTAINTIES: tuple[str, ...] = ("paper", "learned")


def check_uncertainty(value: str) -> str:
    if value not in UNCERTAINTIES:
        raise ValueError(f"uncertainty must be one of {', '.join(UNCERTAINTIES)}, got {value!r}")
    return value
