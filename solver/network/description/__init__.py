"""The network description: its typed schema (:mod:`.schema`) and ``check`` (:mod:`.checks`).

A description is the TOML file of :mod:`solver.network` (``solver/network/shipped/astlingen.toml``
is one); ``docs/networks.md`` explains every key. :func:`check` lists every problem with its key
path and line; :func:`parse` gives the typed description of a valid file.
"""

from solver.network.description.checks import (
    InvalidDescription,
    check,
    check_text,
    errors,
    parse,
    resolve_inp,
)
from solver.network.description.schema import (
    DEFAULT_RECEIVING,
    MODEL_EVENT,
    NetworkDescription,
    Problem,
    Severity,
    key_lines,
    line_of,
)

__all__ = [
    "DEFAULT_RECEIVING",
    "InvalidDescription",
    "MODEL_EVENT",
    "NetworkDescription",
    "Problem",
    "Severity",
    "check",
    "check_text",
    "errors",
    "key_lines",
    "line_of",
    "parse",
    "resolve_inp",
]
