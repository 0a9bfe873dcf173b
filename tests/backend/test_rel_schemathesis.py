"""The service against its own OpenAPI document: schemathesis generates requests for
every operation from the document (positive: data that fits the schema; negative: data that
does not), sends them in-process to the ASGI app with a write token, and checks every response:
no 5xx, the status documented, the body valid under the documented schema, the content type and
headers documented, auth enforced.

The database is seeded (forecasts, a plan, a finished run with traces, a sweep) so reads find
something; the job runner has no workers, so queued runs stay queued. Derandomized, bounded
example counts (``CCMPC_FUZZ_SCALE`` multiplies them). Two checks are left out, both about the
*request* schema being looser than the service, not about responses:
``positive_data_acceptance`` (a well-typed file that is not a forecast, an unknown event name:
422 is the documented answer) and ``negative_data_rejection`` (unknown query parameters are
ignored, as FastAPI does, and the forced Authorization header makes a "missing header" case
valid).
"""

from __future__ import annotations

import collections
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.configuration import set_hypothesis_home_dir
from hypothesis.errors import Unsatisfiable
from schemathesis.checks import negative_data_rejection, positive_data_acceptance
from schemathesis.generation.modes import GenerationMode

from backend.app import create_app
from backend.services.tokens import create_token
from storage import repository as repo
from tests.backend.conftest import REF, forecast_bytes, iso, make_settings

pytestmark = pytest.mark.slow
# hypothesis keeps its caches in ./.hypothesis unless told otherwise: not in the source tree
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "ccmpc-hypothesis")
V1 = "/api/v1"
SCALE = max(1, int(os.environ.get("CCMPC_FUZZ_SCALE", "1")))
EXAMPLES = {GenerationMode.POSITIVE: 25 * SCALE, GenerationMode.NEGATIVE: 10 * SCALE}


def _seed(client: TestClient, app: Any, headers: dict[str, str]) -> None:
    up = client.post(
        f"{V1}/forecasts", files={"file": ("f.csv", forecast_bytes(steps=48))}, headers=headers
    )
    assert up.status_code == 201, up.text
    rain = ["time,RG1,RG2,RG3,RG4"] + [f"{iso(REF, 5 * k)},1,2,3,4" for k in range(30)]
    assert (
        client.post(
            f"{V1}/forecasts",
            params={"kind": "rain"},
            headers=headers,
            content="\n".join(rain),
        ).status_code
        == 202
    )
    doc = {
        "reference_time": iso(REF),
        "inflows": {w: {"mean": [0.1] * 24} for w in ("w1", "w2", "w3", "w4", "w5", "w6")},
    }
    assert (
        client.post(
            f"{V1}/forecasts",
            content=json.dumps(doc),
            headers=headers | {"Content-Type": "application/json"},
        ).status_code
        == 201
    )
    plan = client.post(
        f"{V1}/plans",
        headers=headers,
        json={
            "forecast_id": 1,
            "volumes": dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 10.0),
        },
    )
    assert plan.status_code == 201, plan.text
    rng = np.random.default_rng(0)
    with app.state.sessions.begin() as s:
        run = repo.create_run(
            s, kind="run", controller="static", params={"event": "oct2005"}, event="oct2005"
        )
        run.status = "running"
        repo.save_result(
            s,
            run,
            kpis={"total": 1.0, "cso": {}, "wwtp": 2.0},
            timings={"steps": 50},
            traces={"V_T1": rng.random(50), "cso_T1": np.r_[rng.random(49), np.nan]},
        )
    sweep = client.post(
        f"{V1}/sweeps",
        headers=headers,
        json={"family": "grid", "axes": {"controller": ["static", "bc"]}},
    )
    assert sweep.status_code == 202, sweep.text


class Tally:
    def __init__(self) -> None:
        self.failures: dict[str, list[str]] = collections.defaultdict(list)
        self.cases: collections.Counter[str] = collections.Counter()
        self.statuses: collections.Counter[int] = collections.Counter()
        self.no_negative = 0  # operations without any input to get wrong


EXCLUDED = [positive_data_acceptance, negative_data_rejection]


def fuzz(op: Any, mode: GenerationMode, headers: dict[str, str], tally: Tally) -> None:
    """EXAMPLES[mode] generated cases of one operation; failures are collected, not raised, so
    one run reports every operation."""

    @settings(
        max_examples=EXAMPLES[mode],
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.explicit, Phase.generate],
    )
    @given(case=op.as_strategy(generation_mode=mode))
    def call(case: Any) -> None:
        tally.cases[mode] += 1
        try:
            r = case.call_and_validate(headers=headers, excluded_checks=EXCLUDED)
            tally.statuses[r.status_code] += 1
        except BaseException as exc:  # schemathesis' FailureGroup is a BaseExceptionGroup
            tally.failures[op.label].append(f"[{mode}] {exc}"[:2000])

    try:
        call()
    except Unsatisfiable:  # negative data for an operation that takes nothing (the health checks)
        assert mode == GenerationMode.NEGATIVE, op.label
        tally.no_negative += 1


def test_schemathesis_finds_no_server_error_and_no_schema_violation(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, workers=0, auth_failures_per_minute=0))
    tally = Tally()
    with TestClient(app) as client:
        with app.state.sessions.begin() as s:
            _, write = create_token(s, "schemathesis", "write")
        headers = {"Authorization": f"Bearer {write}"}
        _seed(client, app, headers)
        schema = schemathesis.openapi.from_asgi("/openapi.json", app)
        operations = 0
        for result in schema.get_all_operations():
            operations += 1
            for mode in EXAMPLES:
                fuzz(result.ok(), mode, headers, tally)
    pos, neg = tally.cases[GenerationMode.POSITIVE], tally.cases[GenerationMode.NEGATIVE]
    print(
        f"schemathesis: {operations} operations ({tally.no_negative} without input), {pos} "
        f"positive and {neg} negative cases; "
        f"statuses {dict(sorted(tally.statuses.items()))}"
    )  # shown with -s
    assert operations >= 29
    report = "\n\n".join(f"{label}:\n{msgs[0]}" for label, msgs in tally.failures.items())
    assert not tally.failures, report
    st = tally.statuses
    assert st[200] > 100 and st[201] + st[202] > 10 and st[422] > 100, st
