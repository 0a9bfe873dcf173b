"""The only place that reads and writes rows (``from storage import repository as repo``).

Functions take a Session and commit nothing themselves unless they say so: the caller owns the
transaction, so a failure rolls back whole. ``*_query`` functions build the statement of a list
(newest first) and :func:`page` cuts one page of it with its total.

- :mod:`.forecasts`: forecasts and the inflow derived from a rain forecast
- :mod:`.runs`: runs, plans, traces and sweeps
- :mod:`.jobs`: the job queue (claims, attempts, re-queueing)
- :mod:`.tokens`: API tokens and ingestion outcomes
- :mod:`.users`: people's accounts and their sessions
"""

from storage.repository.common import page
from storage.repository.forecasts import (
    OtherNetwork,
    add_forecast,
    content_hash,
    derived_forecast,
    forecast_arrays,
    forecast_members,
    forecasts_query,
    get_forecast,
    issue_times,
    newest_forecast,
    newest_issued,
)
from storage.repository.jobs import (
    cancel_requested,
    cancel_running,
    claim,
    current_attempt,
    fail_attempt,
    is_current,
    queued_ids,
    requeue,
    requeue_attempt,
    running_jobs,
)
from storage.repository.runs import (
    STATUSES,
    add_plan,
    add_sweep,
    create_run,
    get_run,
    get_sweep,
    list_runs,
    load_traces,
    newest_plan,
    request_cancel,
    runoff_job,
    runs_query,
    save_result,
    set_progress,
    set_status,
    sweep_members,
    sweeps_query,
    trace_names,
)
from storage.repository.tokens import (
    add_ingestion,
    add_token,
    get_token,
    ingestions_query,
    list_tokens,
    token_by_hash,
)
from storage.repository.users import (
    add_session,
    add_user,
    end_sessions,
    list_users,
    session_by_hash,
    user_by_name,
)

__all__ = [
    "add_session",
    "add_user",
    "end_sessions",
    "list_users",
    "session_by_hash",
    "user_by_name",
    "STATUSES",
    "add_forecast",
    "add_ingestion",
    "add_plan",
    "OtherNetwork",
    "add_sweep",
    "add_token",
    "cancel_requested",
    "cancel_running",
    "claim",
    "content_hash",
    "create_run",
    "current_attempt",
    "derived_forecast",
    "fail_attempt",
    "forecast_arrays",
    "forecast_members",
    "forecasts_query",
    "get_forecast",
    "get_run",
    "get_sweep",
    "get_token",
    "ingestions_query",
    "is_current",
    "list_runs",
    "list_tokens",
    "load_traces",
    "issue_times",
    "newest_forecast",
    "newest_issued",
    "newest_plan",
    "page",
    "queued_ids",
    "request_cancel",
    "requeue",
    "requeue_attempt",
    "running_jobs",
    "runoff_job",
    "runs_query",
    "save_result",
    "set_progress",
    "set_status",
    "sweep_members",
    "sweeps_query",
    "token_by_hash",
    "trace_names",
]
