"""``ccmpc twin``: SWMM plays the real network against a running service.

The twin advances a rain event one control step at a time, in (accelerated) real time, and
talks to the service over its REST API only (the loop: :func:`backend.cli.twin_client.run_twin`):
observations of every tank in, the synthetic forecasts of ``ccmpc simulate`` in, the service's
replay clock set to the twin's model time, the settings in force out of
``/operations/current``, what was applied back. At the end it writes the JSON of
``ccmpc simulate --json`` (with a ``twin`` entry among the parameters) and prints the tables.

``--via opcua ENDPOINT``: the plant side goes through the plant's protocol instead
(:mod:`backend.cli.twin_opcua`): the twin hosts an OPC UA server at ENDPOINT with its levels
and its outlets' setpoints and feedback, and ``ccmpc gateway`` connects that server to the
service; the twin still sets the clock and posts the forecasts.

Exit codes: 0 done, 2 bad arguments, 1 the service could not be used at the start (unreachable,
token refused or without the write scope, no replay clock) or posts were left undelivered.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path
from typing import Annotated, Any

import httpx
import typer

from backend.cli.twin_client import Link, Outbox, Service, TwinConfig, TwinStats, run_twin
from backend.vocabulary import API
from solver.controllers import CONTROLLERS, plan_rows
from solver.evaluation import write_atomic
from solver.forecast import InflowForecast
from solver.network import Network
from solver.plant import Plant, RunParams, SimulationResult, forecast_for, perfect_forecast
from solver.studies import (
    DEFAULTS,
    EventOpt,
    HorizonOpt,
    NetworkOpt,
    WorkdirOpt,
    check_output,
    fail,
    open_workdir,
    validated,
)

#: Wall seconds to wait for a step's settings when the twin runs flat out (``--speed max``).
MAX_SPEED_WAIT_S = 30.0
#: Wall seconds at the end for the posts still queued.
DRAIN_S = 60.0


def _speed(ctx: typer.Context, text: str) -> float | None:
    """``--speed``: a number > 0, or 0 / "max" for as fast as the service answers (None)."""
    if text.strip().lower() == "max":
        return None
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not math.isfinite(x) or x < 0:
        raise typer.BadParameter(
            f"must be a number >= 0 or 'max', got {text!r}", ctx=ctx, param_hint="'--speed'"
        )
    return None if x == 0 else x


def _every(ctx: typer.Context, seconds: float | None, dt: float) -> int:
    """``--forecast-every`` in control steps (default: every step)."""
    if seconds is None:
        return 1
    steps = seconds / dt
    if not math.isfinite(steps) or steps < 1 or abs(steps - round(steps)) > 1e-9:
        raise typer.BadParameter(
            f"must be a whole number of the network's control steps ({dt:g} s), got {seconds:g}",
            ctx=ctx,
            param_hint="'--forecast-every'",
        )
    return int(round(steps))


def _run_params(ctx: typer.Context, p: RunParams) -> tuple[RunParams, Network]:
    network = validated(ctx, p)
    if not CONTROLLERS[p.controller].uses_forecast:
        raise typer.BadParameter(
            f"the twin posts the forecast of an MPC controller: mpc or ccmpc, got {p.controller!r}",
            ctx=ctx,
            param_hint="'--controller'",
        )
    return p.for_network(network), network


def twin(
    ctx: typer.Context,
    server: Annotated[str, typer.Option(help="The service's base URL (http://host:8000).")],
    token: Annotated[
        str,
        typer.Option(help="Bearer token with the write scope.", envvar="CCMPC_TOKEN"),
    ],
    event: EventOpt = DEFAULTS.event,
    network: NetworkOpt = DEFAULTS.network,
    speed: Annotated[
        str,
        typer.Option(
            help="Model seconds per wall second; 0 or 'max': as fast as the service answers."
        ),
    ] = "max",
    forecast_every: Annotated[
        float | None,
        typer.Option(
            help="Post a forecast every S seconds of model time [default: every control step]."
        ),
    ] = None,
    controller: Annotated[
        str, typer.Option(help="Whose forecast to post (as `simulate`): mpc or ccmpc.")
    ] = DEFAULTS.controller,
    gamma: Annotated[
        float, typer.Option(help="The service's gamma, recorded in the JSON.")
    ] = DEFAULTS.gamma,
    bound: Annotated[float, typer.Option(help="Forecast uncertainty bound p.")] = DEFAULTS.bound,
    scale: Annotated[float, typer.Option(help="Scaled forecast bias a.")] = DEFAULTS.scale,
    offset: Annotated[float, typer.Option(help="Offset forecast bias b, m3/s.")] = DEFAULTS.offset,
    horizon: HorizonOpt = DEFAULTS.horizon,
    seed: Annotated[int | None, typer.Option(help="Seed of the forecast draw.")] = DEFAULTS.seed,
    uncertainty: Annotated[
        str,
        typer.Option(
            help="The service's [operations] uncertainty (paper or learned), recorded in the "
            "JSON; the twin warns when the service's last step says otherwise."
        ),
    ] = DEFAULTS.uncertainty,
    wait: Annotated[
        float | None,
        typer.Option(
            min=0.0,
            help="Wall seconds to wait for a step's settings [default: two "
            f"control steps at --speed; {MAX_SPEED_WAIT_S:g} at max].",
        ),
    ] = None,
    workdir: WorkdirOpt = None,
    json_path: Annotated[
        Path | None, typer.Option("--json", help="Write KPIs, parameters and timings here.")
    ] = None,
    via: Annotated[
        tuple[str, str] | None,
        typer.Option(
            metavar="opcua ENDPOINT",
            help="Through the plant's protocol: host an OPC UA server at ENDPOINT "
            "(opc.tcp://host:port/path) with the levels, setpoints and feedback, for `ccmpc "
            "gateway` to connect to the service [default: the REST API directly].",
        ),
    ] = None,
) -> None:
    """Play the network in SWMM against a running service: levels and forecasts in, the
    settings in force out; print and write the KPIs as `simulate` does."""
    params, net = _run_params(
        ctx,
        RunParams(
            event=event,
            controller=controller,
            gamma=gamma,
            bound=bound,
            scale=scale,
            offset=offset,
            horizon=horizon,
            seed=seed,
            network=network,
            uncertainty=uncertainty,
        ),
    )
    x = _speed(ctx, speed)
    every = _every(ctx, forecast_every, float(net.dt))
    if not server.startswith(("http://", "https://")):
        raise typer.BadParameter(
            f"must be an http(s) URL, got {server!r}", ctx=ctx, param_hint="'--server'"
        )
    if via is not None:
        _check_via(ctx, via)
    check_output(ctx, json_path, "--json", "file")
    check_output(ctx, workdir, "--workdir")
    wait_s = wait if wait is not None else (2 * net.dt / x if x else MAX_SPEED_WAIT_S)
    # the rows ccmpc simulate's controller reads (the horizon and the coarse tail), so the
    # service plans with the tail as the closed loop does, until the next forecast
    rows = plan_rows(params.horizon, params.controller) + every - 1
    cfg = TwinConfig(speed=x, forecast_every=every, rows=rows, wait_s=wait_s)
    base = server.rstrip("/") + API
    with httpx.Client(
        base_url=base,
        headers={"Authorization": f"Bearer {token}"},
        timeout=httpx.Timeout(10.0, connect=3.0),
    ) as client:
        service = Service(client, net.name)
        _start(service, net, params, cfg)
        with open_workdir(workdir) as wd:
            result, stats, outbox = _play(client, service, net, params, cfg, wd, via)
        last, _ = service.current()
        theirs = (last or {}).get("uncertainty")
        if theirs is not None and theirs != params.uncertainty:
            _log(
                f"the service steered with uncertainty {theirs!r}, not {params.uncertainty!r} "
                "([operations] uncertainty)"
            )
    twin_params = _twin_params(server, x, every, net, stats, outbox)
    if via is not None:
        twin_params |= {"via": via[0], "endpoint": via[1]}
    result.params = params.to_dict() | {"twin": twin_params}
    _report(params, result, stats)
    if json_path is not None:
        try:
            _write_json(json_path, result.to_dict(traces=False))
        except OSError as exc:
            raise fail(f"cannot write {json_path}: {exc}") from None
        typer.echo(f"Wrote {json_path}", err=True)
    if outbox.pending:
        raise fail(f"{len(outbox.pending)} posts could not be delivered to the service")


def _check_via(ctx: typer.Context, via: tuple[str, str]) -> None:
    from backend.cli.twin_opcua import check_endpoint

    protocol, endpoint = via
    if protocol != "opcua":
        raise typer.BadParameter(
            f"the protocol must be opcua, got {protocol!r}", ctx=ctx, param_hint="'--via'"
        )
    problem = check_endpoint(endpoint)
    if problem is not None:
        raise typer.BadParameter(f"ENDPOINT {problem}", ctx=ctx, param_hint="'--via'")


def _log(message: str) -> None:
    typer.echo(f"twin: {message}", err=True)


def _start(service: Service, net: Network, params: RunParams, cfg: TwinConfig) -> None:
    """Exit 1 unless the service can be used: reachable, the token and its scope."""
    problem = service.check()
    if problem is not None:
        raise fail(problem)
    _log(
        f"{net.name} / {params.event} against {service.client.base_url}, speed "
        f"{cfg.speed if cfg.speed else 'max'}, a forecast every {cfg.forecast_every} steps"
    )


def _play(
    client: httpx.Client,
    service: Service,
    net: Network,
    params: RunParams,
    cfg: TwinConfig,
    wd: Path,
    via: tuple[str, str] | None = None,
) -> tuple[SimulationResult, TwinStats, Outbox]:
    """The forecast, the plant (and with ``via`` its OPC UA server), the clock set to the
    event's start (exit 1 if it cannot be: no replay clock), the loop, the posts still
    queued."""
    try:
        actual = perfect_forecast(net, params.event, wd)
    except Exception as exc:
        raise fail(f"twin failed: {type(exc).__name__}: {exc}") from None
    forecast = forecast_for(params, actual)
    outbox = Outbox(client, _log)
    with contextlib.ExitStack() as stack:
        link = _opcua_link(stack, via[1], net, cfg) if via is not None else None
        return _run(service, net, params, cfg, wd, forecast, outbox, link)


def _opcua_link(stack: contextlib.ExitStack, endpoint: str, net: Network, cfg: TwinConfig) -> Link:
    """The twin's OPC UA server started at ``endpoint`` (stopped when ``stack`` closes)."""
    from backend.cli.twin_opcua import OpcUaLink, TwinServer, TwinServerError, node_ids

    server = TwinServer(endpoint, net, _log)
    stack.callback(server.stop)
    try:
        server.start()
    except TwinServerError as exc:
        raise fail(str(exc)) from None
    ids = node_ids(net)
    _log(
        f"serving OPC UA at {endpoint} (no security): "
        + ", ".join(ids[n] for n in ids if n.endswith((".volume", ".setpoint")))
        + " and the .depth and .feedback of each"
    )
    return OpcUaLink(server, cfg.wait_s)


