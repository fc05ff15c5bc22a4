"""Where a case's study lives: a journal file under the run's folder by default (no server, safe for several
processes on one host), or an RDB URL (``--marl-storage``, for example PostgreSQL) shared by several processes or
machines, with Optuna's heartbeats and retry of dead trials (``slots``).
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import json
import os
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna
from optuna.storages.journal import JournalFileBackend

# Optuna's journal backend takes its lock through this private helper; a rolled-back append must hold the same lock
# as Optuna's own writers, so it is imported rather than re-implemented. tests/run/test_storage.py pins that it
# still exists and still locks the journal (an Optuna upgrade that moves it fails there, not in a user's run).
from optuna.storages.journal._file import get_lock_file

from ...core import options, shell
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


RETRY_PAUSE = 1.0
"""Seconds between two tries of a storage call while the database is away."""


def make_storage(
    url: str | None,
    run_dir: Path,
    *,
    heartbeat: int = options.HEARTBEAT_SECONDS,
    outage_seconds: float = options.OUTAGE_SECONDS,
    progress: Callable[[str], None] | None = None,
) -> optuna.storages.BaseStorage:
    """The study storage: a journal file in ``run_dir`` by default, else the RDB at ``url``, with heartbeats and
    Optuna's retry of failed trials (``slots``): a trial silent for twice ``heartbeat`` seconds is taken for dead,
    failed and retried by a live process. An RDB that stops answering is waited for up to ``outage_seconds``
    (``ReconnectingRDBStorage``), each outage and its end told to ``progress``."""
    if url is None:
        run_dir.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(_JournalFile(str(run_dir / JOURNAL_NAME)))
    with warnings.catch_warnings():  # Optuna marks its heartbeat experimental; it is what a shared run relies on
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = ReconnectingRDBStorage(
            storage_url(url),
            engine_kwargs={"pool_pre_ping": True},
            heartbeat_interval=heartbeat,
            grace_period=2 * heartbeat,
            heartbeat_stale_trial_callback=slots.retry,
        )
    storage.outage_seconds, storage.progress = outage_seconds, progress
    return storage


def connection_lost(error: BaseException | None) -> BaseException | None:
    """The database connection error somewhere in the chain that led to ``error`` (SQLAlchemy's or the driver's
    ``OperationalError`` / ``InterfaceError``, which Optuna wraps in ``StorageInternalError``), if there is one."""
    return next(
        (
            e
            for e in shell.causes(error)
            if type(e).__name__ in ("OperationalError", "InterfaceError")
            and type(e).__module__.startswith(("sqlalchemy", "psycopg"))
        ),
        None,
    )


class ReconnectingRDBStorage(optuna.storages.RDBStorage):
    """Optuna's RDB storage, with every storage call retried while the database does not answer, for up to
    ``outage_seconds`` from the first failure; then the error is raised as before (the case fails with the
    sentence that says how to resume).

    Safe to repeat: each call of Optuna's RDB storage is one transaction, rolled back when the connection fails, so
    a retried call does not apply twice (the one window is a commit that reached the server whose answer was lost;
    a retried claim then finds its trial taken and claims another). The pool pings a connection before using it
    (``pool_pre_ping``), so the connections of the server that went away are replaced, not reused."""

    outage_seconds: float = options.OUTAGE_SECONDS
    progress: Callable[[str], None] | None = None

    def _wait(self, name: str, error: BaseException, began: float | None) -> float:
        """Pause before the next try of ``name``, which failed with ``error``; re-raise it once the outage that
        began at ``began`` (None: now) has lasted ``outage_seconds``. Returns when the outage began."""
        now = time.monotonic()
        if began is None:
            began = now
            if self.progress is not None:
                self.progress(
                    f"the Optuna storage stopped answering ({type(error).__name__} in {name}): retrying for up to "
                    f"{self.outage_seconds:g} s"
                )
        if now - began >= self.outage_seconds:
            raise error
        time.sleep(RETRY_PAUSE)
        return began


_INSIDE = threading.local()
"""Whether this thread is inside a retried storage call (the heartbeat thread has its own)."""


def _retrying(name: str) -> Callable[..., Any]:
    method = getattr(optuna.storages.RDBStorage, name)

    @functools.wraps(method)
    def call(self: ReconnectingRDBStorage, *args: Any, **kwargs: Any) -> Any:
        if getattr(_INSIDE, "call", False):  # called by another storage call: the outer one retries
            return method(self, *args, **kwargs)
        began = None
        while True:
            _INSIDE.call = True
            try:
                result = method(self, *args, **kwargs)
            except Exception as exc:
                if connection_lost(exc) is None:
                    raise
                began = self._wait(name, exc, began)
                continue
            finally:
                _INSIDE.call = False
            if began is not None and self.progress is not None:
                self.progress(f"the Optuna storage answers again, after {time.monotonic() - began:.0f} s")
            return result

    return call


RETRIED = (
    *(name for name in vars(optuna.storages.BaseStorage) if not name.startswith("_") and name != "remove_session"),
    "record_heartbeat",
    "_get_stale_trial_ids",
)
"""The storage calls retried: Optuna's storage interface, and the heartbeat's (``BaseHeartbeat``)."""
for _name in RETRIED:
    if callable(getattr(optuna.storages.RDBStorage, _name, None)):
        setattr(ReconnectingRDBStorage, _name, _retrying(_name))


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
