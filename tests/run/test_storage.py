"""Where a case's study lives (``pytest_marl.run.hpo.storage``): an RDB storage that rides through a short database
outage and fails as before after a long one (on SQLite with a connection error planted; the real PostgreSQL restart
is in ``tests/plugin/test_shared_run.py``), and the one private Optuna helper the journal file relies on."""

from __future__ import annotations

import pytest
import sqlalchemy.exc

from pytest_marl.run.hpo import storage as storage_module
from pytest_marl.run.hpo.storage import ReconnectingRDBStorage, connection_lost, make_storage


def _gone() -> sqlalchemy.exc.OperationalError:
    return sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("connection refused"))


@pytest.fixture
def rdb(tmp_path, monkeypatch: pytest.MonkeyPatch) -> tuple[ReconnectingRDBStorage, list[str]]:
    monkeypatch.setattr(storage_module, "RETRY_PAUSE", 0.01)
    lines: list[str] = []
    storage = make_storage(f"sqlite:///{tmp_path / 'db.sqlite'}", tmp_path, outage_seconds=0.5, progress=lines.append)
    assert isinstance(storage, ReconnectingRDBStorage)
    return storage, lines


def _fail_first(monkeypatch: pytest.MonkeyPatch, name: str, times: int) -> list[int]:
    """Make the RDB storage's ``name`` raise a connection error ``times`` times (as Optuna wraps it), then work."""
    real = getattr(storage_module.optuna.storages.RDBStorage, name)
    calls = [0]

    def flaky(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] <= times:
            try:
                raise _gone()
            except sqlalchemy.exc.OperationalError as exc:
                raise storage_module.optuna.exceptions.StorageInternalError("commit failed") from exc
        return real(self, *args, **kwargs)

    monkeypatch.setattr(storage_module.optuna.storages.RDBStorage, name, flaky)
    # the retrying wrapper holds the method it wraps: wrap the flaky one
    monkeypatch.setattr(ReconnectingRDBStorage, name, storage_module._retrying(name))
    return calls


def test_a_call_that_fails_while_the_database_is_away_is_retried_until_it_answers(rdb, monkeypatch) -> None:
    storage, lines = rdb
    calls = _fail_first(monkeypatch, "get_all_studies", 3)
    assert storage.get_all_studies() == []
    assert calls == [4]
    assert lines[0].startswith("the Optuna storage stopped answering (StorageInternalError in get_all_studies)")
    assert lines[0].endswith("retrying for up to 0.5 s")
    assert lines[1].startswith("the Optuna storage answers again, after ") and len(lines) == 2


def test_an_outage_longer_than_the_wait_raises_the_error_as_before(rdb, monkeypatch) -> None:
    storage, lines = rdb
    _fail_first(monkeypatch, "get_all_studies", 10_000)
    with pytest.raises(storage_module.optuna.exceptions.StorageInternalError) as raised:
        storage.get_all_studies()
    assert connection_lost(raised.value) is not None
    assert len(lines) == 1  # the outage was told once, and never said to be over


def test_an_error_that_is_not_a_lost_connection_is_not_retried(rdb, monkeypatch) -> None:
    storage, lines = rdb
    with pytest.raises(KeyError):
        storage.get_study_id_from_name("no such study")
    assert lines == []


def test_a_lost_connection_is_found_anywhere_in_the_chain() -> None:
    try:
        try:
            raise _gone()
        except sqlalchemy.exc.OperationalError as exc:
            raise RuntimeError("wrapped") from exc
    except RuntimeError as wrapped:
        assert isinstance(connection_lost(wrapped), sqlalchemy.exc.OperationalError)
    assert connection_lost(ValueError("x")) is None
    assert connection_lost(sqlalchemy.exc.IntegrityError("x", {}, Exception("dup"))) is None


def test_every_storage_call_is_retried() -> None:
    for name in ("create_new_trial", "set_trial_state_values", "get_all_trials", "record_heartbeat"):
        assert name in storage_module.RETRIED
        assert getattr(ReconnectingRDBStorage, name) is not getattr(storage_module.optuna.storages.RDBStorage, name)


def test_the_private_optuna_lock_the_journal_shares_still_exists_and_locks(tmp_path) -> None:
    """``_JournalFile`` rolls back a failed append under the lock Optuna's own writers take, through Optuna's private
    ``optuna.storages.journal._file.get_lock_file``: an Optuna upgrade that moves or changes it fails here."""
    from optuna.storages.journal._file import get_lock_file

    journal = make_storage(None, tmp_path)
    backend = journal._backend
    assert isinstance(backend, storage_module._JournalFile)
    lock_file = tmp_path / "optuna.journal.lock"
    with get_lock_file(backend._lock):  # the lock Optuna's own appends take: a file made exclusively
        assert lock_file.exists()
    assert not lock_file.exists()
    journal.create_new_study([storage_module.optuna.study.StudyDirection.MAXIMIZE], "s")
    assert journal.get_all_studies()[0].study_name == "s"
