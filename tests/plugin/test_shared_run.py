"""Several pytest processes sharing one case's HPO through a real PostgreSQL server (``--marl-storage``,
``--marl-run``): trials drawn by whichever process is free, each slot once; a killed process's trial retried; an
interrupted run resumed; a wrong password and a server that goes away, each in one line.

The server is the distribution's own (``pytest_marl.testing.postgres``); without its binaries these tests skip,
unless ``PYTEST_MARL_REQUIRE_POSTGRES=1`` (CI sets it) makes that a failure. The learner is a test double that
sleeps through its training, so a trial lasts a known time; everything else is the real suite.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from pytest_marl.run.hpo import slots
from pytest_marl.run.hpo.storage import storage_url
from pytest_marl.testing import postgres

pytestmark = pytest.mark.slow

CASE = "sar-v0-sleepy-random"
TRIALS = 6
PROJECT = {
    "pyproject.toml": f"""
[tool.pytest_marl]
scenarios = ["sar-v0"]

[tool.pytest_marl.budgets.tiny]
trials = {TRIALS}
steps_per_trial = 1000
trial_eval_episodes = 10
checkpoint_eval_episodes = 10
eval_episodes = 40
checkpoints = 1
retrain_seeds = 2
""",
    "sleepy.py": '''
import os
import time

from pytest_marl.spec import AlgorithmSpec
from pytest_marl_algorithms.random_policy import RandomAlgorithm


class Sleepy(RandomAlgorithm):
    """The random policy, after sleeping through its "training" (SLEEPY_SECONDS): a trial of known length."""

    @staticmethod
    def suggest(trial):
        return {"x": trial.suggest_float("x", 0.0, 1.0)}

    def train(self, run):
        time.sleep(float(os.environ.get("SLEEPY_SECONDS", "1")))


SPEC = AlgorithmSpec(name="sleepy", factory="sleepy:Sleepy", description="sleeps, then acts at random")
''',
    "conftest.py": """
def pytest_marl_register_algorithms(config):
    from sleepy import SPEC
    return [SPEC]
""",
}


@pytest.fixture(scope="module")
def server():
    try:
        postgres.find_binaries()
        storage_url("postgresql://probe")  # a driver is installed (ValueError when none is)
    except (FileNotFoundError, ValueError) as exc:
        if os.environ.get("PYTEST_MARL_REQUIRE_POSTGRES") == "1":
            raise
        pytest.skip(f"no PostgreSQL here: {exc}")
    with postgres.local_server() as url:
        yield url


@pytest.fixture
def project(tmp_path: Path) -> Path:
    for name, text in PROJECT.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def start(project: Path, url: str | None, run: str, seconds: float = 1.0, *extra: str) -> subprocess.Popen:
    storage = ["--marl-storage", url] if url else []
    command = [
        sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--marl-suite", "--marl-budget", "tiny",
        "--marl-algorithms", "sleepy", "--marl-hpo", "random", *storage, "--marl-run", run,
        "--marl-output=runs", "--marl-replay-episodes", "0", "--marl-heartbeat", "1", "--marl-progress", "on", *extra,
    ]  # fmt: skip
    path = os.pathsep.join(filter(None, [str(project), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "SLEEPY_SECONDS": str(seconds), "PYTHONPATH": path}
    return subprocess.Popen(
        command,
        cwd=project,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        # a shell without job control starts background jobs with SIGINT ignored, and a child inherits that: Python
        # then installs no KeyboardInterrupt handler and the Ctrl-C test's signal does nothing (seen when CI itself
        # ran in the background); give each process the default, as a terminal would
        preexec_fn=_default_sigint,
    )


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def finish(process: subprocess.Popen, timeout: float = 240) -> str:
    output, _ = process.communicate(timeout=timeout)
    return output


def row(output: str) -> str:
    """The case's row of the results table."""
    match = re.search(rf"^{CASE}\s{{2,}}(.*)$", output, re.MULTILINE)
    assert match, output[-3000:]
    return match.group(1).strip()


