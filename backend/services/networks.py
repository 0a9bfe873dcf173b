"""The networks the service serves (the ``networks`` setting): each loaded and validated once at
start, by name; the first is the default. A request names a network by its name; a run's
parameters carry what the solver loads it from (:attr:`Networks.source`: the shipped name, or
the description file's path)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from backend.services.errors import Invalid, NotFound
from solver.network import Network, NetworkError, load_network


class NetworksError(ValueError):
    """One or more configured networks cannot be loaded; the message lists every problem."""


@dataclass(frozen=True)
class Networks:
    """Name -> network, in the configured order (the first is the default)."""

    by_name: dict[str, Network]
    sources: dict[str, str] = field(default_factory=dict)  # name -> what load_network takes

    @classmethod
    def load(cls, entries: Iterable[str]) -> Networks:
        """Every entry loaded (a shipped name or a ``.toml`` path); :class:`NetworksError`
        with all problems of every entry that fails, and of two entries with one name."""
        by_name: dict[str, Network] = {}
        sources: dict[str, str] = {}
        problems: list[str] = []
        for entry in entries:
            try:
                net = load_network(entry)
            except (NetworkError, OSError) as exc:
                problems.append(f"networks: {entry!r}: {exc}")
                continue
            if net.name in by_name:
                problems.append(
                    f"networks: {entry!r} is named {net.name!r}, like {sources[net.name]!r}; "
                    "each network needs its own name"
                )
                continue
            by_name[net.name] = net
            sources[net.name] = entry
        if problems:
            raise NetworksError("cannot serve the configured networks:\n" + "\n".join(problems))
        if not by_name:
            raise NetworksError("networks: give at least one network")
        return cls(by_name, sources)

    @classmethod
    def of(cls, *networks: Network) -> Networks:
        """Already loaded networks (shipped ones: the source is the name)."""
        return cls({n.name: n for n in networks}, {n.name: n.name for n in networks})

    @property
    def default(self) -> Network:
        return next(iter(self.by_name.values()))

    def __iter__(self) -> Iterator[Network]:
        return iter(self.by_name.values())

    def __contains__(self, name: object) -> bool:
        return name in self.by_name

    def source(self, network: Network) -> str:
        return self.sources.get(network.name, network.name)

    def _unknown(self, name: str) -> str:
        return f"unknown network {name!r}; this service serves: {', '.join(self.by_name)}"

    def get(self, name: str | None, field: str = "network") -> Network:
        """The network ``name`` (None: the default); :class:`Invalid` naming ``field``."""
        if name is None:
            return self.default
        if name not in self.by_name:
            raise Invalid(field, self._unknown(name))
        return self.by_name[name]

    def find(self, name: str) -> Network:
        """The network ``name`` for a path parameter (:class:`NotFound` when unknown)."""
        if name not in self.by_name:
            raise NotFound(self._unknown(name))
        return self.by_name[name]

    def display_units(self, name: str | None) -> str:
        """The display units (``si`` or ``us``) of the network ``name`` (None: the default's);
        ``si`` for one no longer served."""
        net = self.default if name is None else self.by_name.get(name)
        return "si" if net is None else net.display_units

    def of_row(self, name: str) -> Network:
        """The network a stored row names (a network no longer configured: NotFound)."""
        if name not in self.by_name:
            raise NotFound(f"{self._unknown(name)} (the row was made when it was served)")
        return self.by_name[name]
