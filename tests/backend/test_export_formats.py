"""``ccmpc forecast export`` in every format: each file reads back through its own import with
the same values, times and step as the others (CSV, JSON, PI-XML, NetCDF-CF)."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

import backend.cli as cli
from solver.formats import detect_format, parse_inflow, read_netcdf

INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
REF = datetime(2005, 10, 19, tzinfo=UTC)  # the start of the event oct2005


def _export(tmp_path: Path, sim_workdir: Path, fmt: str, suffix: str) -> Path:
    out = tmp_path / f"oct2005.{suffix}"
    args = [
        "forecast",
        "export",
        "--event",
        "oct2005",
        "--out",
        str(out),
        "--format",
        fmt,
        "--seed",
        "3",
        "--workdir",
        str(sim_workdir),
    ]
    result = CliRunner().invoke(cli.app, args)
    assert result.exit_code == 0, result.output
    return out


def test_every_format_reads_back_the_same_forecast(tmp_path: Path, sim_workdir: Path) -> None:
    files = {
        fmt: _export(tmp_path, sim_workdir, fmt, suffix)
        for fmt, suffix in (("csv", "csv"), ("json", "json"), ("pi-xml", "xml"), ("netcdf", "nc"))
    }
    nc = files["netcdf"].read_bytes()
    assert detect_format(nc, None, files["netcdf"].name) == "netcdf" and nc.startswith(b"CDF")
    back = read_netcdf(nc, kind="inflow", names=INFLOWS, dt=300)
    assert back.reference_time == REF and back.std is not None
    assert back.meta["forecast_reference_time"] == REF.isoformat()
    assert "oct2005" in back.meta["attributes"]["title"]
    mean, std = back.value[0], back.std
    assert mean.shape[0] > 24 and float(mean.max()) > 0 and float(std.max()) > 0
    for fmt in ("csv", "json", "pi-xml"):
        data = files[fmt].read_bytes()
        got = parse_inflow(data, inflows=INFLOWS, fmt=detect_format(data, "", files[fmt].name))
        assert got.reference_time == REF and got.dt == 300.0, fmt
        assert np.array_equal(got.mean, mean), fmt  # full precision in every format
        assert np.array_equal(got.std, std), fmt


def test_export_takes_the_network_and_knows_its_events(tmp_path: Path) -> None:
    """``--network theta --event model``: theta's own event, theta's inflow points (it had no
    ``--network`` and ``model`` was "unknown event 'model'; known: aug2000, ...")."""
    out = tmp_path / "theta.csv"
    args = ["forecast", "export", "--network", "theta", "--event", "model", "--out", str(out)]
    result = CliRunner().invoke(cli.app, [*args, "--workdir", str(tmp_path / "wd")])
    assert result.exit_code == 0, result.output
    got = parse_inflow(out.read_bytes(), inflows=("w1", "w2"), fmt="csv")
    assert got.reference_time == datetime(2018, 2, 25, tzinfo=UTC) and got.dt == 300.0
    assert got.mean.shape[1] == 2 and float(got.mean.max()) > 0
    wrong = CliRunner().invoke(cli.app, [*args[:-4], "--event", "oct2005", "--out", str(out)])
    assert wrong.exit_code == 2 and "unknown event 'oct2005'" in wrong.output


def test_montecarlo_takes_the_network_and_knows_its_events(tmp_path: Path) -> None:
    args = ["montecarlo", "--network", "theta", "--runs", "1", "--out", str(tmp_path)]
    wrong = CliRunner().invoke(cli.app, [*args, "--event", "oct2005"])
    assert wrong.exit_code == 2 and "unknown event 'oct2005'" in wrong.output
    assert "model" in wrong.output  # theta's events are named
