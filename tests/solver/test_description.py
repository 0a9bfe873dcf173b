"""The network description's schema: Astlingen validates; every problem has its key and line."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from solver.network import Severity, check, check_text, errors, key_lines


def astlingen_text() -> str:
    return (resources.files("solver.network.shipped") / "astlingen.toml").read_text(
        encoding="utf-8"
    )


def line_no(text: str, needle: str, after: str = "") -> int:
    start = text.index(after) if after else 0
    return text[: text.index(needle, start)].count("\n") + 1


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "net.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_astlingen_validates_unchanged():
    res = resources.files("solver.network.shipped") / "astlingen.toml"
    assert check(Path(str(res))) == []


def test_broken_description_gives_every_problem_with_path_and_line(tmp_path):
    text = (
        astlingen_text()
        .replace('orifice = "V3"', 'orifice = "V33"')
        .replace(
            'controlled = true\nreceiving = "creek"\noverflow_weight = 10000',
            'controlled = 1\nreceiving = "sea"\noverflow_weight = -5\ncolour = 1',
        )
        .replace("slack = 10.0", "")
        .replace('"RG4"]', '"RG9"]')
    )
    problems = check(write(tmp_path, text))
    got = {(p.path, p.line) for p in errors(problems)}
    t6 = '[[tanks]]\nname = "T6"'
    expected = {
        ("gauges[3]", line_no(text, "gauges =")),
        ("weights.slack", line_no(text, "[weights]")),  # missing: the table's line
        ("tanks[2].orifice", line_no(text, 'orifice = "V33"')),
        ("tanks[5].controlled", line_no(text, "controlled = 1")),
        ("tanks[5].receiving", line_no(text, 'receiving = "sea"')),
        ("tanks[5].overflow_weight", line_no(text, "overflow_weight = -5")),
        ("tanks[5].colour", line_no(text, "colour = 1", after=t6)),
    }
    assert got == expected
    by_path = {p.path: p for p in problems}
    assert "true or false" in by_path["tanks[5].controlled"].allowed
    assert "V3" in by_path["tanks[2].orifice"].allowed
    assert "river, creek" in by_path["tanks[5].receiving"].allowed
    assert "overflow_weight" in by_path["tanks[5].colour"].allowed
    assert str(by_path["tanks[2].orifice"]).startswith(f"error: line {line_no(text, 'V33')}:")


def test_toml_syntax_error_has_its_line(tmp_path):
    text = astlingen_text().replace("dt = 300", "dt == 300")
    (p,) = check(write(tmp_path, text))
    assert p.line == line_no(text, "dt == 300") and "not valid TOML" in p.message


def test_model_names_and_missing_model(tmp_path):
    text = (
        astlingen_text()
        .replace('wwtp_outfall = "Out_to_WWTP"', 'wwtp_outfall = "J19"')
        .replace('name = "T5"', 'name = "T55"')
        .replace('links = ["C4"]', 'links = ["C4", "nope"]')
        .replace('name = "CSO9"', 'name = "T1"')
    )
    got = {(p.path, p.line) for p in errors(check(write(tmp_path, text)))}
    assert ("wwtp_outfall", line_no(text, "wwtp_outfall")) in got
    assert ("tanks[4].name", line_no(text, 'name = "T55"')) in got
    assert ("inflows[4].links[1]", line_no(text, '"nope"')) in got
    assert ("csos[2].name", line_no(text, 'name = "T1"', after="[[csos]]")) in got
    missing = astlingen_text().replace('"pystorms:zeta"', '"no_such_model.inp"')
    (p,) = check(write(tmp_path, missing))
    assert p.path == "inp" and p.line == line_no(missing, "inp =")


def test_extensions_validate_and_are_checked(tmp_path):
    text = astlingen_text().replace("river = 1.0\ncreek = 1.0\n", "river = 2.0\n")
    text = text.replace("[weights]", '[[limits]]\nlink = "C14"\nmax_flow = 0\n\n[weights]')
    problems = errors(check(write(tmp_path, text)))
    # "creek" is now undeclared; max_flow must be positive; and C14 carries T1's outflow, which
    # is not controlled (the builder's refusal, listed in the same run)
    assert {p.path for p in problems} == {
        "limits[0].link",
        "limits[0].max_flow",
        "tanks[5].receiving",
        "csos[0].receiving",
        "csos[2].receiving",
    }


def test_todo_comments_are_warnings(tmp_path):
    text = astlingen_text().replace("dt = 300 ", "dt = 300   # TODO: choose the step\n#")
    problems = check_text(text, tmp_path)
    assert [p.severity for p in problems] == [Severity.WARNING]
    assert problems[0].line == line_no(text, "TODO")


@pytest.mark.parametrize(
    ("text", "loc", "line"),
    [
        ('a = 1\n[b]\nc = 2\n[[t]]\nx = 1\n[[t]]\n"y z" = 2\n', ("t", 1, "y z"), 7),
        ("[w]\nk.l = 1\n", ("w", "k", "l"), 2),
    ],
)
def test_key_lines(text, loc, line):
    assert key_lines(text)[loc] == line
