"""The evidence a run leaves, driven through pytester as a user meets it: one MCAP log per case, baselines written
on request and compared otherwise, the regression gate (caught sabotage, no alarm on a re-seed, improvements
reported, missing and mismatched baselines reported or, with --marl-strict-baselines, failed), and logs that survive
a real Ctrl-C and a killed xdist worker.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pytest_marl.logs import read_log, salvage

SMOKE = ["--marl-budget=smoke"]  # a learner case with an HPO study (4 trials): ci has none
EPISODES = ["--marl-eval-episodes", "200", *SMOKE]

MINE_MODULE = """
import os
import torch
from pytest_marl_algorithms.sweep import SweepAlgorithm


class HalfRandomVerifier:
    '''A broken heuristic branch: the verifier (UAV_HR) moves at random half of the time.'''

    def __init__(self, policy):
        self.policy = policy
        self.generator = torch.Generator().manual_seed(0)

    def reset(self, num_envs):
        self.policy.reset(num_envs)

    def act(self, observations):
        actions = dict(self.policy.act(observations))
        hr = actions["hr"]
        flip = torch.rand(hr.shape, generator=self.generator) < 0.5
        actions["hr"] = torch.where(flip, torch.randint(0, 4, hr.shape, generator=self.generator), hr)
        return actions


class Mine(SweepAlgorithm):
    def policy(self):
        policy = super().policy()
        return HalfRandomVerifier(policy) if os.environ.get("MINE_SABOTAGE") else policy
"""

MINE_CONFTEST = """
from pytest_marl.spec import AlgorithmSpec

def pytest_marl_register_algorithms(config):
    spec = AlgorithmSpec(name="mine", factory="mine_algo:Mine", description="sweep, or sabotaged", learns=False)
    return [spec]
"""

SLOW_CONFTEST = """
import os
import time
from pytest_marl.spec import AlgorithmSpec
from pytest_marl_algorithms.random_policy import RandomAlgorithm


class SlowLearner(RandomAlgorithm):
    @staticmethod
    def suggest(trial):
        return {"x": trial.suggest_float("x", 0.0, 1.0)}

    def train(self, run):
        time.sleep(float(os.environ.get("SLOW_SECONDS", "0.4")))


def pytest_marl_register_algorithms(config):
    return [AlgorithmSpec(name="slow", factory="conftest:SlowLearner", description="sleeps instead of learning")]