def study(url: str, run: str, suffix: str = "") -> optuna.Study:
    return optuna.load_study(study_name=f"{run}/{CASE}{suffix}", storage=url)


def wait_for(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.3)


def owners(trials: list[optuna.trial.FrozenTrial]) -> set[int]:
    return {t.system_attrs[slots.OWNER_ATTR]["pid"] for t in trials}


# Three processes, not also two: three share the slots in every way two do (and the joined logs count them), in
# about the same 25 s; a run of two is what test_a_killed_process_trial_is_retried_by_a_live_one starts.
@pytest.mark.parametrize("processes", [3])
def test_processes_share_one_case_each_slot_once_and_agree_on_the_result(server, project, processes) -> None:
    run = f"share{processes}"
    started = [start(project, server, run, seconds=2.0) for _ in range(processes)]
    outputs = [finish(p) for p in started]
    for process, output in zip(started, outputs, strict=True):
        assert process.returncode == 0, output[-3000:]
    hpo = study(server, run)
    trials = hpo.get_trials()
    assert sorted(t.number for t in trials) == list(range(TRIALS))  # each slot once, no extra trial
    assert all(t.state == TrialState.COMPLETE for t in trials)
    assert len(owners(trials)) >= 2, "the trials were not shared"
    final = study(server, run, ":final").get_trials()
    assert [t.state for t in final] == [TrialState.COMPLETE] * 2  # each re-training seed ran once
    assert len({row(output) for output in outputs}) == 1  # every terminal shows the same result
    logs = project / "runs" / run / "logs"
    assert (logs / f"{CASE}.mcap").exists() and len(list((logs / "joined").glob("*.mcap"))) == processes - 1
    assert any(re.search(rf"trial \d/{TRIALS} .*, \d running", output) for output in outputs)  # counts all processes


def test_a_killed_process_trial_is_retried_by_a_live_one(server, project) -> None:
    run = "killed"
    victim = start(project, server, run, seconds=30.0)
    wait_for(lambda: _running(server, run))
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    survivor = start(project, server, run, seconds=0.5)
    output = finish(survivor)
    assert survivor.returncode == 0, output[-3000:]
    trials = study(server, run).get_trials()
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert len(failed) == 1 and owners(failed) == {victim.pid}
    retries = [t for t in trials if t.system_attrs.get("retry_history")]
    assert [slots.slot_of(t) for t in retries] == [failed[0].number]
    assert retries[0].state == TrialState.COMPLETE and retries[0].params == failed[0].params
    assert sorted({slots.slot_of(t) for t in trials if t.state == TrialState.COMPLETE}) == list(range(TRIALS))
    assert CASE in output and "passed" in output


def test_an_interrupted_run_resumes_the_missing_trials(server, project) -> None:
    run = "resumed"
    first = start(project, server, run, seconds=1.5)
    wait_for(lambda: len(study_or_none(server, run, TrialState.COMPLETE)) >= 2)
    first.send_signal(signal.SIGINT)  # Ctrl-C
    finish(first)
    done_before = {t.number for t in study_or_none(server, run, TrialState.COMPLETE)}
    second = start(project, server, run, seconds=0.2)
    output = finish(second)
    assert second.returncode == 0, output[-3000:]
    trials = study(server, run).get_trials()
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert sorted(slots.slot_of(t) for t in complete) == list(range(TRIALS))
    assert owners([t for t in complete if t.number in done_before]) == {first.pid}  # kept, not run again
    assert owners([t for t in complete if t.number not in done_before]) == {second.pid}


