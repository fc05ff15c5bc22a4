"""The plugin as a user meets it, driven through pytester: case generation, selection, thresholds, the table."""

from __future__ import annotations

import json
import re

import pytest

from pytest_marl.logs import read_log

SMOKE = ["--marl-budget=smoke"]  # every HPO method that searches; ci's learners have none
EPISODES = ["--marl-eval-episodes", "200", *SMOKE]
FAST = [*EPISODES, "--marl-algorithms", "random,sweep"]
"""The reference policies only: plugin behaviour does not need the learners, which take seconds per case."""

LEARNER_MODULE = """
from pytest_marl.spec import AlgorithmSpec
from pytest_marl_algorithms.random_policy import RandomAlgorithm

class TinyLearner(RandomAlgorithm):
    @staticmethod
    def suggest(trial):
        return {}

SPEC = AlgorithmSpec(name="tiny_learner", factory="tiny_learner:TinyLearner", description="test learner")
"""


def register_tiny_learner(pytester: pytest.Pytester) -> None:
    """``tiny_learner`` (``LEARNER_MODULE``: a learner that acts at random) registered from the project's conftest."""
    pytester.makepyfile(tiny_learner=LEARNER_MODULE)
    pytester.syspathinsert()
    pytester.makeconftest(
        """
        def pytest_marl_register_algorithms(config):
            from tiny_learner import SPEC
            return [SPEC]
        """
    )


def results_rows(output: list[str]) -> dict[str, str]:
    """Case id -> its row of the end-of-session table."""
    rows = {}
    for line in output:
        match = re.match(r"^(sar-[\w-]+)\s{2,}(.*)$", line)
        if match:
            rows[match.group(1)] = match.group(2).strip()
    return rows


def test_suite_generates_one_case_per_algorithm_and_scenario(pytester: pytest.Pytester) -> None:
    """At the default budget (ci) each learner has one case, its configuration (the ``defaults`` method: no search);
    at smoke each has one per HPO method that searches."""
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q")
    learners = ["a2c", "a3c", "appo", "dqn", "impala", "pg", "ppo", "rainbow", "sac"]
    expected = sorted([f"sar-v0-{name}-defaults" for name in learners] + ["sar-v0-random", "sar-v0-sweep"])
    result.stdout.fnmatch_lines([f"pytest-marl::case[[]{case}[]]" for case in expected] + ["11 tests collected*"])
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "--marl-budget=smoke")
    expected = sorted(
        [f"sar-v0-{name}-{hpo}" for name in learners for hpo in ("basha", "random")] + ["sar-v0-random", "sar-v0-sweep"]
    )
    result.stdout.fnmatch_lines([f"pytest-marl::case[[]{case}[]]" for case in expected] + ["20 tests collected*"])


def test_plain_pytest_adds_no_cases(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_plain="def test_one():\n    assert True\n")
    result = pytester.runpytest("--collect-only", "-q")
    result.stdout.fnmatch_lines(["test_plain.py::test_one", "1 test collected*"])
    result.stdout.no_fnmatch_line("*pytest-marl*")


