"""An untrusted binary file read in a child process, with a memory limit and a timeout.

The NetCDF reader (:func:`~solver.formats.netcdf.read_netcdf`) runs in the HDF5 and NetCDF C
libraries. Its limits (:mod:`.netcdf_limits`) refuse what a file declares before anything is
read; :func:`read_netcdf_isolated` is the second wall, for what slips through them (a bug of
the C library, a declared size the checks do not know of): the reader runs in a child process
whose address space is limited (``resource.setrlimit(RLIMIT_AS)``: :attr:`Isolation.memory_bytes`
on top of what the child holds when it starts) and which is killed after
:attr:`Isolation.timeout_s`. Whatever happens there, the caller gets the forecast or an
:class:`UploadError` naming why (out of memory, too slow, the reader crashed), never the cost.

The children are forked from a ``forkserver`` (a single-threaded process started once, with the
reader's modules imported), not from the service: a fork of a process with threads may inherit
a held lock, and a spawned child would import numpy and xarray again for every file.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from solver.formats.limits import DEFAULT_LIMITS, Limits
from solver.formats.netcdf import NcForecast, read_netcdf
from solver.formats.problems import Problem, UploadError
from solver.network import Catchments

#: the modules the forkserver imports once (so that no child imports them)
PRELOAD = ["solver.formats.netcdf_preload"]


@dataclass(frozen=True)
class Isolation:
    """How a child that reads a file is bounded."""

    memory_bytes: int = 1_000_000_000  # address space beyond the child's own at its start
    timeout_s: float = 30.0  # wall clock, from its start to its answer

    def __post_init__(self) -> None:
        if isinstance(self.memory_bytes, bool) or int(self.memory_bytes) < 1:
            raise ValueError(f"memory_bytes must be >= 1, got {self.memory_bytes!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s!r}")


DEFAULT_ISOLATION = Isolation()


@dataclass(frozen=True)
class Outcome:
    """What a child did: its value, or the problems; and what it cost."""

    value: Any
    problems: list[Problem] | None  # None: it returned ``value``
    seconds: float
    peak_rss_bytes: int | None  # the child's peak resident memory (None: it was killed)


def read_netcdf_isolated(
    data: bytes,
    *,
    kind: str,
    names: Sequence[str],
    dt: float,
    min_steps: int = 1,
    catchments: Catchments | None = None,
    limits: Limits = DEFAULT_LIMITS,
    isolation: Isolation = DEFAULT_ISOLATION,
) -> NcForecast:
    """:func:`~solver.formats.netcdf.read_netcdf` in a bounded child process; raises
    :class:`UploadError` with the file's problems, or with why the child gave no answer."""
    out = run_isolated(
        read_netcdf,
        (bytes(data),),
        {
            "kind": kind,
            "names": tuple(names),
            "dt": float(dt),
            "min_steps": min_steps,
            "catchments": catchments,
            "limits": limits,
        },
        isolation,
        what="the NetCDF file",
    )
    if out.problems is not None:
        raise UploadError(out.problems)
    value: NcForecast = out.value
    return value


def run_isolated(
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    kwargs: dict[str, Any],
    isolation: Isolation = DEFAULT_ISOLATION,
    *,
    what: str = "the file",
) -> Outcome:
    """``fn(*args, **kwargs)`` in a child process bounded by ``isolation``. An
    :class:`UploadError` of ``fn`` comes back as the outcome's problems; so do running out of
    memory or time and the child's death (each a problem naming it). Other exceptions of
    ``fn`` (the C library's errors among them) come back as a problem with their type and
    message: whatever the file makes the reader do is the file's problem."""
    if not _can_isolate():  # no fork server or no rlimit (not POSIX): in this process
        return _in_process(fn, args, kwargs)
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(
        target=_child,
        args=(send, fn, args, kwargs, int(isolation.memory_bytes)),
        name="ccmpc-read-file",
    )
    t0 = time.monotonic()
    child.start()
    send.close()
    message: tuple[Any, ...] | None = None
    try:
        if receive.poll(isolation.timeout_s):
            try:
                message = receive.recv()
            except (EOFError, OSError):
                message = None  # it died before answering
        else:
            child.kill()
            child.join()
            return _problem(
                f"reading {what} took longer than the limit of {isolation.timeout_s:g} s; it "
                "was stopped",
                t0,
            )
    finally:
        receive.close()
        child.join(timeout=5)
        if child.is_alive():
            child.kill()
            child.join()
    if message is None:
        return _problem(f"reading {what} failed: {_death(child.exitcode)}", t0)
    status, payload, peak = message
    seconds = time.monotonic() - t0
    if status == "ok":
        return Outcome(payload, None, seconds, peak)
    if status == "problems":
        return Outcome(None, list(payload), seconds, peak)
    if status == "memory":
        msg = (
            f"reading {what} needs more memory than the limit of {isolation.memory_bytes:,} "
            "bytes; it was stopped"
        )
        return Outcome(None, [Problem(msg)], seconds, peak)
    return Outcome(None, [Problem(f"{what} cannot be read: {payload}")], seconds, peak)


def _can_isolate() -> bool:
    try:
        import resource  # noqa: F401 (POSIX only)
    except ImportError:
        return False
    return "forkserver" in mp.get_all_start_methods()


def _in_process(fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Outcome:
    t0 = time.monotonic()
    try:
        value = fn(*args, **kwargs)
    except UploadError as exc:
        return Outcome(None, exc.problems, time.monotonic() - t0, None)
    return Outcome(value, None, time.monotonic() - t0, None)


def _problem(msg: str, t0: float) -> Outcome:
    return Outcome(None, [Problem(msg)], time.monotonic() - t0, None)


def _death(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"the reader process was killed by {name}"
    return f"the reader process ended with exit code {code} without an answer"


def _vm_bytes() -> int:
    """The address space this process holds now (0 if /proc does not say)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _peak_rss() -> int:
    import resource

    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(kb) * (1 if sys.platform == "darwin" else 1024)


def _child(
    send: Connection,
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    kwargs: dict[str, Any],
    memory_bytes: int,
) -> None:
    """In the child: limit the address space, run ``fn``, send what happened."""
    import resource

    limit = _vm_bytes() + memory_bytes
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        try:
            message: tuple[Any, ...] = ("ok", fn(*args, **kwargs), _peak_rss())
        except UploadError as exc:
            message = ("problems", list(exc.problems), _peak_rss())
        except MemoryError:
            message = ("memory", None, _peak_rss())
        except Exception as exc:  # the C library's, or a bug: its text goes to the caller
            message = ("error", f"{type(exc).__name__}: {str(exc)[:300]}", _peak_rss())
        send.send(message)
    except MemoryError:  # not even the answer fits
        send.send(("memory", None, _peak_rss()))
    finally:
        send.close()
