"""The vocabularies the service's owners define, in one answer (:mod:`backend.services.vocabulary`):
what a client reads instead of spelling names, labels, statuses, defaults and bounds."""

from __future__ import annotations

from fastapi import APIRouter

from backend.api.deps import Reader
from backend.api.schemas import VocabularyOut
from backend.services.vocabulary import vocabulary

router = APIRouter()


@router.get("/vocabulary", response_model=VocabularyOut, tags=["network"])
def read_vocabulary(_: Reader) -> VocabularyOut:
    """The controllers (name, label, capabilities), the run statuses (and what each means), the
    outflow limits with their labels, the solvers and formulations with their defaults, the
    paper's sweep families, the forecast kinds, and every run parameter with its default and its
    bounds as `POST /runs` validates them. The same for every network; a network's default event
    is its description's `default_event` (`GET /networks`)."""
    return VocabularyOut.model_validate(vocabulary())