def test_plain_pytest_imports_nothing_heavy(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        import json, sys
        def pytest_unconfigure(config):
            heavy = [m for m in ("torch", "torchrl", "tensordict", "optuna", "pettingzoo", "gymnasium", "mcap")
                     if m in sys.modules]
            open("heavy.json", "w").write(json.dumps(heavy))
        """
    )
    pytester.makepyfile(test_plain="def test_one():\n    assert True\n")
    result = pytester.runpytest_subprocess()
    result.assert_outcomes(passed=1)
    assert (pytester.path / "heavy.json").read_text() == "[]"


def test_cases_run_pass_and_fill_the_table(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("--marl-suite", *FAST)
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(
        ["*pytest-marl results*", "case*mean episode length ± SE*mean reward ± SE*success*verdict"]
    )
    rows = results_rows(result.outlines)
    assert set(rows) == {"sar-v0-random", "sar-v0-sweep"}
    assert rows["sar-v0-sweep"].endswith("passed")
    length = float(rows["sar-v0-sweep"].split("±")[0])
    # The sweep on sar-v0 (seed 0, 200 episodes, as here) measures 51.16 ± 1.60 (README): within 3 SE of that, so
    # 46.4..56 (56 is also its threshold in pyproject.toml); a random policy (67.1 ± 0.8 here) is far outside.
    assert abs(length - 51.16) <= 3 * 1.60, rows["sar-v0-sweep"]


def test_k_and_options_select_cases(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "-k", "sweep")
    result.stdout.fnmatch_lines(["pytest-marl::case[[]sar-v0-sweep[]]", "1/11 tests collected (10 deselected)*"])
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "--marl-algorithms", "random")
    result.stdout.fnmatch_lines(["pytest-marl::case[[]sar-v0-random[]]", "1 test collected*"])


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [
        (
            "--marl-algorithms",
            "nope",
            "*--marl-algorithms: unknown algorithm 'nope'; known algorithms: a2c, a3c, appo, dqn, dqn_qmix, "
            "dqn_recurrent, dqn_vdn, impala, pg, ppo, ppo_search, rainbow, random, sac, sweep*",
        ),
        ("--marl-scenarios", "sar-v9", "*--marl-scenarios: unknown scenario 'sar-v9'; known scenarios: *sar-v0*"),
        ("--marl-hpo", "grid", "*--marl-hpo: unknown HPO method 'grid'; known HPO methods: basha, defaults, random*"),
        ("--marl-budget", "huge", "*--marl-budget: unknown profile 'huge'; known: ci, smoke, examples, paper*"),
        (
            "--marl-hpo",
            "random,basha",
            "*--marl-hpo random,basha: the 'ci' budget has no study (trials = 0), so there is nothing to search; its "
            "learner cases train the configuration (--marl-hpo defaults), or give --marl-budget smoke*",
        ),
    ],
)
def test_unknown_names_are_usage_errors_listing_known_ones(
    pytester: pytest.Pytester, option: str, value: str, expected: str
) -> None:
    result = pytester.runpytest("--marl-suite", option, value)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([expected])


def test_learning_algorithms_get_an_hpo_axis(pytester: pytest.Pytester) -> None:
    register_tiny_learner(pytester)
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "--marl-algorithms", "tiny_learner")
    result.stdout.fnmatch_lines(["pytest-marl::case[[]sar-v0-tiny_learner-defaults[]]"])  # ci: no search
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "--marl-algorithms", "tiny_learner", *SMOKE)
    result.stdout.fnmatch_lines(
        ["pytest-marl::case[[]sar-v0-tiny_learner-basha[]]", "pytest-marl::case[[]sar-v0-tiny_learner-random[]]"]
    )
    result = pytester.runpytest("--marl-suite", *EPISODES, "--marl-algorithms", "tiny_learner", "--marl-hpo", "basha")
    result.assert_outcomes(passed=1)
    assert "sar-v0-tiny_learner-basha" in results_rows(result.outlines)


def test_thresholds_from_pyproject_override_and_explain_a_miss(pytester: pytest.Pytester) -> None:
    pytester.makefile(
        ".toml",
        pyproject="""
        [tool.pytest_marl.thresholds]
        "sar-v0-*" = { mean_episode_reward = "off" }
        "sar-v0-sweep" = { success_rate = ">= 0.99" }
        """,
    )
    result = pytester.runpytest("--marl-suite", *FAST)
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.re_match_lines(
        [
            r"sar-v0-sweep: threshold: success_rate 0\.\d+ ± 0\.\d+ missed threshold >= 0\.99 by 0\.\d+ "
            r"\(from \[tool\.pytest_marl\.thresholds\] 'sar-v0-sweep'\)"
        ]
    )
    assert results_rows(result.outlines)["sar-v0-sweep"].endswith("failed: threshold")


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        ('"sar-v0-sweep" = { success = ">= 1" }', "*unknown metric 'success'*thresholds can gate mean_episode_length*"),
        ('"sar-v0-sweep" = { success_rate = "at least 1" }', "*threshold 'at least 1' for success_rate*is not valid*"),
    ],
)
def test_bad_thresholds_are_usage_errors(pytester: pytest.Pytester, table: str, expected: str) -> None:
    pytester.makefile(".toml", pyproject=f"[tool.pytest_marl.thresholds]\n{table}\n")
    result = pytester.runpytest("--marl-suite", "--collect-only")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([expected])


def test_incompatible_pairs_are_skipped_with_a_reason(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        from pytest_marl.spec import ScenarioSpec
        def pytest_marl_register_scenarios(config):
            return ScenarioSpec(
                id="sar-small-v0",
                parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
                batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
                params={"grid_width": 6, "grid_height": 6},
                tags=("grid",),
            )
        """
    )
    result = pytester.runpytest("--marl-suite", *FAST, "--marl-scenarios", "sar-small-v0", "-rs")
    result.assert_outcomes(passed=1, skipped=1)
    result.stdout.fnmatch_lines(["*algorithm 'sweep' requires scenario tags sar, which 'sar-small-v0' does not have*"])


