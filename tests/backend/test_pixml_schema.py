"""Every PI-XML export (forecasts, plans, settings in force, alarms) and every PI-XML sample is
valid against the structure of Delft-FEWS ``pi_timeseries.xsd`` (tests/data/pi/README.md says
what that file is and why it is not Deltares' own)."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
import xmlschema
from fastapi.testclient import TestClient

from backend.app import create_app
from storage.models import Alarm, OperationStep
from tests.backend.conftest import Api, _tokens, make_settings
from tests.backend.test_pixml_api import DATA, MAPPING, REF, V1, VOLS, _upload

SCHEMA = Path(__file__).parents[1] / "data" / "pi" / "pi_timeseries_structure.xsd"


@pytest.fixture(scope="module")
def schema() -> xmlschema.XMLSchema:
    return xmlschema.XMLSchema(str(SCHEMA))


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    app = create_app(make_settings(tmp_path, mapping=MAPPING), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def _errors(schema: xmlschema.XMLSchema, data: bytes) -> list[str]:
    return [str(e).splitlines()[0] for e in schema.iter_errors(data.decode("utf-8"))]


def _add_steps_and_alarms(api: Api) -> None:
    with api.app.state.sessions.begin() as s:
        for k in range(3):
            t = REF + timedelta(minutes=5 * k)
            s.add(
                OperationStep(
                    network="astlingen",
                    time=t,
                    valid_until=t + timedelta(minutes=10),
                    source="plan" if k < 2 else "override",
                    settings={"V2": 0.1 * (k + 1), "V3": 1.0},
                )
            )
        s.add(
            Alarm(
                network="astlingen",
                key="cso_expected:T1",
                rule="cso_expected",
                severity="warning",
                state="cleared",
                message="overflow <expected> & soon",
                raised_at=REF,
                updated_at=REF,
                acknowledged_at=REF + timedelta(minutes=3),
                acknowledged_by="operator",
                cleared_at=REF + timedelta(minutes=20),
            )
        )


def test_every_export_is_valid_pi_xml(api: Api, schema: xmlschema.XMLSchema) -> None:
    inflow = _upload(api, "pi_inflow_fews.xml").json()
    rain = _upload(api, "pi_rain_ensemble.xml", kind="rain").json()
    r = api.post(f"{V1}/plans", json={"forecast_id": inflow["id"], "volumes": VOLS})
    assert r.status_code == 201, r.text
    _add_steps_and_alarms(api)
    urls = {
        "inflow": f"{V1}/export/pi-xml/forecasts/{inflow['id']}",
        "rain ensemble": f"{V1}/export/pi-xml/forecasts/{rain['id']}",
        "plan": f"{V1}/export/pi-xml/plans/{r.json()['id']}",
        "settings in force": f"{V1}/export/pi-xml/operations",
        "alarms": f"{V1}/export/pi-xml/alarms",
    }
    for what, url in urls.items():
        for tz in (0.0, 1.0, -3.5):
            x = api.get(url, params={"time_zone": tz})
            assert x.status_code == 200, (what, x.text)
            assert _errors(schema, x.content) == [], (what, tz)
            assert f"<timeZone>{tz:.1f}</timeZone>".encode() in x.content
            assert b'version="1.5"' in x.content
    plan = api.get(urls["plan"]).content
    assert plan.count(b"<forecastDate ") == plan.count(b"<series>")  # every plan series
    alarms = api.get(urls["alarms"]).content
    assert b'comment="acknowledged by operator"' in alarms and b"&lt;expected&gt;" in alarms


def test_the_samples_are_valid_pi_xml(schema: xmlschema.XMLSchema) -> None:
    for sample in ("pi_inflow_fews.xml", "pi_rain_ensemble.xml", "pi_observations.xml"):
        assert _errors(schema, (DATA / sample).read_bytes()) == [], sample


def test_the_structure_catches_what_a_fews_import_refuses(schema: xmlschema.XMLSchema) -> None:
    good = (DATA / "pi_observations.xml").read_bytes()
    assert _errors(schema, good) == []
    no_missval = good.replace(b"<missVal>-999.0</missVal>", b"", 1)
    units_first = good.replace(b"<type>", b"<units>m</units><type>", 1)
    text_flag = good.replace(b'flag="0"', b'flag="good"', 1)
    bad_time = good.replace(b'time="02:00:00"', b'time="2:00"', 1)
    for bad in (no_missval, units_first, text_flag, bad_time):
        assert bad != good and _errors(schema, bad)
