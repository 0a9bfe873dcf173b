"""The networks ``ccmpc network init`` accepts, as the tests use them: the shipped ones, the
test networks of tests/solver/data, and pystorms' and pyswmm's models as init drafts them
(TODOs as drafted). Each case makes its description in a folder and names its event."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path

from typer.testing import CliRunner

from backend.cli import app

runner = CliRunner()

DATA = Path(__file__).parent / "data"


def _package_file(package: str, *parts: str) -> Path:
    spec = importlib.util.find_spec(package)
    assert spec is not None and spec.submodule_search_locations
    return Path(spec.submodule_search_locations[0]).joinpath(*parts)


def _drafted(inp: Path, folder: Path, end_date: str | None = None) -> str:
    """The description ``ccmpc network init`` drafts of ``inp`` (copied to ``folder``, its
    END_DATE set to ``end_date``), TODOs as drafted."""
    text = inp.read_text()
    if end_date is not None:
        lines = [
            f"END_DATE             {end_date}" if ln.split()[:1] == ["END_DATE"] else ln
            for ln in text.splitlines()
        ]
        text = "\n".join(lines) + "\n"
    copy = folder / inp.name
    copy.write_text(text)
    out = folder / f"{inp.stem}.toml"
    res = runner.invoke(app, ["network", "init", str(copy), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return str(out)


#: name -> (how to get its description, its event); flow units in the comment
CASES: dict[str, tuple[Callable[[Path], str], str | None]] = {
    "astlingen": (lambda _: "astlingen", "oct2005"),  # CMS
    "theta": (lambda _: "theta", None),  # CMS
    "weirtank": (lambda _: str(DATA / "weirtank.toml"), None),  # CMS, an outfall structure
    "pumptank": (lambda _: str(DATA / "pumptank.toml"), None),  # CMS, a pump
    "gamma": (lambda d: _drafted(_package_file("pystorms", "networks", "gamma.inp"), d), None),
    "epsilon": (
        lambda d: _drafted(_package_file("pystorms", "networks", "epsilon.inp"), d, "01/04/2017"),
        None,
    ),
    "model_constantinflow_constanteffluent": (
        lambda d: _drafted(
            _package_file("pyswmm", "tests", "data", "model_constantinflow_constanteffluent.inp"),
            d,
        ),
        None,
    ),
    "model_rain": (
        lambda d: _drafted(_package_file("pyswmm", "tests", "data", "model_rain.inp"), d),
        None,
    ),
}
