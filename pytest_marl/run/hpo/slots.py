"""One case's HPO shared by every process that runs it, through its Optuna storage alone (no scheduler of ours).

Optuna's documented way to spread a study is the same command on many machines and one study in one database; this
module adds what a *case* needs on top of it, using Optuna's own primitives:

- **Slots.** The process that creates a case's study (creation is atomic in the storage: the others get
  ``DuplicatedStudyError`` and load it) enqueues the budget's trials as WAITING trials numbered ``0..n-1``, the
  *slots*, then marks the study ready. A process claims a slot with the storage's atomic WAITING -> RUNNING change
  (as ``Study.ask`` pops an enqueued trial), so each slot runs once, and stops claiming when none is left: the trial
  count is the budget's whatever the number of processes.
- **Faults.** A running slot is kept alive by a heartbeat (an RDB storage: Optuna's ``record_heartbeat``; the
  journal file has none, so there a slot records its host and pid instead). A slot whose process died (heartbeat
  older than its grace period, or a pid gone from this host) is failed by the next process that looks
  (``optuna.storages.fail_stale_trials``) and re-enqueued with its parameters by Optuna's
  ``RetryHeartbeatStaleTrialCallback``, up to ``MAX_RETRY`` times. A retried trial keeps its slot number
  (``slot_of``), so its seeds are the ones the dead attempt had.
- **Resume.** A second run with the same ``--marl-run`` name loads the studies: finished slots stay finished, the
  missing ones run, and a finished case's result is read back instead of recomputed.
- **The re-training, once per seed.** When every slot has finished, the best trial is re-trained on each of the budget's
  fresh seeds and evaluated: each seed is a slot of the case's re-training study (``<study>:final``, same mechanics, so
  seeds run in parallel and one whose process dies is retried elsewhere). Each seed's result is stored on its trial
  as JSON, and every process waits for all of them and reports the same numbers.
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import optuna
from optuna.trial import FrozenTrial, TrialState

MAX_RETRY = 3
"""Times a slot is re-enqueued after its process died or it raised; then the case fails with the slot's error."""
READY_ATTR = "pytest_marl.slots"
"""Study user attribute the creator sets once every slot is enqueued: the slot count and what the study is for."""
RESULT_ATTR = "pytest_marl.result"
"""User attribute of a re-training slot's trial: the case's result as JSON."""
OWNER_ATTR = "pytest_marl.owner"
"""System attribute of a claimed trial: the process running it (``host``, ``pid``)."""
ERROR_ATTR = "pytest_marl.error"
POLL_SECONDS = 2.0
"""How often a process with nothing to claim looks again (for retried slots, or the re-training's results)."""
READY_TIMEOUT = 30.0
"""How long a process waits for a study's creator (on another host) to enqueue its slots before it finishes the
enqueueing itself; a creator on this host whose pid is gone is not waited for."""
CREATOR_ATTR = "pytest_marl.creator"
"""Study user attribute: the process that created the study (``host``, ``pid``)."""

HOST = socket.gethostname()
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)
Progress = Callable[[str], None]
T = TypeVar("T")


class StudyMismatch(Exception):
    """A study of this run name exists but was made for something else (another budget or seed)."""

    sentence = True
    """Shown alone as the case's failure (``pytest_marl.plugin.items``)."""


class SlotFailed(Exception):
    """A slot failed more than ``MAX_RETRY`` times; the case cannot finish."""

    sentence = True


def owner() -> dict[str, Any]:
    return {"host": HOST, "pid": os.getpid()}


def owner_text(attrs: dict[str, Any] | None) -> str:
    return f"{attrs['host']}:{attrs['pid']}" if attrs else "another process"


def slot_of(trial: FrozenTrial) -> int:
    """The slot a trial fills: its own number, or for a retry the number of the first attempt (Optuna's
    ``RetryHeartbeatStaleTrialCallback`` keeps the chain in ``retry_history``)."""
    history = trial.system_attrs.get("retry_history")
    return int(history[0]) if history else trial.number


def trial_slot(trial: optuna.Trial) -> int:
    """The slot of a trial this process claimed."""
    return slot_of(trial._cached_frozen_trial)