"""


def mine_project(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(mine_algo=MINE_MODULE)
    pytester.makeconftest(MINE_CONFTEST)
    pytester.syspathinsert()


def run_mine(pytester: pytest.Pytester, *args: str) -> pytest.RunResult:
    return pytester.runpytest("--marl-suite", "--marl-algorithms", "mine", *EPISODES, *args)


def test_every_case_leaves_one_complete_log(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest(
        "--marl-suite", "--marl-algorithms", "random,sweep", *EPISODES, "--marl-log-dir", "logs"
    )
    result.assert_outcomes(passed=2)
    logs = sorted((pytester.path / "logs").glob("*"))
    assert [p.name for p in logs] == ["sar-v0-random.mcap", "sar-v0-sweep.mcap"]
    result.stdout.fnmatch_lines(
        [f"case logs (MCAP): {pytester.path / 'logs'}", "paper report: *python* -m pytest_marl report *"]
    )
    log = read_log(logs[1])
    info = log.info()
    assert log.status == "complete"
    assert info["case"] == "sar-v0-sweep" and info["algorithm"] == "sweep" and info["hpo"] is None
    assert info["budget"] == "smoke" and info["eval_episodes"] == 200 and isinstance(info["seed"], int)
    assert info["scenario"] == "sar-v0" and info["scenario_params"] == {}
    assert log.info("provenance")["versions"]["torch"]
    episodes = log.topic("/evaluation/episode")
    assert len(episodes) == 200 and set(episodes[0]["agents"]) == {"lr_0", "hr_0"}
    (summary,) = log.topic("/case/summary")
    assert summary["verdict"] == "passed"
    assert summary["mean_episode_reward"] == pytest.approx(sum(e["reward"] for e in episodes) / 200)
    assert summary["success_rate"] == pytest.approx(sum(e["found"] for e in episodes) / 200)
    steps = log.topic("/replay/episode_0/step")
    assert steps and len(log.topic("/replay/episode_0/grid")) == len(steps)


def test_the_gate_catches_a_sabotaged_algorithm_but_not_a_re_seed(pytester: pytest.Pytester, monkeypatch) -> None:
    mine_project(pytester)
    saved = run_mine(pytester, "--marl-save-baselines")
    saved.assert_outcomes(passed=1)
    path = pytester.path / "baselines" / "sar-v0-mine@smoke.json"
    saved.stdout.fnmatch_lines([f"sar-v0-mine: baseline written to {path}", "wrote 1 baseline(s)*"])
    stored = json.loads(path.read_text())
    assert stored["unit"] == "episode" and len(stored["samples"]["rewards"]) == 200

    reseeded = run_mine(pytester, "--marl-seed", "1", "--marl-strict-baselines")
    reseeded.assert_outcomes(passed=1)
    assert "regressed" not in reseeded.stdout.str()

    monkeypatch.setenv("MINE_SABOTAGE", "1")
    sabotaged = run_mine(pytester, "--marl-seed", "1", "--marl-log-dir", "sabotaged")
    sabotaged.assert_outcomes(failed=1)
    sabotaged.stdout.re_match_lines(
        [
            r"sar-v0-mine: baseline: (success_rate|mean_episode_reward|mean_episode_length) regressed: "
            r"[\d.]+ ± [\d.]+ now vs [\d.]+ ± [\d.]+ in the baseline, over 200 vs 200 episodes, "
            r"worse by [\d.]+ \(one-sided Welch p = [\d.e-]+ for 'worse'; "
            r"a regression needs p < (0.008|0.001) and a difference >= .*\)"  # the lead metric at 0.8 of alpha
        ]
    )
    summary = read_log(pytester.path / "sabotaged" / "sar-v0-mine.mcap").topic("/case/summary")[0]
    assert summary["verdict"] == "failed" and summary["baseline"]["status"] == "regressed"


def test_better_than_the_baseline_is_reported_never_a_failure(pytester: pytest.Pytester, monkeypatch) -> None:
    mine_project(pytester)
    monkeypatch.setenv("MINE_SABOTAGE", "1")
    run_mine(pytester, "--marl-save-baselines").assert_outcomes(passed=1)
    monkeypatch.delenv("MINE_SABOTAGE")
    better = run_mine(pytester)
    better.assert_outcomes(passed=1)
    better.stdout.re_match_lines([r"sar-v0-mine: improved vs sar-v0-mine@smoke.json \(episodes\): .*better by"])
    better.stdout.re_match_lines([r"sar-v0-mine .* improved\s+passed"])


def test_missing_baselines_are_reported_and_strict_mode_fails_them(pytester: pytest.Pytester) -> None:
    args = ["--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", "20"]
    relaxed = pytester.runpytest(*args)
    relaxed.assert_outcomes(passed=1)
    relaxed.stdout.fnmatch_lines(["sar-v0-sweep: no baseline at *sar-v0-sweep@ci.json; record one with*"])
    strict = pytester.runpytest(*args, "--marl-strict-baselines")
    strict.assert_outcomes(failed=1)
    strict.stdout.fnmatch_lines(["sar-v0-sweep: baseline: no baseline at *(--marl-strict-baselines)"])


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("budget", "paper", "recorded at budget 'paper', not 'ci'"),
        (
            "scenario_params",
            {"grid_width": 10},
            "recorded with scenario parameters {'grid_width': 10}, now {'grid_width': 5, 'grid_height': 5, *}",
        ),
        ("unit", "trial", "holds one sample per trial, this case gives one per episode"),
    ],
)
def test_a_mismatched_baseline_is_reported_not_compared(
    pytester: pytest.Pytester, field: str, value: object, reason: str
) -> None:
    args = ["--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", "20"]
    pytester.runpytest(*args, "--marl-save-baselines").assert_outcomes(passed=1)
    path = pytester.path / "baselines" / "sar-v0-sweep@ci.json"
    data = json.loads(path.read_text())
    data[field] = value
    data["samples"]["rewards"] = [1000.0] * 20  # would be a huge regression if it were compared
    path.write_text(json.dumps(data))
    relaxed = pytester.runpytest(*args)
    relaxed.assert_outcomes(passed=1)
    relaxed.stdout.fnmatch_lines([f"sar-v0-sweep: not compared: *{reason}*"])
    assert "regressed" not in relaxed.stdout.str()
    pytester.runpytest(*args, "--marl-strict-baselines").assert_outcomes(failed=1)


def test_a_broken_baseline_fails_with_one_sentence(pytester: pytest.Pytester) -> None:
    (pytester.path / "baselines").mkdir()
    (pytester.path / "baselines" / "sar-v0-sweep@ci.json").write_text("{not json")
    result = pytester.runpytest("--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", "20")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["sar-v0-sweep: baseline *sar-v0-sweep@ci.json is not valid JSON*"])


def test_bad_gate_options_are_usage_errors(pytester: pytest.Pytester) -> None:
    both = pytester.runpytest("--marl-suite", "--marl-save-baselines", "--marl-strict-baselines")
    assert both.ret == pytest.ExitCode.USAGE_ERROR
    both.stderr.fnmatch_lines(["*--marl-save-baselines writes the baselines and --marl-strict-baselines*"])
    pytester.makepyprojecttoml("[tool.pytest_marl.gate]\nalpha = 2\n")
    alpha = pytester.runpytest("--marl-suite")
    assert alpha.ret == pytest.ExitCode.USAGE_ERROR
    alpha.stderr.fnmatch_lines(["*alpha must be a number between 0 and 1 (got 2)*"])


def test_gate_settings_come_from_pyproject(pytester: pytest.Pytester, monkeypatch) -> None:
    mine_project(pytester)
    run_mine(pytester, "--marl-save-baselines").assert_outcomes(passed=1)
    monkeypatch.setenv("MINE_SABOTAGE", "1")
    pytester.makepyprojecttoml(
        "[tool.pytest_marl.gate]\nmin_effect = {mean_episode_reward = 1000, mean_episode_length = 1000, "
        "success_rate = 1}\n"
    )
    run_mine(pytester).assert_outcomes(passed=1)  # nothing can move by that much: the same sabotage passes


def learner_log_with_weights(pytester: pytest.Pytester) -> Path:
    result = pytester.runpytest(
        "--marl-suite", "--marl-algorithms", "ppo", "--marl-hpo", "random", "--marl-eval-episodes", "30", *SMOKE
    )
    result.assert_outcomes(passed=1)
    (log,) = (pytester.path / "marl-runs").glob("*/logs/sar-v0-ppo-random.mcap")
    return log


@pytest.mark.slow
def test_a_learner_log_holds_trials_progress_and_weights_that_reproduce_it(pytester: pytest.Pytester) -> None:
    import torch

    from pytest_marl.api import Scenario
    from pytest_marl.core.case import stable_seed
    from pytest_marl.core.registry import default_registry
    from pytest_marl.evaluation import evaluate
    from pytest_marl.logs import load_weights

    log = read_log(learner_log_with_weights(pytester))
    trials = log.topic("/hpo/trial")
    assert [t["number"] for t in trials] == [0, 1, 2, 3]
    assert all(t["state"] == "complete" and "learning_rate" in t["params"] for t in trials)
    progress = log.topic("/training/progress")
    assert {p["phase"] for p in progress} == {"hpo", "retrain"}
    (summary,) = log.topic("/case/summary")
    assert summary["trials_mean_episode_reward"] == pytest.approx(
        sum(t["summary"]["mean_episode_reward"] for t in trials) / 4
    )
    # The attached weights, loaded with weights_only=True into a fresh PPO of the best hyperparameters, replay the
    # logged evaluation episode for episode.
    registry = default_registry()
    scenario = Scenario(registry.scenarios["sar-v0"])
    hyperparameters = dict(summary["best_hyperparameters"])
    hyperparameters["hidden_sizes"] = tuple(hyperparameters["hidden_sizes"])
    algorithm = registry.algorithms["ppo"].load()(scenario, hyperparameters, 0)
    policy = algorithm.policy()
    policy.load_state_dict(load_weights(log))
    torch.set_num_threads(1)
    seed = stable_seed(stable_seed(log.info()["seed"], "evaluation"), 0)
    replayed = evaluate(policy, scenario, 30, seed)
    episodes = log.topic("/evaluation/episode")
    assert replayed.lengths == [e["length"] for e in episodes]
    assert replayed.rewards == [e["reward"] for e in episodes]


def _default_sigint() -> None:
    """Run in the child before it starts Python: a background job (``nohup bash .ci/run &``) starts its children with
    SIGINT ignored, and Python installs its KeyboardInterrupt handler only when SIGINT has its default handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_slow_suite(pytester: pytest.Pytester, *args: str) -> tuple[subprocess.Popen, Path]:
    pytester.makeconftest(SLOW_CONFTEST)
    log_dir = pytester.path / "logs"
    command = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--marl-suite", "--marl-algorithms", "slow"]
    command += ["--marl-hpo", "random", "--marl-eval-episodes", "20", "--marl-log-dir", str(log_dir), *SMOKE, *args]
    env = {**os.environ, "SLOW_SECONDS": "1.0", "PYTHONPATH": str(pytester.path), "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        command,
        cwd=pytester.path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        preexec_fn=_default_sigint,
    )
    return process, log_dir / "sar-v0-slow-random.mcap.part"


