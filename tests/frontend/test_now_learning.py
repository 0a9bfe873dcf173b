"""The Now page's forecast-error panel (frontend/js/now/panels.js, learningPanel), run in the
browser on the served module: the learned bias, spread, evidence and coverage by lead time per
inflow, the realized inflows, and a line for the paper's uncertainty."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.frontend.conftest import Server, dashboard_server

LEARNING = {
    "uncertainty": "learned",
    "leads": [0, 1],
    "lead_minutes": [0.0, 5.0],
    "memory": "forgetting",
    "forgetting": 0.998,
    "window": None,
    "min_pairs": 6.0,
    "inflows": {
        "w1": {
            "used": True,
            "spread_used": False,
            "pooled_pairs": 40.0,
            "scale": [0.8, 0.81],
            "offset_m3s": [0.002, 0.001],
            "spread": [0.05, None],
            "pairs": [20.0, 19.0],
            "wet_pairs": [3.0, 2.0],
            "coverage": [0.9, None],
        },
        "w2": {
            "used": False,
            "spread_used": False,
            "pooled_pairs": 2.0,
            "scale": [1.0, 1.0],
            "offset_m3s": [0.0, 0.0],
            "spread": [0.0, 0.0],
            "pairs": [1.0, 1.0],
            "wet_pairs": [0.0, 0.0],
            "coverage": [None, None],
        },
    },
    "realized": {
        "row_time": "2026-01-01T00:50:00Z",
        "flows_m3s": {"w1": 0.125, "w2": None},
        "std_m3s": {"w1": 0.01, "w2": 0.02},
    },
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with dashboard_server(tmp_path_factory.mktemp("now-learning"), "learning") as (srv, _):
        yield srv


def panel(page: Any, current: dict[str, Any]) -> str:
    return str(
        page.evaluate(
            """async (current) => {
                const p = await import('/static/js/now/panels.js');
                const box = document.createElement('div');
                box.replaceChildren(...p.learningPanel(current));
                return box.innerText;
            }""",
            current,
        )
    )


def test_the_learned_bias_and_spread_are_shown_by_lead_time(new_tab: Any) -> None:
    page = new_tab().open("#/forecasts")
    text = panel(
        page, {"time": "2026-01-01T01:00:00Z", "uncertainty": "learned", "learning": LEARNING}
    )
    assert "5 min" in text and "0.80" in text and "0.81" in text  # a by lead time
    assert "bias" in text and "not yet (2 of 6 pairs)" in text  # what is in use, the evidence
    assert "90 %" in text  # the coverage of the gamma-quantile
    assert "20 / 3" in text  # pairs / wet pairs
    assert "w1 0.125 ± 0.010 m³/s" in text  # the realized inflows with their error
    assert "forgetting factor of 0.998" in text


def test_the_papers_uncertainty_says_so(new_tab: Any) -> None:
    page = new_tab().open("#/forecasts")
    text = panel(page, {"time": "2026-01-01T01:00:00Z", "uncertainty": "paper", "learning": None})
    assert "The paper’s uncertainty" in text