@pytest.mark.slow
def test_results_do_not_depend_on_xdist(pytester: pytest.Pytester) -> None:
    serial = pytester.runpytest_subprocess("--marl-suite", *FAST)
    parallel = pytester.runpytest_subprocess("--marl-suite", *FAST, "-n", "2")
    serial.assert_outcomes(passed=2)
    parallel.assert_outcomes(passed=2)
    assert results_rows(serial.outlines) == results_rows(parallel.outlines)
    assert len(results_rows(serial.outlines)) == 2


def test_seed_changes_results_and_same_seed_repeats_them(pytester: pytest.Pytester) -> None:
    first = results_rows(pytester.runpytest("--marl-suite", *FAST, "--marl-seed", "1").outlines)
    again = results_rows(pytester.runpytest("--marl-suite", *FAST, "--marl-seed", "1").outlines)
    other = results_rows(pytester.runpytest("--marl-suite", *FAST, "--marl-seed", "2").outlines)
    assert first == again
    assert first != other


def test_a_project_with_its_own_algorithms_package_still_works(pytester: pytest.Pytester) -> None:
    package = pytester.mkpydir("algorithms")
    (package / "__init__.py").write_text("MINE = 42\n")
    scenarios = pytester.mkpydir("scenarios")
    (scenarios / "__init__.py").write_text("MINE = 7\n")
    pytester.makepyfile(
        test_mine="""
        import algorithms, scenarios
        def test_own_packages():
            assert algorithms.MINE == 42 and scenarios.MINE == 7
        """
    )
    result = pytester.runpytest_subprocess("--marl-suite", *FAST, "--import-mode=prepend")
    result.assert_outcomes(passed=3)


def test_smoke_learners_are_gated_on_finite_metrics_only(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(tiny_learner=LEARNER_MODULE)
    pytester.syspathinsert()
    pytester.makeconftest(
        """
        from pytest_marl.spec import ScenarioSpec
        def pytest_marl_register_algorithms(config):
            from tiny_learner import SPEC
            return [SPEC]
        def pytest_marl_register_scenarios(config):
            return ScenarioSpec(
                id="sar-strict-v0",
                parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
                batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
                thresholds={"success_rate": ">= 0.99"},
                tags=("sar",),
            )
        """
    )
    args = ["--marl-suite", "--marl-budget=smoke", "--marl-scenarios", "sar-strict-v0"]
    args += ["--marl-algorithms", "tiny_learner,random"]
    result = pytester.runpytest(*args, "--marl-hpo", "random")
    # the reference policy is held to the scenario's floor at every budget, the smoke learner is not
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*sar-strict-v0-random: threshold: success_rate * missed threshold >= 0.99*"])


def test_a_project_selects_its_own_scenarios_and_algorithms(pytester: pytest.Pytester) -> None:
    """``[tool.pytest_marl] scenarios / algorithms`` are the default selection; the options override them."""
    pytester.makepyprojecttoml('[tool.pytest_marl]\nscenarios = ["sar-v0"]\nalgorithms = ["random"]\n')
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q")
    result.stdout.fnmatch_lines(["pytest-marl::case[[]sar-v0-random[]]", "1 test collected*"])
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q", "--marl-algorithms", "sweep")
    result.stdout.fnmatch_lines(["pytest-marl::case[[]sar-v0-sweep[]]", "1 test collected*"])


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (
            'algorithms = "ppo"',
            "*algorithms in * must be a list of names, for example algorithms = *(got algorithms = 'ppo')",
        ),
        (
            'scenarios = ["nope-v0"]',
            "*[[]tool.pytest_marl[]] scenarios: unknown scenario 'nope-v0'; known scenarios: *",
        ),
    ],
)
def test_a_bad_project_selection_is_one_usage_error(pytester: pytest.Pytester, line: str, expected: str) -> None:
    pytester.makepyprojecttoml(f"[tool.pytest_marl]\n{line}\n")
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([f"ERROR: {expected}"])
    assert len(result.stderr.lines) <= 3


