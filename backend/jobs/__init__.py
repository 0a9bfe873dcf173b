"""Background work: the job runner (claiming, attempts, cancel, re-queue on restart), the worker
process that runs one job, the ``Periodic`` threads of the service and the instance and leader
leases of several instances on one database."""

from backend.jobs.runner import JobRunner

__all__ = ["JobRunner"]
