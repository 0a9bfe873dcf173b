"""The name mapping of an upload: the sender's location and parameter ids -> the network's
names (inflow points, gauges, tanks, links) and kinds or quantities; and the fill rule for
missing values. Built from the settings (``[mapping]``, and an ingest source's ``mapping``)."""

from __future__ import annotations

from dataclasses import dataclass, field

# what a parameter id may map to
FORECAST_ROLES = ("inflow", "inflow_std", "rain", "rain_std")
QUANTITIES = ("depth", "volume", "flow", "rain")
FILLS = ("none", "linear")


@dataclass(frozen=True)
class NameMap:
    locations: dict[str, str] = field(default_factory=dict)
    parameters: dict[str, str] = field(default_factory=dict)
    fill: str = "none"  # "none": a missing value is a problem; "linear": interior gaps filled

    def location(self, given: str) -> str:
        return _get(self.locations, given) or given

    def parameter(self, given: str) -> str | None:
        return _get(self.parameters, given)

    def over(self, other: NameMap | None) -> NameMap:
        """This mapping with ``other``'s entries (and fill) on top."""
        if other is None:
            return self
        return NameMap(
            {**self.locations, **other.locations},
            {**self.parameters, **other.parameters},
            other.fill if other.fill != "none" else self.fill,
        )


def _get(table: dict[str, str], key: str) -> str | None:
    if key in table:
        return table[key]
    folded = key.strip().casefold()
    for k, v in table.items():
        if k.strip().casefold() == folded:
            return v
    return None


NO_MAP = NameMap()
