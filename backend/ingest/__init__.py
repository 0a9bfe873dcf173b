"""Scheduled forecast ingestion: watch a folder (glob) or poll an HTTP(S) URL.

Each configured source runs on its interval or cron expression (APScheduler's background
scheduler, one job per source, never two passes of one source at once). A pass reads every
matching file (or the URL), sends it through the same parsing and validation as an upload, and
records one outcome per file in ``ingestions``:

- ``ok``: a new forecast was stored (and, if the source says so, a plan was made on it), or an
  observation batch stored or revised observations (the counts are in ``detail``);
- ``unchanged``: the content is already stored (same hash; every observation of a batch
  already stored with the same value): nothing new;
- ``rejected``: validation failed; the problems are kept with the outcome;
- ``error``: the file or URL could not be read.

A file already seen unchanged is skipped without a new row (its size and modification time are
remembered), so a folder of old forecasts does not fill the table every five minutes.

Every format of the uploads is taken (CSV, JSON, Delft-FEWS PI-XML: by the file's extension
``.xml`` or its content; NetCDF), through the settings' ``[mapping]`` with the source's own
``mapping`` on top; a rain forecast's run-off starts as the settings' ``[runoff]`` with the
source's own ``runoff`` on top say (its ``interval_s``: the next expected issue time).

A source of ``kind = "observations"`` stores its files through the observation service (as
``POST /api/v1/observations``). A source's ``network`` names one of the served networks (checked
when the ingestor is made); without one its files belong to the default network.

What a source's files or answers may make the service do (docs/settings.md "URL
sources"):

- a folder's symbolic links, files that are not regular and paths that resolve outside the
  folder are not read: each is recorded once as ``rejected`` ("skipped, not read: ...");
- a URL is fetched with httpx: no proxies or ``.netrc`` from the environment, within
  ``timeout_s`` as a whole, cut past ``max_upload_bytes``; no redirect is followed unless the
  source says ``redirects = "same-origin"`` (then only to the same scheme, host and port), only
  http and https, only the hosts of ``allowed_hosts`` if it has any; every address the host
  resolves to must be public unless ``allow_private = true``, and the connection goes to the
  addresses checked (not to a second lookup);
- what is stored and shown (:mod:`backend.services.ingestions`) has the URL without its user
  info and query values, never a secret of the source (header, query and password values from
  the environment), and no more of a file's text than a short, escaped excerpt per problem.
"""

from __future__ import annotations

import logging
import stat
import threading
import traceback
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import Any

from apscheduler.schedulers.background import BackgroundScheduler
from apscheduler.triggers.cron import CronTrigger
from apscheduler.triggers.interval import IntervalTrigger
from sqlalchemy.orm import Session, sessionmaker

from backend.config import IngestSource, Settings
from backend.ingest.reading import (
    FetchError,
    Skipped,
    TooLarge,
    fetch,
    read_regular,
    refuse_outside,
    scrub,
)
from backend.jobs.leases import Leases
from backend.operations.clock import Clock, now_or_none
from backend.services import forecasts, ingestions, plans
from backend.services import observations as observations_service
from backend.services.errors import Invalid
from backend.services.networks import Networks
from solver.formats import NameMap
from solver.network import Network
from storage.models import ForecastKind, Ingestion, IngestionStatus, Run

log = logging.getLogger("ccmpc.ingest")


