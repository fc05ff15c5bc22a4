"""A case's HPO shared through its storage (``pytest_marl.run.hpo.slots``), on the journal file: slots claimed once
each, samplers seeded per slot, dead processes' trials retried, each re-training seed run once. The same through a real
PostgreSQL and several pytest processes is in ``tests/plugin/test_shared_run.py``."""

from __future__ import annotations

import subprocess
import sys

import optuna
import pytest
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from pytest_marl.core import shell
from pytest_marl.run.hpo import slots
from pytest_marl.run.hpo.methods import random_sampler, tpe_sampler
from pytest_marl.run.hpo.storage import storage_url
from pytest_marl.run.hpo.study import SlotSeededSampler

FINGERPRINT = {"budget": "tiny", "seed": 0}


@pytest.fixture
def storage(tmp_path):
    return optuna.storages.JournalStorage(JournalFileBackend(str(tmp_path / "optuna.journal")))


def test_the_creator_enqueues_the_slots_and_a_second_process_loads_them(storage) -> None:
    first = slots.open_study("run/case", storage, slot_count=5, fingerprint=FINGERPRINT)
    second = slots.open_study("run/case", storage, slot_count=5, fingerprint=FINGERPRINT)
    assert [t.number for t in second.get_trials(states=(TrialState.WAITING,))] == [0, 1, 2, 3, 4]
    assert len(first.get_trials()) == 5  # loading enqueued nothing more


def test_a_study_whose_creator_died_while_enqueueing_is_finished_by_the_next_process(storage) -> None:
    study = optuna.create_study(study_name="run/case", storage=storage, direction="maximize")
    study.set_user_attr(slots.CREATOR_ATTR, {"host": slots.HOST, "pid": _dead_pid()})
    for slot in range(2):  # 2 of 5 slots enqueued, never marked ready
        study.enqueue_trial({}, user_attrs={"slot": slot})
    resumed = slots.open_study("run/case", storage, slot_count=5, fingerprint=FINGERPRINT)
    assert sorted(t.user_attrs["slot"] for t in resumed.get_trials(states=(TrialState.WAITING,))) == [0, 1, 2, 3, 4]


def test_a_study_made_for_another_budget_is_refused_in_one_sentence(storage) -> None:
    slots.open_study("run/case", storage, slot_count=5, fingerprint=FINGERPRINT)
    with pytest.raises(slots.StudyMismatch, match=r"slots 5 there, 6 here.*another --marl-run name"):
        slots.open_study("run/case", storage, slot_count=6, fingerprint=FINGERPRINT)
    with pytest.raises(slots.StudyMismatch, match=r"seed 0 there, 1 here"):
        slots.open_study("run/case", storage, slot_count=5, fingerprint={**FINGERPRINT, "seed": 1})


def test_each_slot_is_claimed_once_whichever_process_asks(storage) -> None:
    a = slots.open_study("run/case", storage, slot_count=6, fingerprint=FINGERPRINT)
    b = slots.open_study("run/case", storage, slot_count=6, fingerprint=FINGERPRINT)
    claimed = []
    for study in (a, b, b, a, a, b, a, b):
        trial = slots.claim(study)
        if trial is not None:
            claimed.append(slots.trial_slot(trial))
    assert sorted(claimed) == [0, 1, 2, 3, 4, 5]
    assert slots.counts(a) == {"finished": 0, "running": 6, "waiting": 0, "lost": 0}


def _draws(storage, name: str, order_of_studies: list[int], make) -> dict[int, float]:
    """Run every slot of a random-search study, alternating between study handles as ``order_of_studies`` says."""
    studies = [
        slots.open_study(
            name,
            storage,
            slot_count=6,
            fingerprint=FINGERPRINT,
            sampler=SlotSeededSampler(make, 7),
            pruner=optuna.pruners.NopPruner(),
        )
        for _ in range(max(order_of_studies) + 1)
    ]
    draws = {}
    for index in order_of_studies:
        trial = slots.claim(studies[index])
        if trial is None:
            break
        draws[slots.trial_slot(trial)] = trial.suggest_float("x", 0.0, 1.0)
        studies[index].tell(trial, draws[slots.trial_slot(trial)])
    return draws


def test_random_search_gives_each_slot_the_same_draw_however_many_processes_share_it(storage) -> None:
    alone = _draws(storage, "alone", [0] * 6, random_sampler)
    shared_by_three = _draws(storage, "three", [2, 0, 1, 1, 2, 0], random_sampler)
    assert alone == shared_by_three
    assert len(set(alone.values())) == 6  # and the slots differ from one another


def test_tpe_is_repeatable_in_one_process(storage) -> None:
    assert _draws(storage, "one", [0] * 6, tpe_sampler) == _draws(storage, "again", [0] * 6, tpe_sampler)


