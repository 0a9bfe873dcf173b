"""The FastAPI application: ``create_app(settings)`` builds everything from the settings, nothing
at import time (the engine, the job runner and the scheduler start with the app's lifespan)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from starlette.middleware.gzip import GZipMiddleware

import backend.api.routes.ui as ui
from backend.alarms.dispatcher import Dispatcher
from backend.alarms.subscriber import alarm_subscriber, settings_subscriber
from backend.api.docs import document_errors, install_docs
from backend.api.routes import alarms as alarm_routes
from backend.api.routes import (
    auth,
    clock,
    compare,
    forecasts,
    health,
    ingestions,
    jobs,
    network,
    observations,
    operations,
    plans,
    runs,
    sweeps,
    traces,
    vocabulary,
)
from backend.api.routes import limits as limit_routes
from backend.api.routes import pixml as pixml_routes
from backend.api.security import (
    MAX_JSON_BODY,
    MULTIPART_OVERHEAD,
    BodyCap,
    BodyLimit,
    FailureLimiter,
    Scope,
    SecurityHeaders,
    install_cors,
    too_large,
)
from backend.config import Settings
from backend.ingest import Ingestor
from backend.jobs import JobRunner
from backend.jobs.leases import Leases, new_instance_id
from backend.operations.clock import make_clock
from backend.operations.events import StepEvents
from backend.operations.loop import OperationsLoop, Subscriber
from backend.services.errors import Conflict, Invalid, NotFound, ServiceError
from backend.services.networks import Networks
from backend.vocabulary import API
from storage.db import make_engine, session_factory, upgrade

log = logging.getLogger("ccmpc.service")
#: the API's routers, in the order of the OpenAPI document (and of matching)
ROUTERS = (
    forecasts,
    plans,
    runs,
    traces,
    jobs,
    sweeps,
    compare,
    health,
    auth,  # sign-in, sign-out, who the caller is
    network,
    ingestions,
    observations,
    operations,
    clock,
    alarm_routes,
    pixml_routes,  # PI-XML exports
    limit_routes,  # the floor of an event
    vocabulary,  # names, labels, statuses, defaults and bounds
)
#: the API's gzip level (4: the bytes of level 9 for a third of its CPU on a trace window)
GZIP_LEVEL = 4
#: the answer to each domain error of the services (one handler, below)
SERVICE_STATUS: dict[type[ServiceError], int] = {NotFound: 404, Conflict: 409, Invalid: 422}


def service_error_response(exc: ServiceError) -> JSONResponse:
    """A service's error as today's answer: 404 and 409 with the message as ``detail``, 422
    with FastAPI's list of problems."""
    status = next((code for cls, code in SERVICE_STATUS.items() if isinstance(exc, cls)), 400)
    detail = exc.detail() if isinstance(exc, Invalid) else exc.message
    return JSONResponse({"detail": detail}, status_code=status)