def _run(
    service: Service,
    net: Network,
    params: RunParams,
    cfg: TwinConfig,
    wd: Path,
    forecast: InflowForecast | None,
    outbox: Outbox,
    link: Link | None,
) -> tuple[SimulationResult, TwinStats, Outbox]:
    """SWMM opened, the service's clock set to the event's start, the loop through ``link``
    (None: the REST API), the posts still queued delivered."""
    try:
        with Plant(net, params.event_on(net), wd) as plant:
            # set only now: the service's clock would otherwise run on while SWMM starts
            done, why = service.set_clock(plant.start, cfg.clock_speed)
            if not done:
                raise _NoClock(why)
            stats = run_twin(plant, service, outbox, cfg, forecast, _log, link)
            result = plant.finish()
    except _NoClock as exc:
        raise fail(
            f"cannot set the service's clock (PUT {API}/clock: {exc}); the service "
            'needs the replay clock: [operations] clock = "replay"'
        ) from None
    except KeyboardInterrupt:
        raise fail("interrupted", 130) from None
    except Exception as exc:
        raise fail(f"twin failed: {type(exc).__name__}: {exc}") from None
    if not outbox.drain(DRAIN_S):
        _log(f"{len(outbox.pending)} posts still queued after {DRAIN_S:g} s")
    return result, stats, outbox