def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_a_trial_whose_process_died_is_failed_and_retried_with_its_slot_and_params(storage) -> None:
    study = slots.open_study("run/case", storage, slot_count=2, fingerprint=FINGERPRINT)
    trial = slots.claim(study)
    x = trial.suggest_float("x", 0.0, 1.0)
    storage.set_trial_system_attr(trial._trial_id, slots.OWNER_ATTR, {"host": slots.HOST, "pid": _dead_pid()})
    slots.fail_dead(study)
    states = {t.number: t.state for t in study.get_trials()}
    assert states == {0: TrialState.FAIL, 1: TrialState.WAITING, 2: TrialState.WAITING}
    retried = slots.claim(study)
    assert slots.trial_slot(retried) == 0  # the first waiting slot in slot order is the retry of slot 0
    assert retried.suggest_float("x", 0.0, 1.0) == x


def test_a_live_process_trial_is_left_alone(storage) -> None:
    study = slots.open_study("run/case", storage, slot_count=1, fingerprint=FINGERPRINT)
    slots.claim(study)
    slots.fail_dead(study)
    assert [t.state for t in study.get_trials()] == [TrialState.RUNNING]


def test_a_slot_that_keeps_failing_is_lost_after_the_retries(storage) -> None:
    study = slots.open_study("run/case", storage, slot_count=1, fingerprint=FINGERPRINT)
    for _ in range(slots.MAX_RETRY + 1):
        slots.fail(study, slots.claim(study), ValueError("the learner broke"))
    assert slots.claim(study) is None
    assert slots.counts(study)["lost"] == 1
    assert slots.lost_error(study) == (
        "trial slot 0 of study 'run/case' failed 4 times (last: ValueError: the learner broke), so the case cannot "
        "finish; fix the cause and run again with a new --marl-run name"
    )


def test_each_retraining_slot_runs_once_and_every_process_gets_every_result(storage) -> None:
    calls = []

    def work(slot: int) -> dict:
        calls.append(slot)
        return {"reward": 1.5 + slot}

    first = slots.each_slot("run/case:final", storage, slot_count=3, fingerprint=FINGERPRINT, work=work)
    assert first == [({"reward": 1.5}, True), ({"reward": 2.5}, True), ({"reward": 3.5}, True)]
    again = slots.each_slot("run/case:final", storage, slot_count=3, fingerprint=FINGERPRINT, work=work)
    assert again == [({"reward": 1.5}, False), ({"reward": 2.5}, False), ({"reward": 3.5}, False)]
    assert calls == [0, 1, 2]


def test_a_retraining_slot_that_raised_is_retried_by_the_next_process(storage) -> None:
    def broken(slot: int) -> dict:
        if slot == 1:
            raise RuntimeError("interrupted")
        return {"slot": slot}

    with pytest.raises(RuntimeError):
        slots.each_slot("run/case:final", storage, slot_count=2, fingerprint=FINGERPRINT, work=broken)
    results = slots.each_slot(
        "run/case:final",
        storage,
        slot_count=2,
        fingerprint=FINGERPRINT,
        work=lambda slot: {"slot": slot, "again": True},
    )
    assert results == [({"slot": 0}, False), ({"slot": 1, "again": True}, True)]


def test_storage_urls_and_errors_are_shown_in_one_line_without_the_password() -> None:
    assert shell.redacted("postgresql://marl:secret@db:5432/runs") == "postgresql://marl:***@db:5432/runs"
    assert shell.redacted("postgresql://marl@db/runs") == "postgresql://marl@db/runs"
    error = Exception(
        '(psycopg2.OperationalError) connection to server at "db", port 5432 failed: FATAL:  password '
        'authentication failed for user "marl"\n\n(Background on this error at: https://sqlalche.me/e/21/e3q8)'
    )
    assert shell.first_line(error) == (
        'connection to server at "db", port 5432 failed: password authentication failed for user "marl"'
    )


def test_a_postgresql_url_without_a_driver_names_an_installed_one(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    from sqlalchemy.dialects import postgresql

    installed = {"psycopg2"}
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: object() if name in installed else None)
    monkeypatch.setattr(postgresql.dialect, "driver", "psycopg")  # SQLAlchemy 2.1's default, not installed here
    assert storage_url("postgresql://u:p@h:5/db") == "postgresql+psycopg2://u:p@h:5/db"
    installed.add("psycopg")
    assert storage_url("postgres://u@h/db") == "postgresql+psycopg://u@h/db"  # the default first
    assert storage_url("postgresql+psycopg2://u@h/db") == "postgresql+psycopg2://u@h/db"  # named: kept
    assert storage_url("sqlite:///x.db") == "sqlite:///x.db"
    installed.clear()
    with pytest.raises(ValueError, match=r"no PostgreSQL driver is installed .*pytest-marl\[postgres\]"):
        storage_url("postgresql://u@h/db")
