"""Storage layer (SQLAlchemy 2.0 over SQLite) for forecasts, runs, traces, sweeps and tokens.

``db`` builds engines and runs the Alembic migrations, ``models`` holds the tables, ``repository``
is the only place that reads and writes rows. Only the job layer in ``backend`` joins it with
``solver``; it knows tables, not optimization.
"""
