"""``ccmpc gateway``: the plant side of live operations (:mod:`backend.gateway`).

Imports only the gateway (pydantic, httpx; asyncua or aiomqtt once it connects), none of the
solver or the service: it runs on the machine beside the plant.

Exit codes: 0 after ``--steps`` steps (or SIGTERM, Ctrl-C), 2 a bad configuration (every key
at fault named), 1 the gateway cannot go on (the service refused its configuration: a tank or
outlet the network lacks, a token of the wrong scope).
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated

import typer


def _error(message: str, code: int) -> typer.Exit:
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(code)


def gateway(
    config: Annotated[
        Path,
        typer.Option(help="The gateway's TOML file (service, opcua or mqtt, tanks, outlets)."),
    ],
    steps: Annotated[
        int,
        typer.Option(min=0, help="Stop after this many control steps; 0: run until stopped."),
    ] = 0,
) -> None:
    """Connect the plant to the service: levels from OPC UA or MQTT in as observations, the
    settings in force out to the actuators each control step, the safe rule when the service
    cannot be reached."""
    from backend.gateway.config import GatewayConfigError, load_config

    try:
        cfg = load_config(config)
    except GatewayConfigError as exc:
        raise _error(str(exc), 2) from None
    from backend.gateway.loop import GatewayError, run_gateway

    try:
        asyncio.run(run_gateway(cfg, steps or None))
    except GatewayError as exc:
        raise _error(str(exc), 1) from None
    except KeyboardInterrupt:  # before the loop's handler was installed
        typer.echo("gateway: stopped", err=True)