def _wait_for_trials(process: subprocess.Popen, trials: int) -> None:
    """Until pytest reports ``trials`` finished trials (each is flushed to the log before it is reported)."""
    seen = []
    for line in process.stdout:
        seen.append(line.decode(errors="replace"))
        if f"trial {trials}/4 (complete)" in seen[-1]:
            return
    raise AssertionError(f"pytest never reported trial {trials}; it said: {''.join(seen)[-2000:]}")


@pytest.mark.slow
def test_ctrl_c_leaves_a_complete_log_marked_interrupted(pytester: pytest.Pytester) -> None:
    process, part = _start_slow_suite(pytester)
    _wait_for_trials(process, 2)
    process.send_signal(signal.SIGINT)
    output = process.communicate(timeout=60)[0].decode()
    assert "KeyboardInterrupt" in output
    final = part.with_name("sar-v0-slow-random.mcap")
    assert final.exists() and not part.exists()
    log = read_log(final)
    assert log.status == "interrupted", log.topic("/case/summary")
    assert 2 <= len(log.topic("/hpo/trial")) < 4
    assert log.info()["case"] == "sar-v0-slow-random"


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(child) for child in text]
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="finds the xdist worker through /proc")
def test_a_killed_worker_leaves_a_part_file_that_salvage_recovers(pytester: pytest.Pytester) -> None:
    process, part = _start_slow_suite(pytester, "-n", "1", "--max-worker-restart", "0")
    _wait_for_trials(process, 2)
    workers = _children(process.pid)
    assert workers, "pytest-xdist started no worker process"
    for worker in workers:
        os.kill(worker, signal.SIGKILL)
    output = process.communicate(timeout=60)[0].decode()
    lines = output.splitlines()
    assert "[gw0] node down: Not properly terminated" in lines, output
    assert "worker 'gw0' crashed while running 'pytest-marl::case[sar-v0-slow-random]'" in lines, output
    assert part.exists() and not part.with_name("sar-v0-slow-random.mcap").exists()
    with pytest.raises(ValueError, match="is not a complete MCAP log"):
        read_log(part)
    recovered = salvage(part)
    assert recovered.status == "salvaged"
    assert len(recovered.topic("/hpo/trial")) >= 2
    assert recovered.info()["case"] == "sar-v0-slow-random"


