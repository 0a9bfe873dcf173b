"""The gateway's state on disk (one SQLite file): every reading and every applied record until
the service has acknowledged it, the settings held and the safe rule last learnt.

A reading is written to the file when it is read from the plant, before anything is sent, and
deleted only after the service answered 2xx for the batch that carried it; batches go out in
the order the readings were taken. A gateway killed between the service's answer and the
delete sends the batch again after its restart: observations are idempotent by (sensor,
quantity, time) on the service, so the second copy is "unchanged". Applied records go the same
way (a copy may then be logged twice).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS readings (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    time TEXT NOT NULL,
    sensor TEXT NOT NULL,
    quantity TEXT NOT NULL,
    value REAL NOT NULL,
    unit TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS applied (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    body TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS state (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
"""


@dataclass(frozen=True)
class Reading:
    time: str  # ISO 8601 UTC
    sensor: str
    quantity: str
    value: float
    unit: str

    def row(self) -> dict[str, Any]:
        return {
            "time": self.time,
            "sensor": self.sensor,
            "quantity": self.quantity,
            "value": self.value,
            "unit": self.unit,
        }


class DiskQueue:
    """The state file; every method commits before it returns (synchronous: each call is a
    few small statements on a local file)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")  # a reading acknowledged is on the disk
        self.db.executescript(SCHEMA)

    def close(self) -> None:
        self.db.close()

    # --- readings --------------------------------------------------------------------------

    def put_readings(self, readings: list[Reading]) -> None:
        if not readings:
            return
        with self.db:
            self.db.execute("BEGIN")
            self.db.executemany(
                "INSERT INTO readings (time, sensor, quantity, value, unit) VALUES (?,?,?,?,?)",
                [(r.time, r.sensor, r.quantity, r.value, r.unit) for r in readings],
            )

    def head_readings(self, limit: int, upto: int | None = None) -> list[tuple[int, Reading]]:
        """The oldest ``limit`` readings with their ids (at most ``upto``), oldest first."""
        rows = self.db.execute(
            "SELECT id, time, sensor, quantity, value, unit FROM readings WHERE id <= ? "
            "ORDER BY id LIMIT ?",
            (upto if upto is not None else 2**62, limit),
        ).fetchall()
        return [(r[0], Reading(r[1], r[2], r[3], float(r[4]), r[5])) for r in rows]

    def last_reading_id(self) -> int:
        return int(self.db.execute("SELECT coalesce(max(id), 0) FROM readings").fetchone()[0])

    def drop_readings(self, ids: list[int]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            self.db.executemany("DELETE FROM readings WHERE id = ?", [(i,) for i in ids])

    # --- applied records -------------------------------------------------------------------

    def put_applied(self, body: dict[str, Any]) -> None:
        self.db.execute("INSERT INTO applied (body) VALUES (?)", (json.dumps(body),))

    def head_applied(self) -> tuple[int, dict[str, Any]] | None:
        row = self.db.execute("SELECT id, body FROM applied ORDER BY id LIMIT 1").fetchone()
        return None if row is None else (int(row[0]), json.loads(row[1]))

    def drop_applied(self, ident: int) -> None:
        self.db.execute("DELETE FROM applied WHERE id = ?", (ident,))

    # --- sizes and state -------------------------------------------------------------------

    def sizes(self) -> tuple[int, int]:
        """(readings, applied records) waiting."""
        r = self.db.execute("SELECT count(*) FROM readings").fetchone()[0]
        a = self.db.execute("SELECT count(*) FROM applied").fetchone()[0]
        return int(r), int(a)

    def get(self, key: str) -> Any:
        row = self.db.execute("SELECT value FROM state WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def set(self, key: str, value: Any) -> None:
        self.db.execute(
            "INSERT INTO state (key, value) VALUES (?, ?) "
            "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            (key, json.dumps(value)),
        )
