"""Answer models of the observation routes (kept apart from :mod:`backend.api.schemas`)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from backend.api.schemas import Utc

#: storage.models.Quantity, spelled out for the OpenAPI document
QuantityName = Literal["depth", "volume", "flow", "rain"]


class ObservationsStored(BaseModel):
    """What a batch did: new rows, rows already stored with the same value, revised rows."""

    stored: int
    unchanged: int
    revised: int
    network: str
    source: str  # the label: the batch's own "source", else the sender
    sent_by: str  # the token that sent it


class ObservationOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    network: str
    sensor: str
    quantity: str
    time: Utc
    value: float  # SI: m, m3, m3/s, mm/h
    unit: str  # the SI unit of `value`
    sent_value: float | None  # the value as sent (None: not kept, a row stored without it)
    sent_unit: str  # the unit it was sent in ("" where not kept)
    arrived_at: Utc
    source: str  # the batch's label (free text), else who sent it
    sent_by: str  # who sent it (a token's or an ingest source's name; "" if stored before)
    revised: int


class ObservationRevisionOut(BaseModel):
    """One value an observation was sent with; the last of its list is the one in force."""

    model_config = ConfigDict(from_attributes=True)

    id: int  # what a control step records in `planned_from.observations[].revision_id`
    observation_id: int
    revision: int  # 0: the first value sent
    value: float  # SI
    unit: str  # the SI unit
    sent_value: float | None
    sent_unit: str
    arrived_at: Utc
    source: str  # the batch's label (free text; without one, the sender)
    sent_by: str  # who sent it (a token's or an ingest source's name; "" if stored before)


class ObservationRevisionsOut(BaseModel):
    observation: ObservationOut
    revisions: list[ObservationRevisionOut]


class LatestObservation(ObservationOut):
    age_s: float  # seconds between its time and `now`


class LatestOut(BaseModel):
    network: str
    now: Utc
    items: list[LatestObservation]