def test_a_runs_logs_can_be_promoted_to_baselines(pytester: pytest.Pytester, capsys) -> None:
    from pytest_marl.__main__ import main

    args = ["--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", "20", "--marl-log-dir", "ci-logs"]
    pytester.runpytest(*args).assert_outcomes(passed=1)
    assert main(["baselines", str(pytester.path / "ci-logs"), "--to", str(pytester.path / "baselines")]) == 0
    assert f"wrote {pytester.path / 'baselines' / 'sar-v0-sweep@ci.json'}" in capsys.readouterr().out
    again = pytester.runpytest(*args, "--marl-strict-baselines")
    again.assert_outcomes(passed=1)
    again.stdout.fnmatch_lines(["sar-v0-sweep: no significant change vs sar-v0-sweep@ci.json (20 vs 20 episodes): *"])
    assert main(["baselines", str(pytester.path / "nowhere")]) == 1


LEARNER_MODULE = (
    MINE_MODULE
    + """

class MineLearner(Mine):
    '''A "learner" that trains nothing: its policy is the sweep, or the sabotaged sweep.'''

    @staticmethod
    def suggest(trial):
        return {"unused": trial.suggest_float("unused", 0.0, 1.0)}

    def __init__(self, scenario, hyperparameters, seed):
        super().__init__(scenario, {}, seed)

    def train(self, run):
        run.collected(self.policy(), steps=run.steps, episodes=1)
"""
)

LEARNER_CONFTEST = """
import os
from pytest_marl.spec import AlgorithmSpec

def pytest_marl_register_algorithms(config):
    deterministic = os.environ.get("MINE_DETERMINISTIC") == "1"
    return [AlgorithmSpec(name="mine", factory="mine_algo:MineLearner", asynchronous=not deterministic,
                          deterministic=deterministic)]
"""


@pytest.mark.parametrize("deterministic", [False, True])
def test_a_non_deterministic_learner_is_reported_not_failed_at_smoke(
    pytester: pytest.Pytester, monkeypatch, deterministic: bool
) -> None:
    """A learner that cannot repeat its result under a seed re-runs as if re-seeded: at smoke, which does not gate
    learners, its regression is reported and does not fail CI; a deterministic learner's fails."""
    pytester.makepyfile(mine_algo=LEARNER_MODULE)
    pytester.makeconftest(LEARNER_CONFTEST)
    pytester.syspathinsert()
    monkeypatch.setenv("MINE_DETERMINISTIC", "1" if deterministic else "0")
    args = ("--marl-suite", "--marl-algorithms", "mine", "--marl-hpo", "random", *EPISODES)
    pytester.runpytest(*args, "--marl-save-baselines").assert_outcomes(passed=1)
    monkeypatch.setenv("MINE_SABOTAGE", "1")
    result = pytester.runpytest(*args, "--marl-strict-baselines")
    result.stdout.re_match_lines([r".*regressed: .*"])
    if deterministic:
        result.assert_outcomes(failed=1)
    else:
        result.assert_outcomes(passed=1)
        result.stdout.fnmatch_lines(["*reported only: mine is not repeatable under a seed here*"])
