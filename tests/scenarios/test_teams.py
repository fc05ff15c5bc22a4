"""A competitive env of two teams, registered by a user with nothing but a ``parallel_env`` factory, its ``teams``
and a fixed opponent: the suite reports each team's return, gates the team the learner plays, and a learner trained
for that team is seen beating the random policy for it, over several training runs.

The env is ``broken_scenarios.TwoTeamsCountdown`` (tests/testing): zero-sum, a pursuer against an evader, each
paid for pressing the button of its own seeded bit at the other's cost; the learner plays the evader against a
random pursuer (an evader that reads its bit earns 2.5 an episode there, a random one 0).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pytest_marl.core import topics
from pytest_marl.logs import read_run

HELPERS = Path(__file__).parents[1] / "testing"

CONFTEST = f"""
import sys
sys.path.insert(0, {str(HELPERS)!r})

from pytest_marl import ScenarioSpec


def pytest_marl_register_scenarios(config):
    return [
        ScenarioSpec(
            id="two-teams-v0",
            parallel_env="broken_scenarios:make_two_teams",
            teams={{"evaders": ["evader"], "pursuers": ["pursuer"]}},
            opponents={{"pursuers": "random"}},
        )
    ]
"""

PYPROJECT = """
[tool.pytest_marl.budgets.teams]
trials = 0
retrain_seeds = 3
steps_per_trial = 8192
trial_eval_episodes = 20
checkpoint_eval_episodes = 10
eval_episodes = 100
checkpoints = 1
hpo_methods = ["defaults"]
reference = "random"
hyperparameters = {ppo = {num_envs = 16}}

[tool.pytest_marl.thresholds]
"two-teams-v0-ppo-*" = { return_evaders = ">= 1.5" }
"two-teams-v0-random" = { return_evaders = "{random}" }
"""


@pytest.mark.slow(seconds=50)
def test_each_team_is_reported_and_a_learner_beats_random_for_the_team_it_plays(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyprojecttoml(PYPROJECT.replace("{random}", "off"))
    result = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget", "teams", "--marl-scenarios", "two-teams-v0",
        "--marl-algorithms", "random,ppo", "-p", "no:xdist", "-p", "no:cacheprovider", "--marl-save-baselines",
    )  # fmt: skip
    result.assert_outcomes(passed=2)
    output = result.stdout.str()
    # the results table: each team's return beside the reward (the evaders', which the learner plays)
    assert "each team's return ± SE" in output
    rows = {
        case: (float(evaders), float(pursuers))
        for case, evaders, pursuers in re.findall(
            r"^(two-teams-v0-\S+) .*evaders (-?\d+\.\d+) ± \S+, pursuers (-?\d+\.\d+) ±", output, re.M
        )
    }
    assert set(rows) == {"two-teams-v0-random", "two-teams-v0-ppo-defaults"}, output
    for evaders, pursuers in rows.values():
        assert evaders == pytest.approx(-pursuers)  # zero-sum, each counted on its own
    assert rows["two-teams-v0-ppo-defaults"][0] > rows["two-teams-v0-random"][0] + 1.5

    # the learning gate: the evaders' return over 3 training runs beside random on the same episodes
    logs = read_run(next((pytester.path / "marl-runs").iterdir()))
    summary = logs["two-teams-v0-ppo-defaults"].topic(topics.SUMMARY)[-1]
    assert summary["reference_metric"] == "return_evaders"
    assert len(summary["reference_seeds_return_evaders"]) == 3
    assert summary["return_evaders"] > summary["reference_return_evaders"] + 1.5
    assert summary["reference_p_return_evaders"] < 0.01
    assert summary["mean_episode_reward"] == pytest.approx(summary["return_evaders"])  # the HPO objective
    assert "return_evaders" in output and "(return_evaders)" in output  # the learning table names what it gates
    # the ranking: over training runs, on the metric the scenario gates, the learner above the reference
    result.stdout.fnmatch_lines(
        [
            "*ranking: which learner is best, over training runs*",
            "two-teams-v0 at teams: return_evaders (higher is better), one value per training run",
            "*best: two-teams-v0-ppo-defaults (best in *",
        ]
    )

    # the baselines hold each team's samples, and the gate compares the evaders' return (not the pursuers')
    again = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget", "teams", "--marl-scenarios", "two-teams-v0",
        "--marl-algorithms", "ppo", "-p", "no:xdist", "-p", "no:cacheprovider", "--marl-strict-baselines", "-v",
    )  # fmt: skip
    again.assert_outcomes(passed=1)
    again.stdout.fnmatch_lines(["*two-teams-v0-ppo-defaults*no significant change*"])

    # a threshold on a team's return holds the random evader to what only a learner reaches
    pytester.makepyprojecttoml(PYPROJECT.replace("{random}", ">= 1.5"))
    held = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget", "teams", "--marl-scenarios", "two-teams-v0",
        "--marl-algorithms", "random", "-p", "no:xdist", "-p", "no:cacheprovider",
    )  # fmt: skip
    held.assert_outcomes(failed=1)
    held.stdout.fnmatch_lines(["*two-teams-v0-random: threshold: return_evaders * missed threshold >= 1.5*"])
