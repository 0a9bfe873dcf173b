"""Several service instances on one database: each instance's own lease (its heartbeat: while it
holds ``instance:<id>``, its running jobs are its own) and the leader lease (the one instance
that runs the operations loop and the scheduled ingestion).

A daemon thread renews both every ``ttl / 3`` seconds; an instance counts itself the leader only
until two thirds of the lease it last took have passed, so it stops leading before another may
take over. On a clean stop both leases are given up (another takes over at once); after a crash
they expire after ``ttl`` seconds, except that a leader lease held by an ended process of this
same host (a killed service restarted beside its database) is taken over at once.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import socket
import time

from sqlalchemy.orm import Session, sessionmaker

from backend.jobs.periodic import Periodic
from storage.repository import leases as lease_repo

log = logging.getLogger("ccmpc.leases")
LEADER = "leader"


def new_instance_id() -> str:
    """``host:pid:random``: unique per process start."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"


def gone_locally(instance: str) -> bool:
    """True if ``instance`` ran on this host in a process that has ended (or was an earlier
    start of this very process id, e.g. pid 1 of a restarted container)."""
    host, _, rest = instance.partition(":")
    pid_text = rest.partition(":")[0]
    if host != socket.gethostname() or not pid_text.isdigit():
        return False
    pid = int(pid_text)
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


class Leases:
    def __init__(
        self, sessions: sessionmaker[Session], instance: str, ttl_s: float, lead: bool = True
    ) -> None:
        self.sessions = sessions
        self.instance = instance
        self.ttl_s = float(ttl_s)
        self.lead = lead  # compete for the leader lease
        self._leader_until = 0.0  # time.monotonic() until which this instance leads
        self._thread = Periodic(
            "ccmpc-leases", self.renew, self.ttl_s / 3, first_wait=True, on_error=self._lost
        )

    @property
    def instance_lease(self) -> str:
        return lease_repo.INSTANCE + self.instance

    def held(self) -> bool:
        """This instance is the leader (now, and safely before its lease may expire)."""
        return time.monotonic() < self._leader_until

    def renew(self) -> bool:
        """Renew this instance's lease and take or renew the leader lease; True if leading."""
        t0 = time.monotonic()
        with self.sessions.begin() as s:
            lease_repo.take(s, self.instance_lease, self.instance, self.ttl_s)
        if not self.lead:
            return False
        with self.sessions.begin() as s:
            leading = lease_repo.take(s, LEADER, self.instance, self.ttl_s)
            holder = None if leading else lease_repo.holder_of(s, LEADER)
            if holder is not None and holder != self.instance and gone_locally(holder):
                leading = lease_repo.take_over(s, LEADER, holder, self.instance, self.ttl_s)
                if leading:
                    log.info("leader %s has ended on this host: taken over", holder)
        was = self.held()
        self._leader_until = t0 + self.ttl_s * 2 / 3 if leading else 0.0
        if leading != was:
            log.info("instance %s %s the leader", self.instance, "is" if leading else "is not")
        return leading

    def start(self) -> None:
        """Take the leases now, then keep them in a daemon thread."""
        with contextlib.suppress(Exception):
            self.renew()
        self._thread.start()

    def _lost(self, exc: Exception) -> None:
        self._leader_until = 0.0  # the database may be away for a while: no longer lead

    @property
    def last_error(self) -> str | None:
        return self._thread.last_error

    def stop(self) -> None:
        """Stop renewing and give both leases up."""
        self._thread.stop(5.0)
        self._leader_until = 0.0
        with contextlib.suppress(Exception), self.sessions.begin() as s:
            lease_repo.release(s, LEADER, self.instance)
            lease_repo.release(s, self.instance_lease, self.instance)
