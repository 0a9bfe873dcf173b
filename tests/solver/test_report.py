"""Paper-style tables from fabricated KPIs: layout, sign convention, renderers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from solver.evaluation import (
    CSO_CORNER,
    KPIs,
    Report,
    Scenario,
    build_report,
    format_percent,
    format_volume,
    parse_csv,
    to_html,
    write_family_results,
)

LABELS = ["T1", "T2", "T3", "T4", "T5", "T6", "P7", "P8", "P9", "P10"]
RIVER = {"T1", "T2", "T3", "T4", "T5", "P8", "P10"}

#: The paper's Table 3 reference column (MPC) and its CC-MPC 100 % column.
MPC = [93251, 15484, 34017, 4814, 15147, 37950, 4016, 16207, 4030, 4838]
CC100 = [93713, 15683, 34174, 4823, 15147, 37723, 4016, 16207, 4030, 4838]


def kpis(
    volumes: list[float], wwtp: float, river: float | None = None, total: float | None = None
) -> KPIs:
    """KPIs summed from ``volumes``; ``river`` and ``total`` override the sums, since the paper
    prints rounded numbers (its MPC river total is 4 m3 below the sum of its structures)."""
    cso = dict(zip(LABELS, (float(v) for v in volumes), strict=True))
    if river is None:
        river = sum(v for k, v in cso.items() if k in RIVER)
    creek = sum(v for k, v in cso.items() if k not in RIVER)
    return KPIs(cso=cso, river=river, creek=creek, total=total or river + creek, wwtp=wwtp)


@pytest.fixture
def report() -> Report:
    ref = kpis(MPC, 3772057.0, river=183754.0)
    less = KPIs(  # 10 % less overflow everywhere, more to the WWTP
        cso={k: 0.9 * v for k, v in ref.cso.items()},
        river=0.9 * ref.river,
        creek=0.9 * ref.creek,
        total=0.9 * ref.total,
        wwtp=3800000.0,
    )
    return build_report(
        [
            ("MPC", "mpc", ref),
            ("CC-MPC 100%", "ccmpc", kpis(CC100, 3771560.0, total=230353.0)),
            ("CC-MPC 90%", "ccmpc", less),
        ],
        title="gamma",
    )


def test_rows_and_columns_follow_the_paper(report: Report) -> None:
    assert [r.label for r in report.cso.rows] == [
        *LABELS,
        "River",
        "Creek",
        "Total",
        "R. %",
        "C. %",
        "Tot. %",
    ]
    assert [r.label for r in report.wwtp.rows] == ["WWTP Vol.", "Imp. %"]
    assert report.cso.columns == ("MPC", "CC-MPC 100%", "CC-MPC 90%")
    assert report.cso.value("River", "MPC") == 183754.0  # paper, Table 3
    assert report.cso.value("Creek", "MPC") == 45996.0
    assert report.cso.value("Total", "MPC") == 229750.0


def test_percent_rows_are_empty_for_the_reference(report: Report) -> None:
    for label in ("R. %", "C. %", "Tot. %"):
        assert report.cso.row(label).values[0] is None
    assert report.wwtp.row("Imp. %").values[0] is None


def test_sign_convention_matches_the_paper(report: Report) -> None:
    # Table 3: CC-MPC 100 % has more river CSO (-0.4522 %), less creek CSO (+0.4935 %).
    assert report.cso.value("R. %", 1) == pytest.approx(-0.4522, abs=5e-5)
    assert report.cso.value("C. %", 1) == pytest.approx(0.4935, abs=5e-5)
    assert report.cso.value("Tot. %", 1) == pytest.approx(-0.2625, abs=5e-5)
    # Table 4: less water to the WWTP is a negative improvement.
    assert report.wwtp.value("Imp. %", 1) == pytest.approx(-0.0132, abs=5e-5)
    # Less overflow than the reference is positive, more to the WWTP is positive.
    assert report.cso.value("Tot. %", 2) == pytest.approx(10.0)
    assert report.cso.value("C. %", 2) == pytest.approx(10.0)
    assert report.wwtp.value("Imp. %", 2) > 0


def test_markdown_has_separators_and_four_decimals(report: Report) -> None:
    md = report.to_markdown()
    assert f"| {CSO_CORNER} | MPC | CC-MPC 100% | CC-MPC 90% |" in md
    assert "| T1 | 93,251 | 93,713 | 83,926 |" in md
    assert "| Total | 229,750 | 230,353 |" in md
    assert "| R. % |  | -0.4522 | 10.0000 |" in md
    assert "| WWTP Vol. | 3,772,057 | 3,771,560 | 3,800,000 |" in md
    assert "| Imp. % |  | -0.0132 |" in md


def test_formatting_helpers() -> None:
    assert format_volume(1234567.4) == "1,234,567"
    assert format_volume(-0.3) == "0"
    assert format_volume(None) == "n/a"
    assert format_percent(-0.45224) == "-0.4522"
    assert format_percent(None) == "n/a"


def test_csv_parses_back_to_the_same_numbers(report: Report) -> None:
    text = report.to_csv()
    header = text.splitlines()[0]
    assert header == "table,row,MPC,CC-MPC 100%,CC-MPC 90%"
    parsed = parse_csv(text)
    for table in report.tables:
        for row in table.rows:
            assert parsed[table.name][row.label] == list(row.values)
    assert parsed["cso"]["Tot. %"][0] is None
    # plain numbers: no thousands separators inside a cell
    assert "93251.0" in text and "93,251" not in text


def test_json_round_trips(report: Report) -> None:
    text = report.to_json()
    data = json.loads(text)
    assert data["reference"] == "MPC"
    assert [s["label"] for s in data["scenarios"]] == ["MPC", "CC-MPC 100%", "CC-MPC 90%"]
    assert data["scenarios"][0]["kpis"]["cso"]["T1"] == 93251.0
    assert data["tables"]["cso"]["rows"][0] == {
        "label": "T1",
        "kind": "volume",
        "values": [93251.0, 93713.0, pytest.approx(83925.9)],
    }
    assert Report.from_json(text) == report


def test_failed_scenario_keeps_its_column() -> None:
    rep = build_report(
        [
            ("MPC", "mpc", kpis(MPC, 3772057.0)),
            Scenario("CC-MPC 90%", "ccmpc", None, error="RuntimeError: solver failed"),
        ]
    )
    assert rep.cso.value("T1", 1) is None and rep.cso.value("Tot. %", 1) is None
    md = rep.to_markdown()
    assert "| T1 | 93,251 | failed |" in md
    assert "CC-MPC 90%: failed (RuntimeError: solver failed)" in md
    assert Report.from_dict(json.loads(rep.to_json())) == rep


def test_zero_reference_gives_no_percent() -> None:
    zero = kpis([0.0] * 10, 100.0)
    rep = build_report([("MPC", "mpc", zero), ("A", "bc", zero), ("B", "bc", kpis(MPC, 100.0))])
    assert rep.cso.value("Tot. %", "A") == 0.0
    assert rep.cso.value("Tot. %", "B") is None  # undefined, rendered n/a
    assert "n/a" in rep.to_markdown()


def test_single_column_hides_empty_percent_rows() -> None:
    md = build_report([("BC", "bc", kpis(MPC, 3772057.0))]).to_markdown()
    assert "R. %" not in md and "Imp. %" not in md
    assert "| Total | 229,754 |" in md


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="at least one"):
        build_report([])
    k = kpis(MPC, 1.0)
    with pytest.raises(ValueError, match="unique"):
        build_report([("MPC", "mpc", k), ("MPC", "mpc", k)])


def test_html_page_has_both_tables_escaped(report: Report) -> None:
    page = to_html(report, "gamma <oct2005>")
    assert page == report.to_html("gamma <oct2005>")
    assert page.count("<table>") == 2 and "<title>gamma &lt;oct2005&gt;</title>" in page
    assert "<th>Tank &amp; Pipes</th>" in page and "<td>93,251</td>" in page


def test_family_results_are_written_per_family_and_combined(report: Report, tmp_path: Path) -> None:
    out = tmp_path / "res"
    written = write_family_results({"gamma": report, "bound": report}, out, combined="paper")
    names = ["gamma.md", "gamma.csv", "gamma.json", "bound.md", "bound.csv", "bound.json"]
    assert [p.name for p in written] == [*names, "paper.md", "paper.json"]
    assert (out / "gamma.md").read_text() == report.to_markdown()
    assert parse_csv((out / "bound.csv").read_text()) == parse_csv(report.to_csv())
    assert json.loads((out / "gamma.json").read_text())["family"] == "gamma"
    paper = json.loads((out / "paper.json").read_text())
    assert paper["family"] == "paper" and list(paper["families"]) == ["gamma", "bound"]
    assert write_family_results({"gamma": report}, tmp_path / "one") == [
        tmp_path / "one" / n for n in ("gamma.md", "gamma.csv", "gamma.json")
    ]


def test_rows_are_the_networks_receiving_waters():
    """theta overflows to one water, surface: its rows, no River or Creek rows of zeros."""
    from solver.evaluation import compute_kpis
    from solver.network import load_network

    theta = load_network("theta")
    mpc = compute_kpis(theta, {"P1": 10.0, "P2": 30.0}, 5.0)
    static = compute_kpis(theta, {"P1": 20.0, "P2": 60.0}, 5.0)
    report = build_report([("MPC", "mpc", mpc), ("Static", "static", static)])
    assert [r.label for r in report.cso.rows] == [
        "P1",
        "P2",
        "Surface",
        "Total",
        "Surface %",
        "Tot. %",
    ]
    assert report.cso.value("Surface", "Static") == 80.0
    assert report.cso.value("Surface %", "Static") == pytest.approx(-100.0)
