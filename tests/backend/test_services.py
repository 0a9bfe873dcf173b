"""The service layer without HTTP: its errors, their one mapping to answers, and the plan
input's stored parameters."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import pytest

from backend.api.deps import problems_error
from backend.api.schemas import PlanRequest
from backend.app import service_error_response
from backend.services.errors import Conflict, Invalid, NotFound
from backend.services.plans import PlanInput


def _body(exc: Exception) -> tuple[int, object]:
    resp = service_error_response(exc)  # type: ignore[arg-type]
    return resp.status_code, json.loads(bytes(resp.body))


def test_not_found_and_conflict_answer_with_their_message() -> None:
    assert _body(NotFound("run 7 does not exist")) == (404, {"detail": "run 7 does not exist"})
    assert _body(Conflict("job 3 is done")) == (409, {"detail": "job 3 is done"})


def test_invalid_answers_in_fastapis_shape_with_the_field() -> None:
    status, body = _body(Invalid("forecast_id", "forecast 4 is a rain forecast"))
    assert status == 422
    assert body == {
        "detail": [
            {
                "loc": ["body", "forecast_id"],
                "msg": "forecast 4 is a rain forecast",
                "type": "value_error",
                "row": None,
                "column": None,
                "field": "forecast_id",
            }
        ]
    }


def test_invalid_with_many_problems_is_the_upload_shape() -> None:
    problems = [
        {"msg": "missing value", "row": 3, "column": "w2", "field": None},
        {"msg": "bad dt", "row": None, "column": None, "field": "dt"},
    ]
    err = Invalid.of(problems, "file", "upload rejected (2 problems)")
    assert err.message == "upload rejected (2 problems)" and err.problems == problems
    assert [p["loc"] for p in err.detail()] == [["file", "row", 3, "column", "w2"], ["file", "dt"]]
    assert problems_error(problems, "file").detail == err.detail()


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {"forecast_id": 3, "volumes": {"T1": 100.0}, "gamma": 0.8},
        {"depths": {"T2": 1.5}, "time": datetime(2005, 10, 19, 1, tzinfo=UTC), "horizon": 12},
        {"time": datetime(2005, 10, 19, 1, 30), "previous_settings": {"V2": 0.5}},
    ],
)
def test_plan_input_stores_the_request_as_the_api_did(fields: dict) -> None:
    req = PlanRequest(**fields)
    # the network is the plan row's column, not one of its params
    stored = PlanInput(**req.model_dump(exclude={"network"})).stored_params(42)
    assert stored == req.model_dump(mode="json", exclude={"network"}) | {"forecast_id": 42}
    assert list(stored) == list(req.model_dump(mode="json", exclude={"network"}))