def test_a_wrong_password_is_one_line(project) -> None:
    try:
        postgres.find_binaries()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    with postgres.local_server(password="right") as url:
        process = start(project, url.replace(":right@", ":wrong@"), "password")
        output = finish(process)
    assert process.returncode == 4  # a usage error: no case ran
    errors = [line for line in output.splitlines() if line.startswith("ERROR:")]
    expected = (
        f"ERROR: --marl-storage {url.replace(':right@', ':***@')}: cannot use it as an Optuna storage (connection to "
        f'server at "127.0.0.1", port {url.rsplit(":", 1)[1].split("/")[0]} failed: password authentication failed '
        'for user "marl"); give the URL of a database this user can reach, such as '
        "postgresql://user:password@host/database (pip install 'pytest-marl[postgres]') or sqlite:///file.db"
    )
    # psycopg 3 (the postgres extra) puts "connection failed: " before the server's words; psycopg2 does not
    assert [line.replace("(connection failed: connection", "(connection") for line in errors] == [expected], output
    assert "wrong" not in output


def test_a_database_that_goes_away_mid_run_is_one_line_and_the_study_survives_to_resume(project) -> None:
    try:
        postgres.find_binaries()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    with postgres.local_server() as url:
        # a database away for longer than the case waits (5 s here; 40 s by default: docs/how-to/shared-runs)
        process = start(project, url, "gone", 4.0, "--marl-storage-outage", "5")
        wait_for(lambda: _running(url, "gone"))
        postgres.stop(url)
        stopped = time.monotonic()
        output = finish(process)
        assert time.monotonic() - stopped >= 5
        postgres.start(url)  # the database is back: the same command resumes the same study
        again = start(project, url, "gone", seconds=0.2)
        resumed = finish(again)
        assert again.returncode == 0, resumed[-3000:]
        complete = study(url, "gone").get_trials(states=(TrialState.COMPLETE,))
        assert sorted({slots.slot_of(t) for t in complete}) == list(range(TRIALS))
    assert process.returncode == 1
    failure = [line for line in output.splitlines() if line.startswith(f"{CASE}: the Optuna storage")]
    assert len(failure) == 1, output[-3000:]  # the case's whole failure report is this one line
    assert "stopped answering during this case (" in failure[0] and "connection" in failure[0], failure[0]
    assert "run the same command with --marl-run gone to resume" in failure[0]
    assert "the Optuna storage stopped answering (" in output and "retrying for up to 5 s" in output
    assert "Traceback" not in output


def test_a_database_restart_mid_trial_is_ridden_through_with_the_result_of_an_uninterrupted_run(server, project):
    """The server stopped for 10 s while a trial runs, then started again: the storage's calls wait for it
    (``ReconnectingRDBStorage``), the terminal says so twice, and the case ends as an uninterrupted run of it does:
    the same trials, the same re-trained result."""
    calm = start(project, server, "calm", seconds=3.0)
    calm_output = finish(calm)
    assert calm.returncode == 0, calm_output[-3000:]
    process = start(project, server, "restart", seconds=3.0)
    wait_for(lambda: _running(server, "restart"))
    postgres.stop(server)
    time.sleep(10)
    postgres.start(server)
    output = finish(process)
    assert process.returncode == 0, output[-3000:]
    assert re.search(r"the Optuna storage stopped answering \(\w+ in \w+\): retrying for up to 40 s", output), output
    assert re.search(r"the Optuna storage answers again, after \d+ s", output), output
    assert row(output) == row(calm_output)

    def values(run: str, suffix: str = "") -> dict[int, object]:
        trials = study(server, run, suffix).get_trials(states=(TrialState.COMPLETE,))
        return {slots.slot_of(t): (t.value, t.user_attrs.get(slots.RESULT_ATTR)) for t in trials}

    assert values("restart") == values("calm") and len(values("calm")) == TRIALS
    assert values("restart", ":final") == values("calm", ":final")


def study_or_none(url: str, run: str, state: TrialState) -> list[optuna.trial.FrozenTrial]:
    try:
        return study(url, run).get_trials(states=(state,))
    except KeyError:
        return []


def _running(url: str, run: str) -> bool:
    return bool(study_or_none(url, run, TrialState.RUNNING))
