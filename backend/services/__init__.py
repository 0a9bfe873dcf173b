"""The service layer: what the API, the ingestor and the job runner do with forecasts, plans,
runs and sweeps, as plain functions over a Session (the caller commits).

Services raise :mod:`backend.services.errors` (never HTTP errors); ``backend.app`` turns them
into 404, 409 and 422 answers in one exception handler. Rows are read and written through
:mod:`storage.repository`.
"""
