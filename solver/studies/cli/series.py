"""``ccmpc series``: a long continuous rain series from the shipped events, written as a network
description with one more event (:mod:`solver.studies.series`), for ``simulate``, ``reproduce``,
``limit`` and the service (``--network <its .toml> --event <its name>``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from solver.studies.cli.options import DEFAULTS, NetworkOpt, check_output, fail


def series(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="Directory for the series' .inp and .toml.")],
    paper: Annotated[
        bool,
        typer.Option(
            "--paper",
            help="The paper-like series: 90 days, seed 0, rain x 0.4 "
            "(solver.studies.series.PAPER_LIKE); --days, --seed, --rain-scale "
            "are ignored.",
        ),
    ] = False,
    days: Annotated[float, typer.Option(min=0.01, max=3660, help="Length, days.")] = 365.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the placement and the dry spells.")] = 0,
    rain_scale: Annotated[
        float, typer.Option(min=0.01, max=99, help="Every rain value times this.")
    ] = 1.0,
    network: NetworkOpt = DEFAULTS.network,
) -> None:
    """Write a long rain series of the shipped events as a network with one more event."""
    from solver.network import NetworkError, load_network
    from solver.studies.series import PAPER_LIKE, Recipe, build_recipe

    check_output(ctx, out, "--out")
    try:
        net = load_network(network)
        recipe = PAPER_LIKE if paper else Recipe(days=days, seed=seed, rain_scale=rain_scale)
        s = build_recipe(net, recipe, out)
    except (NetworkError, ValueError) as exc:
        raise fail(str(exc), 2) from exc
    typer.echo(f"{s.toml}")
    typer.echo(
        f"event {s.name}: {s.days:g} days from {s.start:%Y-%m-%d}, {len(s.placements)} storms "
        f"({', '.join(p.event for p in s.placements)}), rain x {recipe.rain_scale:g}; run it with "
        f"--network {s.toml} --event {s.name}",
        err=True,
    )