def create_app(
    settings: Settings, *, start_jobs: bool = True, networks: Networks | None = None
) -> FastAPI:
    """The service for ``settings``. ``start_jobs=False`` keeps the runner and the scheduler
    stopped (jobs stay queued): for tests that drive :meth:`JobRunner.tick` themselves.
    ``networks``: the networks of ``settings.networks`` already loaded (``ccmpc serve`` checks
    them before it listens); without it they are loaded at start."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # NetworksError: every problem, at once
        loaded = networks if networks is not None else Networks.load(settings.networks)
        net = loaded.default
        if settings.database_is_file:
            Path(settings.database).parent.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.database_url)
        upgrade(engine)
        sessions = session_factory(engine)
        runner = JobRunner(
            settings.database_url,
            sessions,
            workers=settings.workers,
            workdir=settings.work_path,
            poll_s=settings.poll_s,
            max_attempts=settings.max_attempts,
            executor=settings.executor,
            instance=(instance := settings.instance_id or new_instance_id()),
            lease_s=settings.lease_s,
            nice=settings.worker_nice,
        )
        leases = app.state.leases = Leases(sessions, instance, settings.lease_s)
        ingestor = Ingestor(
            settings,
            sessions,
            net,
            notify=runner.notify,
            load_as=loaded.source(net),
            networks=loaded,  # a source may name another served network
        )
        app.state.settings = settings
        app.state.engine = engine
        app.state.sessions = sessions
        app.state.network = net  # the default network
        app.state.networks = loaded
        app.state.runner = runner
        app.state.ingestor = ingestor
        # --- live operations: the service clock, the loop, who hears of each step
        app.state.clock = make_clock(settings.operations.clock)
        ingestor.clock = app.state.clock  # observations are bounded by the service clock
        # each called (session, StepFacts) after a step: the alarm rules, the settings delivery
        # and the event streams (GET /operations/events), told last: the alarms are stored then
        app.state.step_events = StepEvents()
        app.state.step_events.bind(asyncio.get_running_loop())
        subscribers: list[Subscriber] = [
            alarm_subscriber(settings),
            settings_subscriber(settings),
            app.state.step_events.subscriber,
        ]
        app.state.step_subscribers = subscribers
        app.state.operations = None
        if settings.operations.enabled:  # NetworksError: operations.network is not served
            app.state.operations = OperationsLoop(
                settings, sessions, loaded, app.state.clock, subscribers
            )
        # ---
        if start_jobs:
            leases.start()  # the loop and the scheduled ingestion run on the leader only
            ingestor.leader = leases
            if app.state.operations is not None:
                app.state.operations.leader = leases
            runner.start()
            ingestor.start()
            if app.state.operations is not None:
                app.state.operations.start()
        else:
            runner.recover()
        # alarms: the outbox's dispatcher and the loop's watchdog (on the service clock)
        dispatcher = Dispatcher(
            sessions,
            settings,
            now=lambda: alarm_routes.service_now_of(app),
            network=settings.operations.network or net.name,
        )
        app.state.dispatcher = dispatcher
        if start_jobs:
            dispatcher.start()
        try:
            yield
        finally:
            if app.state.operations is not None:
                app.state.operations.stop()
            dispatcher.stop()
            ingestor.stop()
            runner.stop()
            leases.stop()
            engine.dispose()

    app = FastAPI(
        title="ccmpc",
        version=health.VERSION,
        summary="CC-MPC for the Astlingen urban drainage benchmark: forecasts, plans, runs.",
        lifespan=lifespan,
        docs_url=None,  # served from installed files by backend.api.docs, not from a CDN
        redoc_url=None,
    )
    for module in ROUTERS:
        app.include_router(module.router, prefix=API)
    app.include_router(ui.router)
    install_docs(app, "ccmpc")
    document_errors(app)

    # request and response guards (security.py); the last added is the outermost
    app.state.auth_limiter = FailureLimiter()
    upload_paths = (f"{API}/forecasts", f"{API}/observations")  # file uploads

    def body_limit(scope: Scope) -> BodyCap:
        if scope.get("path") in upload_paths:  # the file's limit, and room for the multipart
            limit = settings.max_upload_bytes
            return BodyCap(limit + MULTIPART_OVERHEAD, too_large("upload", limit))
        return BodyCap(MAX_JSON_BODY, too_large("request body", MAX_JSON_BODY))

    # JSON answers of 1 KB or more go gzip-compressed to clients that accept it (a trace window
    # is megabytes of repetitive numbers and times); the dashboard's static files come
    # pre-compressed from routes/ui.py, which the middleware leaves as they are. Level 4, not
    # starlette's 9: a 200 KB trace window took 8 ms instead of 23 and came out 2 % smaller
    # (level 1: 7 ms, 6 % larger than 9); docs/benchmarks.md, issue 30. The event stream
    # (text/event-stream) is never compressed (starlette's default exclusion).
    app.add_middleware(GZipMiddleware, minimum_size=1024, compresslevel=GZIP_LEVEL)
    app.add_middleware(BodyLimit, limit=body_limit)
    install_cors(app, settings.cors_origins)
    app.add_middleware(SecurityHeaders)

    install_error_handlers(app)
    return app


def install_error_handlers(app: FastAPI) -> None:
    """The answers to errors raised past the routes: a busy database (503), a service's domain
    error (404, 409, 422) and a request that fails validation (422 with each field)."""

    @app.exception_handler(OperationalError)
    async def database_busy(request: Request, exc: OperationalError) -> JSONResponse:
        locked = "locked" in str(exc.orig).lower() or "busy" in str(exc.orig).lower()
        log.warning("database error on %s: %s", request.url.path, exc.orig)
        return JSONResponse(
            {"detail": "the database is busy; retry shortly" if locked else "database error"},
            status_code=503,
            headers={"Retry-After": "2"},
        )

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        return service_error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        detail = []
        for err in exc.errors():
            item = {k: err[k] for k in ("loc", "msg", "type") if k in err}
            loc = [x for x in err.get("loc", ()) if x != "body"]
            item["field"] = ".".join(str(x) for x in loc) or None
            detail.append(item)
        return JSONResponse({"detail": detail}, status_code=422)