def retry(study: optuna.Study, trial: FrozenTrial) -> None:
    """Re-enqueue a failed trial with its parameters (Optuna's callback; it stops after ``MAX_RETRY``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        callback = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
    callback(study, trial)


def heartbeat_seconds(storage: optuna.storages.BaseStorage) -> int | None:
    if isinstance(storage, optuna.storages.RDBStorage):
        return storage.get_heartbeat_interval()
    return None


# --------------------------------------------------------------------------- opening


def open_study(
    study_name: str,
    storage: optuna.storages.BaseStorage,
    *,
    slot_count: int,
    fingerprint: dict[str, Any],
    sampler: optuna.samplers.BaseSampler | None = None,
    pruner: optuna.pruners.BasePruner | None = None,
) -> optuna.Study:
    """Create the study with ``slot_count`` enqueued trials, or load it if another process (or an earlier run of the
    same name) did; ``fingerprint`` (budget, seed) must match the one it was created with."""
    try:
        study = optuna.create_study(
            study_name=study_name, storage=storage, sampler=sampler, pruner=pruner, direction="maximize"
        )
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler, pruner=pruner)
    else:
        study.set_user_attr(CREATOR_ATTR, owner())
        _enqueue(study, slot_count, fingerprint)
    deadline = time.monotonic() + READY_TIMEOUT
    while (ready := study.user_attrs.get(READY_ATTR)) is None:
        creator = study.user_attrs.get(CREATOR_ATTR)
        gone = creator is not None and creator["host"] == HOST and not _alive(int(creator["pid"]))
        if gone or time.monotonic() > deadline:
            # its creator stopped before it enqueued every slot (killed, a full disk): finish what it began
            _enqueue(study, slot_count, fingerprint)
        else:
            time.sleep(0.2)
    wanted = {"slots": slot_count, **fingerprint}
    differs = [
        f"{key} {ready.get(key)!r} there, {value!r} here" for key, value in wanted.items() if ready.get(key) != value
    ]
    if differs:
        raise StudyMismatch(
            f"the study {study_name!r} was made for another run ({'; '.join(differs)}); resume it with the same "
            "budget and seed, or choose another --marl-run name"
        )
    return study


def _enqueue(study: optuna.Study, slots: int, fingerprint: dict[str, Any]) -> None:
    """Enqueue the slots the study lacks, then mark it ready (by its creator; or by a process that found the creator
    gone before it finished)."""
    present = {t.user_attrs.get("slot", t.number) for t in study.get_trials(deepcopy=False)}
    for slot in range(slots):
        if slot not in present:
            study.enqueue_trial({}, user_attrs={"slot": slot})
    study.set_user_attr(READY_ATTR, {"slots": slots, **fingerprint})


# --------------------------------------------------------------------------- slots


def claim(study: optuna.Study) -> optuna.Trial | None:
    """Take one WAITING slot (atomically: another process that tries the same one gets False and moves on)."""
    storage = study._storage
    for frozen in sorted(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)), key=slot_of):
        try:
            if not storage.set_trial_state_values(frozen._trial_id, state=TrialState.RUNNING):
                continue
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
        storage.set_trial_system_attr(frozen._trial_id, OWNER_ATTR, owner())
        return optuna.Trial(study, frozen._trial_id)
    return None


def fail_dead(study: optuna.Study) -> None:
    """Fail (and re-enqueue) the running trials whose process is gone: stale heartbeats on an RDB storage, pids
    no longer alive on this host on a storage without heartbeats."""
    storage = study._storage
    if heartbeat_seconds(storage):
        optuna.storages.fail_stale_trials(study)  # the storage's stale-trial callback (retry) re-enqueues
        return
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        who = trial.system_attrs.get(OWNER_ATTR)
        if not who or who["host"] != HOST or _alive(int(who["pid"])):
            continue
        try:
            failed = storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
        if failed:
            retry(study, storage.get_trial(trial._trial_id))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def heartbeat(study: optuna.Study, trial: optuna.Trial) -> Iterator[None]:
    """Record the trial's heartbeat every interval while the block runs (only where the storage has heartbeats)."""
    storage = study._storage
    interval = heartbeat_seconds(storage)
    if not interval:
        yield
        return
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(interval):
            try:
                storage.record_heartbeat(trial._trial_id)
            except Exception:  # the database went away: the trial's own next write says so, in one line
                return

    storage.record_heartbeat(trial._trial_id)
    thread = threading.Thread(target=beat, name=f"pytest-marl-heartbeat-{trial.number}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def fail(study: optuna.Study, trial: optuna.Trial, error: BaseException) -> None:
    """Mark a trial this process was running as failed and re-enqueue it (an interruption or the learner's error:
    another attempt, by whichever process is free, up to ``MAX_RETRY``)."""
    with contextlib.suppress(Exception):  # a storage that is gone cannot be told; its heartbeat goes stale instead
        study._storage.set_trial_user_attr(trial._trial_id, ERROR_ATTR, f"{type(error).__name__}: {error}"[:500])
        frozen = study.tell(trial, state=TrialState.FAIL)
        retry(study, frozen)


def counts(study: optuna.Study) -> dict[str, int]:
    """Slots finished, running (anywhere), waiting; and slots lost (failed with no attempt left)."""
    trials = study.get_trials(deepcopy=False)
    by_state: dict[TrialState, set[int]] = {}
    for trial in trials:
        by_state.setdefault(trial.state, set()).add(slot_of(trial))
    finished = by_state.get(TrialState.COMPLETE, set()) | by_state.get(TrialState.PRUNED, set())
    pending = by_state.get(TrialState.RUNNING, set()) | by_state.get(TrialState.WAITING, set())
    lost = by_state.get(TrialState.FAIL, set()) - finished - pending
    return {
        "finished": len(finished),
        "running": len(by_state.get(TrialState.RUNNING, set())),
        "waiting": len(by_state.get(TrialState.WAITING, set())),
        "lost": len(lost),
    }


def lost_error(study: optuna.Study) -> str:
    """One sentence on the slots that failed more than MAX_RETRY times, with the last error of one."""
    trials = study.get_trials(deepcopy=False)
    done = {slot_of(t) for t in trials if t.state in FINISHED or t.state in (TrialState.RUNNING, TrialState.WAITING)}
    failed = [t for t in trials if t.state == TrialState.FAIL and slot_of(t) not in done]
    slots = sorted({slot_of(t) for t in failed})
    last = max(failed, key=lambda t: t.number)
    error = last.user_attrs.get(ERROR_ATTR) or f"its process ({owner_text(last.system_attrs.get(OWNER_ATTR))}) died"
    return (
        f"trial slot{'s' if len(slots) > 1 else ''} {', '.join(map(str, slots))} of study {study.study_name!r} failed "
        f"{MAX_RETRY + 1} times (last: {error}), so the case cannot finish; fix the cause and run again with a new "
        "--marl-run name"
    )


def run_slots(
    study: optuna.Study,
    work: Callable[[optuna.Trial], T],
    *,
    waiting_line: Callable[[dict[str, int]], str],
    done: Callable[[T], None] | None = None,
    progress: Progress | None = None,
) -> set[int]:
    """THE slot loop, for a case's HPO study and its re-training alike: claim a free slot of ``study``, run
    ``work(trial)`` under its heartbeat (``work`` tells the trial its outcome), then ``done(what work returned)``; with
    nothing left to claim, wait for the slots running elsewhere (retrying any whose process died), showing
    ``waiting_line(counts)`` when it changes. Returns the slots this process ran; raises ``SlotFailed`` when a slot
    failed more than ``MAX_RETRY`` times, and re-raises what ``work`` raised after failing its trial."""
    mine: set[int] = set()
    shown = ""
    while True:
        fail_dead(study)
        trial = claim(study)
        if trial is None:
            now = counts(study)
            if now["running"] == 0 and now["waiting"] == 0:
                break
            line = waiting_line(now)
            if progress is not None and line != shown:
                progress(line)
            shown = line
            time.sleep(POLL_SECONDS)
            continue
        slot = trial_slot(trial)
        try:
            with heartbeat(study, trial):
                outcome = work(trial)
        except BaseException as exc:
            fail(study, trial, exc)
            raise
        mine.add(slot)
        if done is not None:
            done(outcome)
    if counts(study)["lost"]:
        raise SlotFailed(lost_error(study))
    return mine


# --------------------------------------------------------------------------- the re-training


def each_slot(
    study_name: str,
    storage: optuna.storages.BaseStorage,
    *,
    slot_count: int,
    fingerprint: dict[str, Any],
    work: Callable[[int], dict[str, Any]],
    progress: Progress | None = None,
) -> list[tuple[dict[str, Any], bool]]:
    """Run ``work(slot)`` for each of ``slot_count`` slots, each in exactly one of the processes sharing ``storage``
    (again elsewhere if that process dies), and return every slot's JSON result to all of them, in slot order, each
    with whether this process ran it. A process works on free slots, then waits for the ones running elsewhere."""
    study = open_study(study_name, storage, slot_count=slot_count, fingerprint=fingerprint)

    def run(trial: optuna.Trial) -> None:
        storage.set_trial_user_attr(trial._trial_id, RESULT_ATTR, work(trial_slot(trial)))
        study.tell(trial, 0.0)

    def waiting_line(now: dict[str, int]) -> str:
        running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        who = ", ".join(sorted({owner_text(t.system_attrs.get(OWNER_ATTR)) for t in running})) or "another process"
        return f"waiting for {who} ({now['finished']}/{slot_count} done)"

    mine = run_slots(study, run, waiting_line=waiting_line, progress=progress)
    results = {slot_of(t): t.user_attrs[RESULT_ATTR] for t in study.get_trials(states=(TrialState.COMPLETE,))}
    return [(results[slot], slot in mine) for slot in range(slot_count)]
