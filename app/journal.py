"""The task journal: SQLite in WAL mode, one row per task and one per transition (state
or stage change). A daemon that was killed finds its unfinished tasks on the next start
and ends them `aborted` with error `daemon_restart` (docs/app.md "Journal").

Thread-safe (one connection behind a lock): the tick thread writes, Zenoh callbacks
read the latest status of a task.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

FINAL = frozenset({"succeeded", "aborted", "canceled"})
SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    task TEXT PRIMARY KEY, request TEXT NOT NULL UNIQUE, created REAL NOT NULL,
    updated REAL NOT NULL, state TEXT NOT NULL, stage TEXT NOT NULL, progress REAL NOT NULL,
    message TEXT NOT NULL, error TEXT, body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS transitions (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, task TEXT NOT NULL, stamp REAL NOT NULL,
    state TEXT NOT NULL, stage TEXT NOT NULL, error TEXT, message TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS transitions_task ON transitions(task);
"""
COLUMNS = ("task", "request", "created", "updated", "state", "stage", "progress", "message",
           "error")


class Journal:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
        mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise RuntimeError(f"journal {self.path}: SQLite refused WAL mode ({mode})")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def journal_mode(self) -> str:
        with self._lock:
            return self._db.execute("PRAGMA journal_mode").fetchone()[0]

    def create(self, task: str, request: str, body: dict[str, Any]) -> dict[str, Any]:
        now = time.time()
        row = {"task": task, "request": request, "created": now, "updated": now,
               "state": "accepted", "stage": "receive", "progress": 0.0, "message": "accepted",
               "error": None}
        with self._lock, self._db:
            self._db.execute(
                "INSERT INTO tasks VALUES (?,?,?,?,?,?,?,?,?,?)",
                (task, request, now, now, "accepted", "receive", 0.0, "accepted", None,
                 json.dumps(body)[:100_000]))
            self._db.execute("INSERT INTO transitions (task, stamp, state, stage, error, "
                             "message) VALUES (?,?,?,?,?,?)",
                             (task, now, "accepted", "receive", None, "accepted"))
        return row

    def update(self, task: str, state: str, stage: str, progress: float, message: str,
               error: str | None, transition: bool) -> None:
        now = time.time()
        with self._lock, self._db:
            self._db.execute("UPDATE tasks SET updated=?, state=?, stage=?, progress=?, "
                             "message=?, error=? WHERE task=?",
                             (now, state, stage, progress, message, error, task))
            if transition:
                self._db.execute("INSERT INTO transitions (task, stamp, state, stage, error, "
                                 "message) VALUES (?,?,?,?,?,?)",
                                 (task, now, state, stage, error, message))

    def _row(self, where: str, value: str) -> dict[str, Any] | None:
        with self._lock:
            cur = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM tasks WHERE {where}=?",
                                   (value,))
            r = cur.fetchone()
        return None if r is None else dict(zip(COLUMNS, r, strict=True))

    def by_task(self, task: str) -> dict[str, Any] | None:
        return self._row("task", task)

    def by_request(self, request: str) -> dict[str, Any] | None:
        return self._row("request", request)

    def transitions(self, task: str) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT stamp, state, stage, error, message FROM "
                                    "transitions WHERE task=? ORDER BY seq", (task,)).fetchall()
        return [dict(zip(("stamp", "state", "stage", "error", "message"), r, strict=True))
                for r in rows]

    def recent(self, limit: int = 50) -> list[dict[str, Any]]:
        """The newest `limit` tasks, newest first (`finished`: when a final state was
        reached, else None)."""
        with self._lock:
            rows = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM tasks ORDER BY created "
                                    "DESC LIMIT ?", (int(limit),)).fetchall()
        out = []
        for r in rows:
            row = dict(zip(COLUMNS, r, strict=True))
            row["finished"] = row["updated"] if row["state"] in FINAL else None
            out.append(row)
        return out

    def recover(self) -> list[dict[str, Any]]:
        """End every unfinished task `aborted` / `daemon_restart`; returns their rows."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT {', '.join(COLUMNS)} FROM tasks WHERE state NOT IN "
                "('succeeded', 'aborted', 'canceled')").fetchall()
        out = []
        for r in rows:
            row = dict(zip(COLUMNS, r, strict=True))
            msg = f"the daemon stopped during stage {row['stage']}; task aborted on restart"
            self.update(row["task"], "aborted", row["stage"], row["progress"], msg,
                        "daemon_restart", True)
            out.append(self.by_task(row["task"]))
        return [r for r in out if r is not None]