def test_a_learner_with_no_threshold_of_its_own_is_held_to_the_reference(pytester: pytest.Pytester) -> None:
    """At ci (a budget with a reference) a learner that acts at random and has no threshold of its own fails on the
    reference check, its line and its row saying so; the project can spare it in [tool.pytest_marl.gate]."""
    register_tiny_learner(pytester)
    held = pytester.runpytest("--marl-suite", "--marl-algorithms", "tiny_learner", "--marl-eval-episodes", "100")
    held.assert_outcomes(failed=1)
    held.stdout.re_match_lines(
        [
            r"sar-v0-tiny_learner-defaults: reference: mean_episode_length \d+\.\d+ over 5 training runs is not "
            r"significantly better than random's \d+\.\d+ on the same episodes \(one-sided Welch p = [\d.e-]+; the "
            r"bar: p < 0\.01\)"
        ]
    )
    held.stdout.re_match_lines([r"sar-v0-tiny_learner-defaults .*% +missing +failed: reference$"])  # its row
    held.stdout.fnmatch_lines(["sar-v0-tiny_learner-defaults * 5 * random * beat random *"])  # the learning table
    pytester.makepyprojecttoml('[tool.pytest_marl.gate]\nreference_exempt = ["sar-v0-tiny_learner-*@ci"]\n')
    spared = pytester.runpytest("--marl-suite", "--marl-algorithms", "tiny_learner", "--marl-eval-episodes", "100")
    spared.assert_outcomes(passed=1)
    assert "beat random" not in spared.stdout.str()


TINY_ARGS = ["--marl-suite", "--marl-algorithms", "tiny_learner", "--marl-budget", "tiny"]


def tiny_budget_recorded(pytester: pytest.Pytester, seeds: str) -> int:
    """``tiny_learner`` under a project budget ``tiny`` (no study, 2 re-training seeds of 100 steps) with the TOML
    line ``seeds`` added, its baseline recorded (``--marl-save-baselines``): how many seeds the baseline holds."""
    register_tiny_learner(pytester)
    pytester.makepyprojecttoml(
        f"[tool.pytest_marl.budgets.tiny]\ntrials = 0\nretrain_seeds = 2\n{seeds}\n"
        "eval_episodes = 20\nsteps_per_trial = 100\nhpo_methods = ['defaults']\n"
    )
    pytester.runpytest(*TINY_ARGS, "--marl-save-baselines").assert_outcomes(passed=1)
    stored = json.loads((pytester.path / "baselines" / "sar-v0-tiny_learner-defaults@tiny.json").read_text())
    return len(stored["final"]["lengths"])


def test_seeds_for_gives_one_learner_more_re_training_seeds_in_every_run(pytester: pytest.Pytester) -> None:
    """``seeds_for``: the named learner re-trains that many seeds in every run (its baseline too), others
    ``retrain_seeds``; ``--marl-list`` says so."""
    assert tiny_budget_recorded(pytester, "seeds_for = { tiny_learner = 3 }") == 3
    again = pytester.runpytest(*TINY_ARGS)
    again.assert_outcomes(passed=1)
    again.stdout.fnmatch_lines(["sar-v0-tiny_learner-defaults: * (3 vs 3 re-training seeds)*"])
    pytester.runpytest("--marl-list").stdout.fnmatch_lines(["*tiny*3 re-training seeds for tiny_learner*"])


def test_a_baseline_can_record_more_seeds_than_ci_trains_and_is_then_compared_on_its_spread(
    pytester: pytest.Pytester,
) -> None:
    """``baseline_seeds``: --marl-save-baselines re-trains 10 seeds, a later run its 2, and the gate compares them by
    the prediction test on the baseline's spread (9 degrees of freedom) instead of Welch's."""
    assert tiny_budget_recorded(pytester, "baseline_seeds = { tiny_learner = 10 }") == 10
    again = pytester.runpytest(*TINY_ARGS, "--marl-log-dir", "again")
    again.assert_outcomes(passed=1)
    again.stdout.fnmatch_lines(["sar-v0-tiny_learner-defaults: * (2 vs 10 re-training seeds)*"])
    log = read_log(pytester.path / "again" / "sar-v0-tiny_learner-defaults.mcap")
    (summary,) = log.topic("/case/summary")
    messages = [c["message"] for c in summary["baseline"]["comparisons"]]
    assert any("prediction t-test on the baseline's spread (9 df)" in m for m in messages), messages
    listing = pytester.runpytest("--marl-list")
    listing.stdout.fnmatch_lines(["*tiny*a baseline records 10 seeds for tiny_learner*"])
    pytester.makepyprojecttoml("[tool.pytest_marl.budgets.tiny]\nretrain_seeds = 5\nbaseline_seeds = { ppo = 3 }\n")
    bad = pytester.runpytest("--marl-suite", "--collect-only", "--marl-budget", "tiny")
    assert bad.ret == pytest.ExitCode.USAGE_ERROR
    bad.stderr.fnmatch_lines(["*baseline_seeds.ppo = 3 is fewer than the 5 seeds a run of it may re-train*"])
    pytester.makepyprojecttoml(
        "[tool.pytest_marl.budgets.tiny]\ntrials = 0\nretrain_seeds = 2\nseeds_for = { tiny_learner = 4 }\n"
        "baseline_seeds = { tiny_learner = 3 }\n"
    )
    bad = pytester.runpytest("--marl-suite", "--collect-only", "--marl-budget", "tiny")
    assert bad.ret == pytest.ExitCode.USAGE_ERROR
    bad.stderr.fnmatch_lines(["*baseline_seeds.tiny_learner = 3 is fewer than the 4 seeds a run of it may re-train*"])


