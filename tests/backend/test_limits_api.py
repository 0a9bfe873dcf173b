"""GET /api/v1/limits: the floor of an event through the API (read scope), bad input named."""

from __future__ import annotations

import pytest

from tests.backend.conftest import Api


def test_floor_of_an_event(api: Api) -> None:
    r = api.get("/api/v1/limits", params={"event": "oct2005", "network": "astlingen"})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["event"] == "oct2005" and d["network"] == "astlingen"
    assert d["floor"] == pytest.approx(d["all_open"] - d["avoidable"])
    assert 0.0 < d["avoidable"] < d["all_open"]
    assert d["floor"] == pytest.approx(d["upstream_of_control"] + d["tanks_bucket"])
    assert d["below_capacity"] == pytest.approx(sum(d["below_capacity_by_structure"].values()))
    assert d["assumptions"]
    # kept: the second answer is the same
    again = api.get("/api/v1/limits", params={"event": "oct2005"}).json()
    assert again == d


def test_limits_need_a_token_and_name_bad_input(api: Api) -> None:
    assert api.client.get("/api/v1/limits", params={"event": "oct2005"}).status_code == 401
    r = api.get("/api/v1/limits", params={"event": "nope"})
    assert r.status_code == 422 and "event" in r.text
    r = api.get("/api/v1/limits", params={"event": "oct2005", "network": "nope"})
    assert r.status_code == 422 and "network" in r.text
