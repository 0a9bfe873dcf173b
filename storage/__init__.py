"""Storage layer (SQLAlchemy over SQLite) for forecasts, runs, traces and tokens.

Only the job layer in ``backend`` joins it with ``solver``; it knows tables, not optimization.
The tables arrive with the REST service.
"""