def test_a_sequential_budget_trains_more_seeds_only_when_the_first_are_undecided(
    pytester: pytest.Pytester, monkeypatch
) -> None:
    """``more_seeds_for``: after its first 2 seeds the case asks the gate's first look; "more" trains 3 more and
    compares all 5 at the second look's level, "pass" stops at 2 and compares them at the first's."""
    from pytest_marl.evidence import gate

    recorded = tiny_budget_recorded(
        pytester, "more_seeds_for = { tiny_learner = 3 }\nbaseline_seeds = { tiny_learner = 10 }"
    )
    assert recorded == 10  # a baseline trains its seeds at once, never sequentially
    asked = []

    def first_look(case, final, *, root, settings):
        asked.append(len(final["lengths"]))
        return answer

    monkeypatch.setattr(gate, "first_look", first_look)
    for answer, seeds, look in (
        ("more", 5, "second look, 5 seeds at 0.008"),
        ("pass", 2, "first look, 2 seeds at 0.002"),
    ):
        run = pytester.runpytest(*TINY_ARGS, "--marl-log-dir", answer)
        run.assert_outcomes(passed=1)
        run.stdout.fnmatch_lines([f"sar-v0-tiny_learner-defaults: * ({seeds} vs 10 re-training seeds)*{look}*"])
    assert asked == [2, 2]
    pytester.runpytest("--marl-list").stdout.fnmatch_lines(["*tiny*3 more when the first are undecided*"])


SEARCH_BUDGET = """
[tool.pytest_marl.budgets.tiny-search]
trials = 2
steps_per_trial = 8192
retrain_seeds = 1
trial_eval_episodes = 20
eval_episodes = 50
scenario_params = { sar-v0 = { grid_width = 6, grid_height = 6, episode_length = 20 } }
hyperparameters = { ppo_search = { num_envs = 64 } }
"""


@pytest.mark.slow(seconds=40)
def test_ppo_search_runs_as_an_ordinary_case_under_both_hpo_methods(pytester: pytest.Pytester) -> None:
    """The strong reference is a case like any other: named, it gets one case per HPO method that searches (its
    search region is ppo's plus the memory's square), each trains, re-trains and logs; on a scenario without a
    search geometry (an example) it runs as well, its memory off."""
    pytester.makepyprojecttoml(SEARCH_BUDGET)
    args = [
        "--marl-suite",
        "--marl-budget",
        "tiny-search",
        "--marl-algorithms",
        "ppo_search",
        "--marl-hpo",
        "basha,random",
    ]
    result = pytester.runpytest(*args, "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*sar-v0-ppo_search-basha*", "*sar-v0-ppo_search-random*"])
    # benchmarks/replay_story.py tells a recorded episode of the case log step by step
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "replay_story.py"
    (log,) = pytester.path.glob("marl-runs/*/logs/sar-v0-ppo_search-basha.mcap")
    story = subprocess.run([sys.executable, str(script), str(log), "--episode", "0"], capture_output=True, text=True)
    assert story.returncode == 0, story.stderr
    lines = story.stdout.splitlines()
    assert lines[0].startswith("sar-v0-ppo_search-basha, recorded episode 0: target at (")
    steps = [line for line in lines if line.startswith("  step ")]
    summary = lines[-1]
    assert f"(episode length {len(steps)}," in summary
    assert ("verified at step never" in summary) == (not steps[-1].endswith("- verified"))
    examples = pytester.runpytest(*args, "--marl-scenarios", "example-mpe-spread-v0", "-p", "no:cacheprovider")
    examples.assert_outcomes(passed=2)
    examples.stdout.fnmatch_lines(
        ["*example-mpe-spread-v0-ppo_search-basha*", "*example-mpe-spread-v0-ppo_search-random*"]
    )
