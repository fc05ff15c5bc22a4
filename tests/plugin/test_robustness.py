"""Robustness checks as a user meets them: declared in pyproject, drawn by Hypothesis the same way on every run,
reported as median and worst, reproducible from the printed command, invalid variations filtered with a reason, and
a variation that breaks an algorithm failing that variation only.
"""

from __future__ import annotations

import json
import re

import pytest

from pytest_marl.logs import read_log

FAMILIES = '["grid_size", "start_cells", "targets", "sensors", "episode_length"]'


def configure(pytester: pytest.Pytester, pattern: str = "sar-v0-*", extra: str = "") -> None:
    pytester.makepyprojecttoml(
        f'[tool.pytest_marl.robustness]\n"{pattern}" = {{ vary = {FAMILIES}, variations = 4, episodes = 20{extra} }}\n'
    )


def run(pytester: pytest.Pytester, *args: str) -> pytest.RunResult:
    return pytester.runpytest(
        "--marl-suite",
        "--marl-budget=smoke",
        "--marl-algorithms",
        "sweep",
        "--marl-eval-episodes",
        "30",
        "--marl-log-dir",
        "logs",
        *args,
    )


def robustness_line(result: pytest.RunResult) -> str:
    (line,) = [line for line in result.outlines if line.startswith("sar-v0-sweep: 4 variations")]
    return line


def test_a_case_reports_the_median_and_worst_variation(pytester: pytest.Pytester) -> None:
    configure(pytester)
    result = run(pytester)
    result.assert_outcomes(passed=1)
    line = robustness_line(result)
    assert re.search(r"reward median [\d.]+, worst [\d.]+ \((grid_size|start_cells|targets|sensors) \{.*\}\)", line)
    log = read_log(pytester.path / "logs" / "sar-v0-sweep.mcap")
    variations = log.topic("/robustness/variation")
    assert len(variations) == 4 and {v["family"] for v in variations} <= set(json.loads(FAMILIES))
    assert all(v["episodes"] == 20 and v["misses"] == [] for v in variations)
    summary = log.topic("/case/summary")[0]["robustness"]
    rewards = sorted(v["mean_episode_reward"] for v in variations)
    assert summary["worst_mean_episode_reward"] == rewards[0]
    assert summary["median_mean_episode_reward"] == pytest.approx((rewards[1] + rewards[2]) / 2)


def test_the_same_variations_are_drawn_on_every_run(pytester: pytest.Pytester, monkeypatch) -> None:
    configure(pytester)
    first = robustness_line(run(pytester))
    monkeypatch.setenv("CI", "true")  # Hypothesis' ci profile (derandomized) must not change the draw either
    again = robustness_line(run(pytester))
    other = robustness_line(run(pytester, "--marl-seed", "7"))
    assert first == again
    assert first != other


def test_a_failing_variation_says_how_to_reproduce_it_and_the_command_does(pytester: pytest.Pytester) -> None:
    configure(pytester, extra=', thresholds = { mean_episode_reward = ">= 1000" }')
    failed = run(pytester)
    failed.assert_outcomes(failed=1)
    lines = [line for line in failed.outlines if line.startswith("sar-v0-sweep: robustness: variation 0 (")]
    assert lines, failed.stdout.str()
    match = re.search(
        r"mean_episode_reward ([\d.]+) ± .*reproduce: \S*python\S* -m pytest --marl-suite -k sar-v0-sweep "
        r"--marl-variation '(\{.*\})'",
        lines[0],
    )
    assert match, lines[0]
    reward, overrides = match.group(1), match.group(2)
    again = run(pytester, "-k", "sar-v0-sweep", "--marl-variation", overrides)
    again.assert_outcomes(failed=1)
    again.stdout.fnmatch_lines(
        [f"sar-v0-sweep: robustness: variation 0 (explicit {overrides}): mean_episode_reward {reward} ±*"]
    )


def test_an_explicit_variation_the_scenario_rejects_is_a_usage_error_with_its_reason(pytester: pytest.Pytester) -> None:
    configure(pytester)
    result = run(pytester, "--marl-variation", '{"grid_width": 0}', "--marl-variation", '{"n_targets": 2}')
    assert result.ret == pytest.ExitCode.USAGE_ERROR  # asked for by hand: not filtered, refused before any case runs
    result.stderr.fnmatch_lines(
        ["ERROR: --marl-variation '{\"grid_width\": 0}': scenario sar-v0 cannot be built with it (grid_width must be "
         "in 1..1024 (got 0)*"]
    )  # fmt: skip
    valid = run(pytester, "--marl-variation", '{"n_targets": 2}')
    valid.assert_outcomes(passed=1)
    valid.stdout.fnmatch_lines(["sar-v0-sweep: 1 variations of * (20 episodes each, 0 filtered, 0 broke the policy)*"])


