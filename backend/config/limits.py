"""``[limits]``: the most an upload or an ingested file may declare, and how the NetCDF reader's
child process is bounded (docs/reliability.md "Untrusted input").

Example::

    [limits]
    members = 1000            # ensemble members
    steps = 10000             # time steps, the file's own and on the network's step
    stations = 1000           # stations along a NetCDF dimension, points of a file
    cells = 1000000           # grid cells of a NetCDF rain grid
    series = 10000            # <series> of a PI-XML document
    decoded_bytes = 100000000 # any one array read or made (8 bytes a value)
    parse_memory_bytes = 1000000000  # the NetCDF reader's child: address space on top of its own
    parse_timeout_s = 30      # the NetCDF reader's child: killed after this

``max_upload_bytes`` bounds the bytes sent; these bound what the bytes say (a few kilobytes of
NetCDF-4 may declare gigabytes in chunks never written).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from solver.formats import DEFAULT_ISOLATION, DEFAULT_LIMITS, Isolation, Limits

_L = DEFAULT_LIMITS


class UploadLimits(BaseModel):
    model_config = ConfigDict(extra="forbid")

    members: int = Field(_L.members, ge=1)
    steps: int = Field(_L.steps, ge=1)
    stations: int = Field(_L.stations, ge=1)
    cells: int = Field(_L.cells, ge=1)
    series: int = Field(_L.series, ge=1)
    decoded_bytes: int = Field(_L.decoded_bytes, ge=1)
    parse_memory_bytes: int = Field(DEFAULT_ISOLATION.memory_bytes, ge=50_000_000)
    parse_timeout_s: float = Field(DEFAULT_ISOLATION.timeout_s, gt=0, le=3600)

    def value(self) -> Limits:
        """The limits as the readers of :mod:`solver.formats` take them."""
        return Limits(
            members=self.members,
            steps=self.steps,
            stations=self.stations,
            cells=self.cells,
            series=self.series,
            decoded_bytes=self.decoded_bytes,
        )

    def isolation(self) -> Isolation:
        """How the NetCDF reader's child process is bounded."""
        return Isolation(memory_bytes=self.parse_memory_bytes, timeout_s=self.parse_timeout_s)