class Ingestor:
    def __init__(
        self,
        settings: Settings,
        sessions: sessionmaker[Session],
        network: Network,
        notify: Callable[[], None] = lambda: None,
        load_as: str | None = None,
        networks: Networks | None = None,
    ) -> None:
        self.settings = settings
        self.sessions = sessions
        self.network = network  # a source's files belong to it unless it names another
        self.load_as = load_as  # what a run-off job loads it from (default: its name)
        # the served networks a source may name (None: only ``network``)
        self.networks = networks if networks is not None else Networks.of(network)
        self.notify = notify
        self.sources: dict[str, IngestSource] = {s.name: s for s in settings.ingest}
        self._check_networks(self.sources.values())
        self._seen: dict[str, tuple[int, int]] = {}
        self._locks = {name: threading.Lock() for name in self.sources}
        self._scheduler: BackgroundScheduler | None = None
        self.leader: Leases | None = None  # several instances: scheduled passes on the leader
        # the service clock observations are bounded by (None: the wall clock; the app sets it)
        self.clock: Clock | None = None

    def _check_networks(self, sources: Iterable[IngestSource]) -> None:
        """ValueError naming every source whose network is not served."""
        bad = [
            f"ingest source {src.name!r}: unknown network {src.network!r}; this service "
            f"serves: {', '.join(self.networks.by_name)}"
            for src in sources
            if src.network is not None and src.network not in self.networks
        ]
        if bad:
            raise ValueError("\n".join(bad))

    def network_of(self, src: IngestSource) -> tuple[Network, str | None]:
        """The network a source's files belong to, and what a job loads it from."""
        if src.network is None or src.network == self.network.name:
            return self.network, self.load_as
        net = self.networks.by_name[src.network]
        return net, self.networks.source(net)

    def mapping(self, src: IngestSource) -> NameMap:
        """The settings' name mapping with the source's own on top."""
        own = src.mapping.to_map() if src.mapping is not None else None
        return self.settings.mapping.to_map().over(own)

    # --- scheduling ---------------------------------------------------------------------------

    def start(self) -> None:
        scheduled = [s for s in self.sources.values() if s.interval_s or s.cron]
        if not scheduled:
            return
        self._scheduler = BackgroundScheduler(timezone="UTC")
        for src in scheduled:
            trigger: Any = (
                CronTrigger.from_crontab(src.cron, timezone="UTC")
                if src.cron
                else IntervalTrigger(seconds=float(src.interval_s or 0))
            )
            self._scheduler.add_job(
                self._scheduled,
                trigger,
                args=[src.name],
                id=f"ingest-{src.name}",
                max_instances=1,
                coalesce=True,
                next_run_time=None if src.cron else datetime.now(UTC),
            )
        self._scheduler.start()

    def stop(self) -> None:
        if self._scheduler is not None:
            self._scheduler.shutdown(wait=False)
            self._scheduler = None

    def _scheduled(self, name: str) -> list[Ingestion]:
        if self.leader is not None and not self.leader.held():
            return []  # another instance is the leader
        return self.run_source(name)

    # --- one pass -----------------------------------------------------------------------------

    def run_source(self, name: str) -> list[Ingestion]:
        src = self.sources[name]
        lock = self._locks.setdefault(name, threading.Lock())
        with lock:
            try:
                return self._pass(src)
            except Exception as exc:  # a scheduler thread must not die
                secrets = src.secrets()
                log.error(  # the traceback without the source's secrets
                    "ingestion from %s failed\n%s",
                    name,
                    scrub("".join(traceback.format_exception(exc)).rstrip(), secrets),
                )
                reason = f"{type(exc).__name__}: {exc}"
                return [self._record(src, src.location, IngestionStatus.ERROR, reason)]

    def _pass(self, src: IngestSource) -> list[Ingestion]:
        if src.folder is not None:
            return self._folder(src, Path(src.folder))
        limit = self.settings.max_upload_bytes
        try:
            got = fetch(src, limit)
        except TooLarge as exc:
            return [self._record(src, src.location, IngestionStatus.REJECTED, str(exc))]
        except FetchError as exc:
            reason = f"cannot fetch: {exc}"
            return [self._record(src, src.location, IngestionStatus.ERROR, reason)]
        filename = PurePosixPath(got.url.path).name or got.url.host
        return [self.ingest_bytes(src, src.location, got.data, got.media_type, filename)]

    def _folder(self, src: IngestSource, folder: Path) -> list[Ingestion]:
        """Every regular file of the glob inside the folder; links and the rest are skipped
        (recorded once, not read)."""
        if not folder.is_dir():
            return [self._record(src, str(folder), IngestionStatus.ERROR, "folder does not exist")]
        root = folder.resolve()
        out: list[Ingestion] = []
        for path in sorted(folder.glob(src.glob)):
            try:
                st = path.lstat()
            except OSError:
                continue  # gone since the listing
            if stat.S_ISDIR(st.st_mode):
                continue
            key = (st.st_size, st.st_mtime_ns)
            if self._seen.get(str(path)) == key:
                continue
            try:
                refuse_outside(root, path, st)
                data = read_regular(path, st, self.settings.max_upload_bytes)
            except Skipped as exc:
                detail = f"skipped, not read: {exc}"
                out.append(self._record(src, str(path), IngestionStatus.REJECTED, detail))
                self._seen[str(path)] = key  # once, until it changes
                continue
            except OSError as exc:
                reason = f"cannot read: {exc.strerror or exc}"
                out.append(self._record(src, str(path), IngestionStatus.ERROR, reason))
                continue
            out.append(self.ingest_bytes(src, str(path), data, "", path.name))
            if out[-1].status in (IngestionStatus.OK, IngestionStatus.UNCHANGED):
                self._seen[str(path)] = key
        return out

    def ingest_bytes(
        self, src: IngestSource, location: str, data: bytes, media_type: str, filename: str
    ) -> Ingestion:
        """Validate and store one file as the upload endpoint does; record the outcome."""
        if len(data) > self.settings.max_upload_bytes:
            return self._record(
                src,
                location,
                IngestionStatus.REJECTED,
                f"larger than the limit of {self.settings.max_upload_bytes:,} bytes",
            )
        if src.kind == "observations":
            return self._observations(src, location, data, media_type, filename)
        network, load_as = self.network_of(src)
        with self.sessions() as s:
            try:
                fc, created, job = forecasts.store_upload(
                    s,
                    network,
                    data=data,
                    media_type=media_type,
                    filename=filename,
                    kind=src.kind,
                    source="ingest",
                    name=filename,
                    min_steps=src.plan.horizon if src.plan else 1,
                    load_as=load_as,
                    mapping=self.mapping(src),
                    runoff=self.settings.runoff_params(src),
                    limits=self.settings.limits.value(),
                    isolation=self.settings.limits.isolation(),
                )
            except Invalid as exc:
                s.rollback()
                return self._record(
                    src, location, IngestionStatus.REJECTED, exc.message, problems=exc.problems
                )
            if not created:
                s.rollback()
                return self._record(
                    src,
                    location,
                    IngestionStatus.UNCHANGED,
                    f"same content as forecast {fc.id}",
                    fc.id,
                )
            if fc.meta is not None:
                shown = ingestions.shown_location(location)
                fc.meta = dict(fc.meta, ingest_source=src.name, location=shown)
            plan_id = None
            detail = f"stored as forecast {fc.id}"
            if src.plan is not None and src.kind == ForecastKind.INFLOW:
                try:
                    plan = self._plan(s, src, network, fc.id)
                    plan_id = plan.id
                    detail += f"; plan {plan.id} made"
                except Exception as exc:  # the forecast is still worth keeping
                    detail += f"; no plan: {exc}"
            if job is not None:
                detail += f"; run-off job {job.id} queued"
            row = ingestions.record(
                s,
                source=src.name,
                location=location,
                status=IngestionStatus.OK,
                detail=scrub(detail, src.secrets()),
                problems=[],
                forecast_id=fc.id,
                plan_id=plan_id,
            )
            s.commit()
            s.expunge(row)
        if job is not None:
            self.notify()
        return row

    def _now(self) -> datetime:
        """The service clock's time; the wall clock's without one or while it is not set."""
        now = now_or_none(self.clock) if self.clock is not None else None
        return now or datetime.now(UTC)

    def _observations(
        self, src: IngestSource, location: str, data: bytes, media_type: str, filename: str
    ) -> Ingestion:
        """One observation batch stored as ``POST /api/v1/observations`` does; the counts
        go into the outcome's ``detail`` (a batch has no forecast)."""
        network, _ = self.network_of(src)
        with self.sessions() as s:
            try:
                result = observations_service.store_batch(
                    s,
                    network,
                    data=data,
                    media_type=media_type,
                    filename=filename,
                    source=src.name,
                    mapping=self.mapping(src),
                    bounds=self.settings.operations.time_bounds(self._now()),
                )
            except Invalid as exc:
                s.rollback()
                return self._record(
                    src, location, IngestionStatus.REJECTED, exc.message, problems=exc.problems
                )
        c = result.counts
        status = IngestionStatus.OK if c.stored or c.revised else IngestionStatus.UNCHANGED
        detail = (
            f"observations of {network.name}: {c.stored} stored, {c.unchanged} unchanged, "
            f"{c.revised} revised"
        )
        return self._record(src, location, status, detail)

    def _plan(self, s: Session, src: IngestSource, network: Network, forecast_id: int) -> Run:
        """The plan a source's trigger asks for, on the forecast just stored."""
        assert src.plan is not None
        trigger = src.plan
        spec = plans.PlanInput(
            forecast_id=forecast_id,
            volumes=plans.state_from_latest(s, network, trigger.volumes_from == "latest"),
            controller=trigger.controller,
            gamma=trigger.gamma,
            horizon=trigger.horizon,
        )
        return plans.plan_from_forecast(s, network, spec, stale_after_s=self.settings.stale_after_s)

    def _record(
        self,
        src: IngestSource,
        location: str,
        status: str,
        detail: str,
        forecast_id: int | None = None,
        problems: list[Any] | None = None,
    ) -> Ingestion:
        with self.sessions.begin() as s:
            row = ingestions.record(
                s,
                source=src.name,
                location=location,
                status=status,
                detail=scrub(detail, src.secrets()),
                problems=problems,
                forecast_id=forecast_id,
            )
            s.expunge(row)
        return row


# --- a folder's files --------------------------------------------------------------------------


def source_from_location(location: str, kind: str = "inflow") -> IngestSource:
    """An ad-hoc source for ``ccmpc ingest --once``: a folder, a glob, a file or a URL (the host
    the operator typed may be a private one; no redirect is followed)."""
    fields: dict[str, Any] = {"name": "once", "kind": kind}
    if location.startswith(("http://", "https://")):
        return IngestSource.model_validate(fields | {"url": location, "allow_private": True})
    p = Path(location)
    if p.is_dir():
        return IngestSource.model_validate(fields | {"folder": p, "glob": "*"})
    return IngestSource.model_validate(fields | {"folder": p.parent, "glob": p.name})
