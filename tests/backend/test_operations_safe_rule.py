"""The operations loop falls back to the network's own safe rule and names it (issue 27):
theta's is computed within its 0.5 m3/s plant limit (it was fully open, and every message
called it "the safe rule (base case)" although theta has no base case)."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.operations.rules import safe_settings
from backend.services.tokens import create_token
from tests.backend.conftest import _tokens, make_settings
from tests.backend.ops_helpers import T0, V1, OpsApi

TITLE = "computed within the limits: 1 = 0.0399, 2 = 0.0399"


@pytest.fixture
def ops(tmp_path: Path) -> Iterator[OpsApi]:
    options = {"enabled": True, "clock": "replay", "horizon": 6, "grace_s": 30.0}
    settings = make_settings(
        tmp_path, networks=["theta"], operations=options | {"network": "theta"}
    )
    app = create_app(settings, start_jobs=False)
    with TestClient(app) as client:
        write, read = _tokens(app)
        with app.state.sessions.begin() as s:
            _, operate = create_token(s, "operator-anna", "operate")
        yield OpsApi(client, write, read, operate)


def test_theta_falls_back_to_its_computed_rule_and_every_message_names_it(ops: OpsApi) -> None:
    network = ops.loop.network
    assert network.name == "theta"
    settings = safe_settings(network)
    assert settings == {"1": 0.0399, "2": 0.0399}
    # within the plant's limit with both tanks full (fully open passes 12.5 m3/s)
    full = sum(t.orifice.flow(settings[t.orifice.name], t.max_depth) for t in network.tanks)
    assert full <= 0.5
    # before any step: the settings in force are the rule, and say which
    cur = ops.current()
    assert cur["source"] == "fallback" and cur["settings"] == settings
    assert cur["safe_rule"]["rule"] == "computed" and cur["safe_rule"]["title"] == TITLE
    assert cur["safe_rule"]["limits"][0]["flow"] <= 0.5 < cur["safe_rule"]["limits"][0]["all_open"]
    assert f"safe rule in force ({TITLE}): no control step yet" in cur["warnings"]
    # a step with neither observation nor forecast falls back, and says which rule
    ops.at(T0 + timedelta(seconds=31))
    facts = ops.loop.tick()
    assert facts is not None and facts.source == "fallback" and facts.settings == settings
    assert any(w.startswith(f"safe rule in force ({TITLE}): ") for w in facts.warnings)
    assert not any("base case" in w for w in facts.warnings)
    cur = ops.current()
    assert cur["inputs"]["safe_rule"] == TITLE and cur["settings"] == settings
    alarms = ops.get(f"{V1}/alarms").json()
    items = alarms["items"] if isinstance(alarms, dict) else alarms
    (fallback,) = [a for a in items if a["rule"] == "fallback_used"]
    assert fallback["message"].startswith(
        "the safe rule (computed within the limits) is in force: "
    )
    assert fallback["detail"]["safe_rule"] == "computed"
    # past the step's validity: the rule again, by name
    ops.at(T0 + timedelta(seconds=2 * 300 + 1))
    cur = ops.current()
    assert cur["expired"] and cur["settings"] == settings
    assert any(
        w.startswith(f"safe rule in force ({TITLE}): the settings of") for w in cur["warnings"]
    )
    # the network's description shows it too (the Now page reads it there)
    net = ops.get(f"{V1}/networks/theta").json()
    assert net["safe_rule"]["title"] == TITLE
