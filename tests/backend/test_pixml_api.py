"""PI-XML over the service: REST uploads of a mapped FEWS forecast, an ensemble and
an observation series, a scheduled folder ingestion, a plan from a PI-XML forecast, and the
PI-XML exports (forecasts, plans, settings in force, alarms)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import IngestSource, NameMapping, PlanTrigger
from backend.services.tokens import create_token
from solver.formats import Problems, parse_inflow, parse_rain, read_series
from storage.models import Alarm, OperationStep
from tests.backend.conftest import Api, _tokens, make_settings

V1 = "/api/v1"
DATA = Path(__file__).parent / "data"
REF = datetime(2005, 10, 19, tzinfo=UTC)
INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
GAUGES = ("RG1", "RG2", "RG3", "RG4")
XML = {"Content-Type": "application/xml"}
MAPPING = NameMapping(
    locations={f"FEWS_LOC_{i}": f"w{i}" for i in range(1, 7)}
    | {f"RAIN_{i}": f"RG{i}" for i in range(1, 5)}
    | {"FEWS_T1": "T1"},
    parameters={
        "Q.fcst": "inflow",
        "Q.fcst.std": "inflow_std",
        "P.fcst": "rain",
        "H.obs": "depth",
        "Q.obs": "flow",
    },
    fill="linear",
)
VOLS = {"T1": 300, "T2": 500, "T3": 1500, "T4": 300, "T5": 300, "T6": 300}


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    app = create_app(make_settings(tmp_path, mapping=MAPPING), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def _upload(api: Api, sample: str, **params: Any) -> Any:
    body = (DATA / sample).read_bytes()
    return api.client.post(
        f"{V1}/forecasts", content=body, params=params, headers={**api.write, **XML}
    )


def test_a_mapped_fews_forecast_is_stored_under_the_network_names_and_planned(api: Api) -> None:
    r = _upload(api, "pi_inflow_fews.xml", name="fews.xml")
    assert r.status_code == 201, r.text
    fc = r.json()
    assert fc["inflows"] == list(INFLOWS) and fc["steps"] == 24
    assert fc["reference_time"].startswith("2005-10-19T00:00:00")
    assert fc["meta"]["resampling"]["from_s"] == 900.0 and fc["meta"]["filled"] == 1
    raw = api.get(f"{V1}/forecasts/{fc['id']}/raw")
    assert raw.headers["content-type"].startswith("application/xml")
    data = api.get(f"{V1}/forecasts/{fc['id']}/data").json()
    assert data["series"]["w1"]["mean"][0] == pytest.approx(0.2)
    # a plan made from it
    r = api.post(f"{V1}/plans", json={"forecast_id": fc["id"], "volumes": VOLS})
    assert r.status_code == 201, r.text
    plan = r.json()
    assert plan["forecast_id"] == fc["id"]
    # exported as PI-XML: planned volumes per tank, flows and the settings per outlet
    x = api.get(f"{V1}/export/pi-xml/plans/{plan['id']}", params={"time_zone": 1})
    assert x.status_code == 200 and x.headers["content-type"].startswith("application/xml")
    series = read_series(x.content, Problems())
    got = {(s.location, s.parameter): s for s in series}
    vol = got[("T3", "volume")]
    assert vol.times[0] == REF and vol.values[0] == pytest.approx(1500)
    assert len(vol.values) == plan["horizon"] + 1
    assert got[("V2", "setting")].values == [pytest.approx(plan["settings"]["V2"])]
    assert got[("V2", "flow")].values == pytest.approx(plan["flows"]["V2"])


def test_an_unmapped_location_is_rejected_and_nothing_stored(api: Api, tmp_path: Path) -> None:
    body = (DATA / "pi_inflow_fews.xml").read_bytes().replace(b"FEWS_LOC_6", b"FEWS_LOC_9")
    r = api.client.post(f"{V1}/forecasts", content=body, headers={**api.write, **XML})
    assert r.status_code == 422
    assert any(
        "FEWS_LOC_9" in d["msg"] and d["field"] == "series[10].header.locationId"
        for d in r.json()["detail"]
    )
    assert api.count("forecasts") == 0


def test_the_ensemble_over_rest_and_its_export_round_trip(api: Api) -> None:
    r = _upload(api, "pi_rain_ensemble.xml", kind="rain")
    assert r.status_code == 202, r.text
    fc = r.json()
    assert fc["inflows"] == list(GAUGES) and fc["meta"]["members"] == 3
    x = api.get(f"{V1}/export/pi-xml/forecasts/{fc['id']}")
    again = parse_rain(x.content, gauges=GAUGES, fmt="pi-xml")
    sent = parse_rain(
        (DATA / "pi_rain_ensemble.xml").read_bytes(),
        gauges=GAUGES,
        fmt="pi-xml",
        mapping=MAPPING.to_map(),
    )
    assert np.array_equal(again.intensity, sent.intensity)
    assert again.reference_time == sent.reference_time == REF


def test_an_inflow_export_reads_back_identically(api: Api) -> None:
    fc = _upload(api, "pi_inflow_fews.xml").json()
    x = api.get(f"{V1}/export/pi-xml/forecasts/{fc['id']}", params={"time_zone": -3})
    back = parse_inflow(x.content, inflows=INFLOWS, fmt="pi-xml")
    data = api.get(f"{V1}/forecasts/{fc['id']}/data").json()
    assert back.reference_time == REF
    assert back.mean[:, 3].tolist() == data["series"]["w4"]["mean"]
    assert back.std[:, 3].tolist() == data["series"]["w4"]["std"]


def test_pi_xml_observations_over_rest(api: Api) -> None:
    with api.app.state.sessions.begin() as s:
        _, secret = create_token(s, "scada", "observe")
    body = (DATA / "pi_observations.xml").read_bytes()
    r = api.client.post(
        f"{V1}/observations", content=body, headers={"Authorization": f"Bearer {secret}", **XML}
    )
    assert r.status_code == 200, r.text
    assert r.json()["stored"] == 6
    rows = api.get(f"{V1}/observations", params={"sensor": "T1"}).json()["items"]
    assert {round(o["value"], 4) for o in rows} == {1.2, 1.255, 1.3125}


def test_settings_in_force_and_alarms_exported(api: Api) -> None:
    with api.app.state.sessions.begin() as s:
        for k in range(3):
            t = REF + timedelta(minutes=5 * k)
            s.add(
                OperationStep(
                    network="astlingen",
                    time=t,
                    valid_until=t + timedelta(minutes=10),
                    source="plan" if k < 2 else "fallback",
                    settings={"V2": 0.1 * (k + 1), "V3": 1.0},
                )
            )
        s.add(
            Alarm(
                network="astlingen",
                key="cso_expected:T1",
                rule="cso_expected",
                severity="critical",
                state="cleared",
                message="overflow expected at T1",
                raised_at=REF,
                updated_at=REF,
                cleared_at=REF + timedelta(minutes=20),
            )
        )
    x = api.get(f"{V1}/export/pi-xml/operations")
    got = {s.location: s for s in read_series(x.content, Problems())}
    assert got["V2"].values == pytest.approx([0.1, 0.2, 0.3]) and got["V2"].flags[2] == "3"
    assert got["V2"].times == [REF + timedelta(minutes=5 * k) for k in range(3)]
    a = api.get(f"{V1}/export/pi-xml/alarms", params={"time_zone": 2}).content
    [alarm] = read_series(a, Problems())
    assert alarm.parameter == "alarm.cso_expected" and alarm.values == [2.0, 0.0]
    assert alarm.times == [REF, REF + timedelta(minutes=20)] and b'comment="cleared"' in a


def test_a_scheduled_folder_ingests_pi_xml_with_its_own_mapping(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    src = IngestSource(
        name="fews",
        folder=inbox,
        glob="*.xml",
        interval_s=0.3,
        plan=PlanTrigger(controller="mpc", horizon=12),
        mapping=MAPPING,
    )
    obs = IngestSource(
        name="fews-obs",
        folder=tmp_path / "levels",
        glob="*.xml",
        interval_s=0.3,
        kind="observations",
        mapping=MAPPING,
    )
    (tmp_path / "levels").mkdir()
    app = create_app(make_settings(tmp_path, workers=0, ingest=[src, obs]))
    with TestClient(app) as client:
        api = Api(client, *_tokens(app))
        (inbox / "fc.xml").write_bytes((DATA / "pi_inflow_fews.xml").read_bytes())
        (tmp_path / "levels" / "o.xml").write_bytes((DATA / "pi_observations.xml").read_bytes())
        deadline = time.monotonic() + 15
        items: list[dict[str, Any]] = []
        while time.monotonic() < deadline and len(items) < 2:
            items = api.get(f"{V1}/ingestions").json()["items"]
            time.sleep(0.1)
        by = {i["source"]: i for i in items}
        assert by["fews"]["status"] == "ok" and by["fews"]["plan_id"], by
        assert by["fews-obs"]["status"] == "ok" and "6 stored" in by["fews-obs"]["detail"]
        fc = api.get(f"{V1}/forecasts/{by['fews']['forecast_id']}").json()
        assert fc["inflows"] == list(INFLOWS) and fc["meta"]["ingest_source"] == "fews"


def test_the_mapping_is_read_from_the_settings_file(tmp_path: Path) -> None:
    from backend.config import load_settings
    from backend.ingest import Ingestor

    path = tmp_path / "ccmpc.toml"
    path.write_text(
        '[mapping]\nlocations = { "FEWS_LOC_1" = "w1" }\nparameters = { "Q.sim" = "inflow" }\n'
        '[[ingest]]\nname = "fews"\nfolder = "in"\n'
        'mapping = { locations = { "FEWS_LOC_1" = "w2" }, fill = "linear" }\n',
        encoding="utf-8",
    )
    settings = load_settings(path, database=tmp_path / "x.db")
    assert settings.mapping.parameters == {"Q.sim": "inflow"}
    src = settings.ingest[0]
    from solver.network import load_network

    merged = Ingestor(settings, None, load_network()).mapping(src)  # type: ignore[arg-type]
    assert merged.location("fews_loc_1") == "w2" and merged.parameter("Q.SIM") == "inflow"
    assert merged.fill == "linear"
    with pytest.raises(ValueError, match="fill"):
        NameMapping.model_validate({"fill": "zero"})
