"""The 413 states the limit docs/api.md states: the configured upload limit (the
file's size), not the larger request size the multipart overhead allows; the JSON body limit
likewise. Whichever check refuses the body (the middleware on the declared length, or the
route on the file it read), the message is the same."""

from __future__ import annotations

import re
from pathlib import Path

from backend.api.security import MAX_JSON_BODY, MULTIPART_OVERHEAD
from backend.config import Settings
from tests.backend.conftest import Api

V1 = "/api/v1"
API_DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"
UPLOAD_413 = "the upload is larger than the limit of 5,000,000 bytes (5 MB)"


def test_the_api_doc_states_the_default_upload_limit() -> None:
    assert Settings().max_upload_bytes == 5_000_000
    text = " ".join(API_DOC.read_text(encoding="utf-8").split())
    stated = re.search(
        r"413 for a file above `max_upload_bytes` \(default ([\d,]+) bytes \((\d+) MB\)", text
    )
    assert stated is not None
    assert stated.group(1) == "5,000,000" and stated.group(2) == "5"
    assert stated.group(1) in UPLOAD_413 and f"({stated.group(2)} MB)" in UPLOAD_413


def test_every_upload_413_states_the_configured_limit(api: Api) -> None:
    limit = api.app.state.settings.max_upload_bytes
    # refused by the middleware on its declared length (more than limit + overhead)
    past_all = b"x" * (limit + MULTIPART_OVERHEAD + 1)
    r = api.post(
        f"{V1}/forecasts", content=past_all, headers=api.write | {"Content-Type": "text/csv"}
    )
    assert r.status_code == 413 and r.json()["detail"] == UPLOAD_413
    # refused by the route: the file is one byte too large, the request within limit + overhead
    r = api.post(f"{V1}/forecasts", files={"file": ("f.csv", b"x" * (limit + 1), "text/csv")})
    assert r.status_code == 413 and r.json()["detail"] == UPLOAD_413
    r = api.post(
        f"{V1}/forecasts",
        content=b"x" * (limit + 1),
        headers=api.write | {"Content-Type": "text/csv"},
    )
    assert r.status_code == 413 and r.json()["detail"] == UPLOAD_413
    assert api.count("forecasts") == 0


def test_a_json_body_413_states_its_limit(api: Api) -> None:
    r = api.post(
        f"{V1}/plans",
        content=b" " * (MAX_JSON_BODY + 1),
        headers=api.write | {"Content-Type": "application/json"},
    )
    assert r.status_code == 413
    assert r.json()["detail"] == (
        "the request body is larger than the limit of 1,000,000 bytes (1 MB)"
    )


def test_a_small_configured_limit_is_stated_in_bytes(api: Api) -> None:
    api.app.state.settings.max_upload_bytes = 2000
    r = api.post(
        f"{V1}/forecasts", content=b"x" * 100_000, headers=api.write | {"Content-Type": "text/csv"}
    )
    assert r.status_code == 413
    assert r.json()["detail"] == "the upload is larger than the limit of 2,000 bytes"
