"""``--marl-logger``: each case's checkpoint evaluations, HPO trials and result through torchrl's loggers, one run per
case and training run, from the same messages as the MCAP log; bad names and missing packages are one sentence."""

from __future__ import annotations

import csv
import importlib.util
import os
import socket
from pathlib import Path

import pytest
import torchrl.record.loggers  # noqa: F401  before any pytester run, which unloads what it imported (see below)

from pytest_marl.core import topics
from pytest_marl.logs import read_log
from pytest_marl.run.loggers import CaseLoggers, check_loggers, parse_loggers


def scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar a torchrl ``CSVLogger`` run wrote: name -> [(step, value)]."""
    found = {}
    for path in sorted((folder / "scalars").rglob("*.csv")):
        name = path.relative_to(folder / "scalars").with_suffix("").as_posix()
        with path.open() as stream:
            found[name] = [(int(step), float(value)) for step, value in csv.reader(stream)]
    return found


def test_checkpoints_trials_and_the_result_go_to_one_run_each(tmp_path) -> None:
    loggers = CaseLoggers(["csv"], tmp_path, "sar-v0-ppo-basha")
    loggers.describe({"case": "sar-v0-ppo-basha", "seed": 7})
    for at, length in ((1000, 66.5), (2000, 64.0)):
        loggers.record(topics.PROGRESS, {"phase": "hpo", "trial": 1, "at": at, "mean_episode_length": length})
    loggers.record(topics.PROGRESS, {"phase": "retrain", "retrain": 0, "at": 2000, "mean_episode_length": 63.5})
    loggers.record(
        topics.TRIAL,
        {
            "number": 1,
            "state": "complete",
            "value": 4.25,
            "hyperparameters": {"learning_rate": 3e-3, "hidden_sizes": [128, 128]},
            "summary": {"mean_episode_length": 64.0, "pruned": False},
        },
    )
    loggers.record(topics.SUMMARY, {"case": "sar-v0-ppo-basha", "mean_episode_length": 63.5, "verdict": "passed"})
    loggers.record(topics.EPISODE, {"episode": 0, "length": 70})  # not a logger's: the MCAP log keeps episodes
    loggers.close()
    root = tmp_path / "csv" / "sar-v0-ppo-basha"
    assert sorted(p.name for p in root.iterdir()) == ["case", "retrain-0", "trial-1"]
    trial = scalars(root / "trial-1")
    assert trial["eval/mean_episode_length"] == [(1000, 66.5), (2000, 64.0)]
    assert trial["trial/objective"] == [(1, 4.25)] and trial["trial/mean_episode_length"] == [(1, 64.0)]
    assert "trial/pruned" not in trial  # booleans are not scalars
    assert scalars(root / "retrain-0") == {"eval/mean_episode_length": [(2000, 63.5)]}
    assert scalars(root / "case") == {"case/mean_episode_length": [(0, 63.5)]}
    (text,) = (root / "trial-1" / "texts").glob("hparams*.txt")  # torchrl's CSVLogger numbers its text files
    hparams = text.read_text()
    assert "learning_rate: 0.003" in hparams and "hidden_sizes: [128, 128]" in hparams and "state: complete" in hparams
    (text,) = (root / "case" / "texts").glob("hparams*.txt")
    assert "seed: 7" in text.read_text()


def test_no_logger_named_writes_nothing(tmp_path) -> None:
    loggers = CaseLoggers([], tmp_path, "sar-v0-random")
    loggers.describe({"case": "sar-v0-random"})
    loggers.record(topics.SUMMARY, {"mean_episode_length": 66.0})
    loggers.close()
    assert list(tmp_path.iterdir()) == []


def test_names_are_read_repeated_or_comma_separated_each_once() -> None:
    assert parse_loggers(["csv,TensorBoard", "csv", " wandb "]) == ("csv", "tensorboard", "wandb")
    assert parse_loggers(None) == ()


def test_an_unknown_name_and_a_missing_package_are_one_sentence_each(monkeypatch) -> None:
    with pytest.raises(ValueError, match=r"^--marl-logger 'tensorbored' is not a logger; choose from csv, tensorboard"):
        check_loggers(["csv", "tensorbored"])
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mlflow" else real(name, *a))
    with pytest.raises(ValueError) as missing:
        check_loggers(["mlflow"])
    assert str(missing.value) == (
        "--marl-logger mlflow needs the mlflow package, which is not installed: pip install 'pytest-marl[mlflow]'"
    )
    check_loggers(["csv"])  # needs nothing beyond the suite's own packages


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="the tensorboard extra is not installed")
def test_tensorboard_gets_the_same_curves(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    loggers = CaseLoggers(["tensorboard"], tmp_path, "sar-v0-ppo-basha")
    for at, length in ((1000, 66.5), (2000, 64.0)):
        loggers.record(topics.PROGRESS, {"phase": "retrain", "retrain": 2, "at": at, "mean_episode_length": length})
    loggers.close()
    events = EventAccumulator(str(tmp_path / "tensorboard" / "sar-v0-ppo-basha" / "retrain-2")).Reload()
    points = [(e.step, e.value) for e in events.Scalars("eval/mean_episode_length")]
    assert points == [(1000, 66.5), (2000, 64.0)]


TINY_BUDGET = """
[tool.pytest_marl.budgets.tiny]
trials = 2
steps_per_trial = 1024
checkpoints = 2
trial_eval_episodes = 10
checkpoint_eval_episodes = 5
eval_episodes = 10
retrain_seeds = 2
hpo_methods = ["random"]
scenario_params = { sar-v0 = { grid_width = 5, grid_height = 5, episode_length = 15 } }
hyperparameters = { ppo = { num_envs = 8, rollout_steps = 16, epochs = 1, minibatches = 1, hidden_sizes = [16] } }
"""


@pytest.mark.slow(seconds=30)
def test_a_case_writes_its_runs_under_the_run_folder_and_the_numbers_match_its_log(pytester: pytest.Pytester) -> None:
    """(An in-process pytester run unloads the modules it imported; torchrl's loggers, imported again afterwards,
    would register torch's inductor test operators twice: hence the import at the top of this file.)"""
    pytester.makepyprojecttoml(TINY_BUDGET)
    args = [
        "--marl-suite",
        "--marl-algorithms",
        "ppo",
        "--marl-budget",
        "tiny",
        "--marl-run",
        "logged",
        "-p",
        "no:randomly",
    ]
    result = pytester.runpytest(*args, "--marl-logger", "csv")
    result.assert_outcomes(passed=1)
    case = "sar-v0-ppo-random"
    # a named run (--marl-run) may be shared or resumed by other processes: each writes under a folder of its own
    (process,) = (pytester.path / "marl-runs" / "logged" / "csv").iterdir()
    assert process.name == f"{socket.gethostname()}-{os.getpid()}"  # pytester's run is this process
    root = process / case
    assert sorted(p.name for p in root.iterdir()) == ["case", "retrain-0", "retrain-1", "trial-0", "trial-1"]
    log = read_log(pytester.path / "marl-runs" / "logged" / "logs" / f"{case}.mcap")
    (summary,) = log.topic(topics.SUMMARY)
    assert scalars(root / "case")["case/mean_episode_length"] == [(0, summary["mean_episode_length"])]
    for trial in log.topic(topics.TRIAL):
        assert scalars(root / f"trial-{trial['number']}")["trial/objective"] == [(trial["number"], trial["value"])]
    for phase, key, index in (("hpo", "trial", 1), ("retrain", "retrain", 1)):
        curve = [
            (m["at"], m["mean_episode_length"])
            for m in log.topic(topics.PROGRESS)
            if m["phase"] == phase and m.get(key) == index
        ]
        folder = root / (f"trial-{index}" if phase == "hpo" else f"retrain-{index}")
        assert curve and scalars(folder)["eval/mean_episode_length"] == curve
    for index in (0, 1):  # each training run's final evaluation, the gate's unit
        lengths = [e["length"] for e in log.topic(topics.EPISODE) if e["retrain"] == index]
        (point,) = scalars(root / f"retrain-{index}")["final/mean_episode_length"]
        assert point == (0, pytest.approx(sum(lengths) / len(lengths)))
    (drawn,) = [t["hyperparameters"] for t in log.topic(topics.TRIAL) if t["number"] == 1]
    (text,) = (root / "trial-1" / "texts").glob("hparams*.txt")
    assert f"learning_rate: {drawn['learning_rate']}" in text.read_text()


def test_a_bad_logger_name_is_a_usage_error(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("--marl-suite", "--collect-only", "--marl-logger", "csv,tensorbored")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--marl-logger 'tensorbored' is not a logger; choose from csv, tensorboard*"])


def two_trials_and_a_result(loggers: CaseLoggers) -> None:
    loggers.describe({"case": "sar-v0-ppo-basha", "seed": 7})
    for trial in (0, 1):
        for at, length in ((1000, 66.5 - trial), (2000, 64.0 - trial)):
            loggers.record(topics.PROGRESS, {"phase": "hpo", "trial": trial, "at": at, "mean_episode_length": length})
        loggers.record(topics.TRIAL, {"number": trial, "state": "complete", "value": 4.0, "hyperparameters": {}})
    for seed in (0, 1):  # re-training: checkpoints, then the final episodes, then the summary reopens both runs
        loggers.record(topics.PROGRESS, {"phase": "retrain", "retrain": seed, "at": 2000, "mean_episode_length": 64.0})
    for seed, length in ((0, 62.0), (1, 64.0)):
        loggers.record(topics.EPISODE, {"episode": seed, "retrain": seed, "length": length, "reward": 1.0})
    loggers.record(topics.SUMMARY, {"mean_episode_length": 63.5})
    loggers.close()


@pytest.mark.skipif(importlib.util.find_spec("mlflow") is None, reason="the mlflow extra is not installed")
def test_mlflow_gets_an_experiment_per_case_with_a_run_per_training_run(tmp_path, monkeypatch) -> None:
    import mlflow

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    two_trials_and_a_result(CaseLoggers(["mlflow"], tmp_path, "sar-v0-ppo-basha"))
    assert mlflow.active_run() is None  # every run ended
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow' / 'sar-v0-ppo-basha' / 'mlflow.db'}")
    (experiment,) = [e for e in client.search_experiments() if e.name == "sar-v0-ppo-basha"]
    found = client.search_runs([experiment.experiment_id])
    runs = {r.data.tags["mlflow.runName"]: r for r in found}
    assert len(found) == len(runs)  # no run name twice
    assert sorted(runs) == ["case", "retrain-0", "retrain-1", "trial-0", "trial-1"]  # each once, though reopened
    assert runs["retrain-0"].data.metrics == {
        "eval/mean_episode_length": 64.0,
        "final/mean_episode_length": 62.0,
        "final/mean_episode_reward": 1.0,
    }
    history = client.get_metric_history(runs["trial-1"].info.run_id, "eval/mean_episode_length")
    assert [(m.step, m.value) for m in history] == [(1000, 65.5), (2000, 63.0)]
    assert runs["case"].data.metrics["case/mean_episode_length"] == 63.5
    assert runs["case"].data.params["seed"] == "7"


@pytest.mark.slow(seconds=20)
@pytest.mark.skipif(importlib.util.find_spec("wandb") is None, reason="the wandb extra is not installed")
def test_wandb_writes_offline_runs_in_the_run_folder_unless_told_otherwise(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    two_trials_and_a_result(CaseLoggers(["wandb"], tmp_path, "sar-v0-ppo-basha"))
    runs = sorted((tmp_path / "wandb" / "sar-v0-ppo-basha" / "wandb").glob("offline-run-*"))
    assert len(runs) == 5, runs  # trial-0, trial-1, retrain-0, retrain-1, case: nothing online, each `wandb sync`-able


def test_in_a_shared_run_each_process_writes_under_a_folder_of_its_own(tmp_path) -> None:
    for process, length in (("host-1", 64.0), ("host-2", 65.0)):
        loggers = CaseLoggers(["csv"], tmp_path, "sar-v0-ppo-basha", process=process)
        loggers.record(topics.SUMMARY, {"mean_episode_length": length})
        loggers.close()
    for process, length in (("host-1", 64.0), ("host-2", 65.0)):
        assert scalars(tmp_path / "csv" / process / "sar-v0-ppo-basha" / "case") == {
            "case/mean_episode_length": [(0, length)]
        }