class _NoClock(Exception):
    """The service's clock cannot be set."""


def _twin_params(
    server: str, speed: float | None, every: int, net: Network, stats: TwinStats, outbox: Outbox
) -> dict[str, Any]:
    return {
        "server": server,
        "speed": speed if speed is not None else "max",
        "forecast_every": every * float(net.dt),
        "steps": stats.steps,
        "fresh_steps": stats.fresh_steps,
        "held_steps": stats.held_steps,
        "fallback_steps": stats.fallback_steps,
        "local_fallback_steps": stats.local_fallback_steps,
        "retries": outbox.retries,
        "max_gap_s": stats.max_gap_s,
        "clock_failures": stats.clock_failures,
        "sent": dict(outbox.sent),
        "rejected": list(outbox.rejected),
        "undelivered": len(outbox.pending),
        "events": list(stats.events),
    }


def _report(params: RunParams, result: SimulationResult, stats: TwinStats) -> None:
    typer.echo(result.report(params).to_markdown())
    k = result.kpis
    typer.echo(
        f"Twin: total CSO {k.total:,.0f} m3, WWTP {k.wwtp:,.0f} m3; {stats.steps} steps, "
        f"{stats.fresh_steps} with the service's plan, {stats.held_steps} held, "
        f"{stats.fallback_steps} on the safe rule ({stats.local_fallback_steps} by the "
        f"twin), longest gap {stats.max_gap_s:g} s"
    )
    for w in result.warnings:
        typer.echo(f"SWMM warning: {w}", err=True)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
