"""Where a case's study lives: a journal file under the run's folder by default (no server, safe for several
processes on one host), or an RDB URL (``--marl-storage``, for example PostgreSQL) shared by several processes or
machines, with Optuna's heartbeats and retry of dead trials (``slots``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.storages.journal import JournalFileBackend

# Optuna's journal backend takes its lock through this private helper; a rolled-back append must hold the same lock
# as Optuna's own writers, so it is imported rather than re-implemented. tests/framework/test_storage.py pins that it
# still exists and still locks the journal (an Optuna upgrade that moves it fails there, not in a user's run).
from optuna.storages.journal._file import get_lock_file

from ...core import options
from ...core.files import JOURNAL_NAME
from . import slots

POSTGRES_DRIVERS = ("psycopg", "psycopg2")
"""The PostgreSQL drivers SQLAlchemy knows by these names: psycopg 3 (``pytest-marl[postgres]``) and psycopg2."""


def storage_url(url: str) -> str:
    """The URL Optuna is given for ``--marl-storage``: a ``postgresql://`` (or ``postgres://``) URL without a driver
    names an installed one, SQLAlchemy's default for the scheme first (psycopg 3 from SQLAlchemy 2.1 on, psycopg2
    before), so the documented form works with either driver installed; any other URL as it is."""
    scheme, separator, rest = url.partition("://")
    if not separator or scheme not in ("postgresql", "postgres"):
        return url
    from sqlalchemy.dialects import postgresql

    default = postgresql.dialect.driver
    for driver in (default, *(d for d in POSTGRES_DRIVERS if d != default)):
        if importlib.util.find_spec(driver) is not None:
            return f"postgresql+{driver}://{rest}"
    raise ValueError(
        "no PostgreSQL driver is installed (neither psycopg nor psycopg2); pip install 'pytest-marl[postgres]'"
    )


def create_schema(url: str) -> str:
    """Create the RDB schema at ``url`` once, before any worker starts (several processes creating it at once race:
    SQLite's "UNIQUE constraint failed: alembic_version"; the losers try again); returns the URL used
    (``storage_url``). Raises what SQLAlchemy or Optuna raised when the database cannot be used."""
    used = storage_url(url)
    for attempt in range(3):
        try:
            optuna.storages.RDBStorage(used)
            break
        except Exception as exc:
            if type(exc).__name__ not in ("IntegrityError", "ProgrammingError") or attempt == 2:
                raise
            time.sleep(1.0)
    return used


def make_storage(
    url: str | None, run_dir: Path, heartbeat: int = options.HEARTBEAT_SECONDS
) -> optuna.storages.BaseStorage:
    """The study storage: a journal file in ``run_dir`` by default, else the RDB at ``url``, with heartbeats and
    Optuna's retry of failed trials (``slots``): a trial silent for twice ``heartbeat`` seconds is taken
    for dead, failed and retried by a live process."""
    if url is None:
        run_dir.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(_JournalFile(str(run_dir / JOURNAL_NAME)))
    with warnings.catch_warnings():  # Optuna marks its heartbeat experimental; it is what a shared run relies on
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            storage_url(url),
            engine_kwargs={"pool_pre_ping": True},
            heartbeat_interval=heartbeat,
            grace_period=2 * heartbeat,
            heartbeat_stale_trial_callback=slots.retry,
        )


class _JournalFile(JournalFileBackend):
    """Optuna's journal file, except that a write that fails (a full disk) is rolled back and names the file.

    Optuna's reader skips a torn last line only while it is the last: a resumed run appending after it would make
    the journal unreadable, so the torn write is truncated away (truncating needs no space)."""

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        with get_lock_file(self._lock):
            size = os.path.getsize(self._file_path)
            try:
                with open(self._file_path, "ab") as file:
                    file.write(("\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n").encode())
                    file.flush()
                    os.fsync(file.fileno())
            except OSError as exc:
                with contextlib.suppress(OSError):
                    os.truncate(self._file_path, size)
                raise OSError(exc.errno, exc.strerror, self._file_path) from exc