def test_variations_drawn_off_a_smaller_grid_are_filtered_not_crashed(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        from pytest_marl.spec import ScenarioSpec
        def pytest_marl_register_scenarios(config):
            return ScenarioSpec(
                id="corner-v0",
                parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
                batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
                params={"lr_start": (19, 19), "hr_start": (19, 19)},
                strategies="pytest_marl_scenarios.sar.strategies:STRATEGIES",
            )
        """
    )
    pytester.makepyprojecttoml(
        '[tool.pytest_marl.robustness]\n"corner-v0-*" = { vary = ["grid_size"], variations = 3, episodes = 10 }\n'
    )
    result = pytester.runpytest(
        "--marl-suite", "--marl-scenarios", "corner-v0", "--marl-algorithms", "random", "--marl-log-dir", "logs"
    )
    result.assert_outcomes(passed=1)
    filtered = read_log(pytester.path / "logs" / "corner-v0-random.mcap").topic("/robustness/filtered")
    assert filtered, "a grid smaller than 20x20 puts the start cell (19, 19) off the grid"
    reasons = {item["reason"] for item in filtered}
    assert any("lr_start (19, 19) is off the" in reason for reason in reasons), reasons
    assert all("is off the" in reason or "the same scenario as the base" in reason for reason in reasons), reasons


FRAGILE = """
from pytest_marl.spec import AlgorithmSpec
from pytest_marl_algorithms.sweep import SweepAlgorithm


class FragilePolicy:
    def __init__(self, policy):
        self.policy, self.resets = policy, 0

    def reset(self, num_envs):
        self.resets += 1
        if self.resets > 1:
            raise RuntimeError("this policy only knows its first evaluation")
        self.policy.reset(num_envs)

    def act(self, observations):
        return self.policy.act(observations)


class Fragile(SweepAlgorithm):
    def policy(self):
        return FragilePolicy(super().policy())


def pytest_marl_register_algorithms(config):
    return [AlgorithmSpec(name="fragile", factory="conftest:Fragile", description="breaks", learns=False)]
"""


def test_a_variation_that_breaks_the_algorithm_fails_that_variation_not_the_session(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(FRAGILE)
    configure(pytester)
    result = pytester.runpytest(
        "--marl-suite",
        "--marl-algorithms",
        "fragile,sweep",
        "--marl-eval-episodes",
        "30",
        "--marl-replay-episodes",
        "0",
    )
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        [
            "sar-v0-fragile: robustness: variation 0 (grid_size *): broke the algorithm: RuntimeError: this policy "
            "only knows its "
            "first evaluation; reproduce: *python* -m pytest --marl-suite -k sar-v0-fragile --marl-variation *"
        ]
    )
    result.stdout.fnmatch_lines(["sar-v0-fragile: 4 variations of * 4 broke the policy)"])


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            '{ vary = ["gravity"] }',
            "scenario sar-v0 has no variation family 'gravity'; it has: episode_length, grid_size",
        ),
        ("{ vary = [] }", "vary must be a non-empty list of variation families"),
        ('{ vary = ["targets"], variations = 0 }', "variations must be an integer >= 1 (got 0)"),
        ('{ vary = ["targets"], thresholds = { trials_success_rate = ">= 1" } }', "a variation can be held to"),
        ('{ vary = ["targets"], colour = "red" }', "has unknown keys ['colour']"),
    ],
)
def test_bad_robustness_config_is_one_sentence(pytester: pytest.Pytester, table: str, message: str) -> None:
    pytester.makepyprojecttoml(f'[tool.pytest_marl.robustness]\n"sar-v0-*" = {table}\n')
    result = pytester.runpytest("--marl-suite", "--marl-algorithms", "sweep")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert message in result.stderr.str()


def test_bad_variation_options_are_usage_errors(pytester: pytest.Pytester) -> None:
    not_json = pytester.runpytest("--marl-suite", "--marl-variation", "{grid_width: 15}")
    assert not_json.ret == pytest.ExitCode.USAGE_ERROR
    not_json.stderr.fnmatch_lines(["*--marl-variation '{grid_width: 15}' is not JSON*"])
    negative = pytester.runpytest("--marl-suite", "--marl-variations", "-1")
    assert negative.ret == pytest.ExitCode.USAGE_ERROR


def test_zero_variations_turns_robustness_off(pytester: pytest.Pytester) -> None:
    configure(pytester)
    result = run(pytester, "--marl-variations", "0")
    result.assert_outcomes(passed=1)
    assert "robustness: the evaluated policy" not in result.stdout.str()
    assert json.dumps([]) == json.dumps(
        read_log(pytester.path / "logs" / "sar-v0-sweep.mcap").topic("/robustness/variation")
    )


def test_each_variation_is_compared_with_its_own_baseline(pytester: pytest.Pytester) -> None:
    configure(pytester)
    run(pytester, "--marl-save-baselines").assert_outcomes(passed=1)
    path = pytester.path / "baselines" / "sar-v0-sweep@smoke.json"
    stored = json.loads(path.read_text())
    assert [len(v["rewards"]) for v in stored["variations"]] == [20] * 4
    unchanged = run(pytester, "--marl-strict-baselines")
    unchanged.assert_outcomes(passed=1)
    unchanged.stdout.fnmatch_lines(
        ["sar-v0-sweep: no significant change vs *; 4 robustness variations compared, 0 regressed*"]
    )
    original = path.read_text()
    stored["variations"][1]["rewards"] = [1000.0] * 20  # as if this variation used to be solved far better
    path.write_text(json.dumps(stored))
    regressed = run(pytester)
    regressed.assert_outcomes(failed=1)
    key = json.dumps(stored["variations"][1]["overrides"], sort_keys=True)
    regressed.stdout.re_match_lines(
        [re.escape(f"sar-v0-sweep: baseline: variation {key}: mean_episode_reward regressed: ")]
    )
    path.write_text(original)
    other_seed = run(pytester, "--marl-seed", "3")  # draws other variations (Hypothesis' simplest ones may recur)
    other_seed.assert_outcomes(passed=1)
    other_seed.stdout.re_match_lines(
        [r".*robustness variations compared, 0 regressed metric\(s\), [1-4] not in the baseline.*"]
    )
