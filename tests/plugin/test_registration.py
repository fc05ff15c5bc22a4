"""Registration: entry points and conftest hooks, and what a broken plugin looks like to the user."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest


def fake_distribution(root: Path, name: str, entry_points: str) -> None:
    """A minimal installed distribution (a .dist-info folder) that importlib.metadata finds on sys.path."""
    info = root / f"{name}-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))


@pytest.fixture
def broken_distribution(pytester: pytest.Pytester) -> None:
    site = pytester.mkdir("site")
    fake_distribution(
        site,
        "marl-broken",
        """
        [pytest_marl.algorithms]
        missing = marl_broken_missing_module:SPEC
        notaspec = math:pi
        """,
    )
    pytester.syspathinsert(site)


def test_built_ins_are_registered_through_entry_points(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("--marl-list")
    assert result.ret == 0
    result.stdout.fnmatch_lines(["scenarios:", "  sar-v0 *", "algorithms:", "  random *", "  sweep *"])
    # capability flags the spec declares, as the suite reads them
    result.stdout.fnmatch_lines(
        [
            "  dqn *[[]learning, off-policy, asynchronous, not deterministic under a seed (repeatable with "
            "actor_processes = 0), discrete actions only[]]",
            "  ppo *[[]learning, on-policy, discrete and continuous actions[]]",
        ]
    )


def test_broken_entry_points_are_named_and_do_not_hide_the_others(
    pytester: pytest.Pytester, broken_distribution: None
) -> None:
    result = pytester.runpytest("--marl-list")
    result.stdout.fnmatch_lines(
        [
            "  random *",
            "  sweep *",
            "broken registrations:",
            "  entry point 'missing = marl_broken_missing_module:SPEC' (group pytest_marl.algorithms) of distribution"
            " marl-broken 1.0 failed to import: ModuleNotFoundError: No module named 'marl_broken_missing_module'",
            "  entry point 'notaspec = math:pi' (group pytest_marl.algorithms) of distribution marl-broken 1.0"
            " returned 3.14159* (a float), not a pytest_marl.AlgorithmSpec (or a list of them)",
        ]
    )


def test_broken_entry_points_fail_one_item_each_in_the_suite(
    pytester: pytest.Pytester, broken_distribution: None
) -> None:
    result = pytester.runpytest("--marl-suite", "--marl-eval-episodes", "200", "--marl-algorithms", "sweep")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(["FAILED pytest-marl::registration[[]pytest_marl.algorithms:missing[]]*"])


def test_conftest_hooks_register_without_packaging(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        from pytest_marl.spec import AlgorithmSpec, ScenarioSpec

        def pytest_marl_register_algorithms(config):
            return AlgorithmSpec(
                name="mine", factory="pytest_marl_algorithms.random_policy:RandomAlgorithm", learns=False
            )

        def pytest_marl_register_scenarios(config):
            return [ScenarioSpec(
                id="sar-wide-v0",
                parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
                batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
                params={"grid_width": 30},
                tags=("sar",),
            )]
        """
    )
    result = pytester.runpytest("--marl-suite", "--collect-only", "-q")
    result.stdout.fnmatch_lines(
        ["*case[[]sar-v0-mine[]]", "*case[[]sar-wide-v0-mine[]]", "*case[[]sar-wide-v0-sweep[]]"]
    )


def test_a_variant_runs_only_when_named_and_the_listing_says_so(pytester: pytest.Pytester) -> None:
    """``variant_of``: a registered variant (``dqn_vdn`` of ``dqn``, or a project's own) is listed with what it
    varies, stays out of the default suite, and runs when ``--marl-algorithms`` names it."""
    pytester.makeconftest(
        """
        from pytest_marl import AlgorithmSpec

        def pytest_marl_register_algorithms(config):
            return [AlgorithmSpec(name="sweep_again", factory="pytest_marl_algorithms.sweep:SweepAlgorithm",
                                  learns=False, requires=("sar",), variant_of="sweep")]
        """
    )
    listing = pytester.runpytest("--marl-list")
    listing.stdout.fnmatch_lines(
        [
            "  dqn_vdn *[[]learning, off-policy, asynchronous, not deterministic under a seed (repeatable with "
            "actor_processes = 0), discrete actions only, "
            "a variant of dqn; runs only when --marl-algorithms names it[]]",
            "  sweep_again *[[]reference, requires sar, discrete actions only, a variant of sweep; runs only when "
            "--marl-algorithms names it[]]",
        ]
    )
    default = pytester.runpytest("--marl-suite", "--marl-budget", "ci", "--collect-only", "-q")
    collected = default.stdout.str()
    assert "sar-v0-sweep]" in collected and "sar-v0-dqn-defaults]" in collected
    assert "sweep_again" not in collected and "dqn_vdn" not in collected and "dqn_recurrent" not in collected
    named = pytester.runpytest(
        "--marl-suite", "--marl-budget", "ci", "--marl-algorithms", "sweep_again,dqn_qmix", "--collect-only", "-q"
    )
    named.stdout.fnmatch_lines(["*case[[]sar-v0-sweep_again[]]", "*case[[]sar-v0-dqn_qmix-defaults[]]"])


def test_a_variant_of_must_be_an_algorithm_name() -> None:
    from pytest_marl import AlgorithmSpec

    with pytest.raises(ValueError, match=r"^algorithm 'mine': variant_of must be the name of the algorithm it varies"):
        AlgorithmSpec(name="mine", factory="math:pi", variant_of="Not A Name")


def test_a_raising_conftest_hook_is_named_and_the_rest_still_runs(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        def pytest_marl_register_algorithms(config):
            raise RuntimeError("boom")
        """
    )
    result = pytester.runpytest("--marl-suite", "--marl-algorithms", "random,sweep")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(["*hook pytest_marl_register_algorithms in *conftest.py* raised RuntimeError: boom*"])


def test_a_conftest_replaces_a_built_in_with_a_warning_naming_both(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(
        """
        from pytest_marl.spec import AlgorithmSpec
        def pytest_marl_register_algorithms(config):
            return AlgorithmSpec(
                name="sweep",
                factory="pytest_marl_algorithms.random_policy:RandomAlgorithm",
                description="my own sweep",
                learns=False,
            )
        """
    )
    listing = pytester.runpytest("--marl-list")
    listing.stdout.fnmatch_lines(
        [
            "  sweep *my own sweep*",
            "replaced registrations:",
            "  algorithm 'sweep' from hook pytest_marl_register_algorithms in '*conftest.py' replaces the one from "
            "entry point 'sweep = pytest_marl_algorithms:SWEEP' (group pytest_marl.algorithms) of distribution "
            "pytest-marl *",
        ]
    )
    assert "broken registrations" not in listing.stdout.str()
    result = pytester.runpytest("--marl-suite", "--marl-algorithms", "sweep", "--marl-eval-episodes", "100")
    result.assert_outcomes(passed=1)  # no failing registration item
    result.stdout.fnmatch_lines(["*PytestMarlRegistrationWarning: algorithm 'sweep' from hook * replaces the one *"])
    # The replacement is what ran: on ci's 5x5 grid the built-in sweep finds the target in about 5.8 steps, a random
    # policy in 12.7.
    row = next(line for line in result.outlines if line.startswith("sar-v0-sweep "))
    assert float(row.split()[1]) > 10


def test_two_distributions_with_one_name_fail_only_the_cases_that_use_it(pytester: pytest.Pytester) -> None:
    site = pytester.mkdir("site")
    for name in ("one", "two"):
        fake_distribution(site, f"marl_{name}", f"[pytest_marl.algorithms]\n{name} = pytest_marl_algorithms:SWEEP\n")
    pytester.syspathinsert(site)
    result = pytester.runpytest("--marl-list")
    both = (
        "algorithm 'sweep' is registered by entry point 'one = pytest_marl_algorithms:SWEEP' (group "
        "pytest_marl.algorithms) of distribution marl_one 1.0 and by entry point 'sweep = pytest_marl_algorithms:SWEEP'"
        " (group pytest_marl.algorithms) of distribution pytest-marl * and by entry point 'two = *) of distribution "
        "marl_two 1.0: the cases that use it fail until one of them is uninstalled or registers another name"
    )
    result.stdout.fnmatch_lines(["names registered twice (the cases that use them fail):", f"  {both}"])
    assert "broken registrations" not in result.stdout.str()
    run = pytester.runpytest("--marl-suite", "--marl-algorithms", "random,sweep", "--marl-eval-episodes", "20")
    run.assert_outcomes(passed=1, failed=1)  # random runs; no registration item fails the whole run
    run.stdout.fnmatch_lines(["*marl case sar-v0-sweep*", both])
    assert re.search(r"^sar-v0-random .* passed$", run.stdout.str(), re.MULTILINE)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        ("AlgorithmSpec(name='PPO', factory='a:b')", "algorithm name 'PPO' is not valid"),
        ("AlgorithmSpec(name='ppo', factory='nocolon')", "factory of 'ppo' must be a 'package.module:attribute'"),
        ("ScenarioSpec(id='sar', parallel_env='a:b')", "scenario id 'sar' is not valid"),
    ],
)
def test_bad_specs_say_what_is_valid(call: str, message: str) -> None:
    from pytest_marl.spec import AlgorithmSpec, ScenarioSpec  # noqa: F401  (used by eval)

    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        eval(call)


OUTSIDE_PACKAGE = '''
from pytest_marl import ScenarioSpec
from pytest_marl.spec import AlgorithmSpec

# an outside team's own scenario, under the name MPE's simple_spread is known by (the built-in example is
# example-mpe-spread-v0): here a small sar-v0 grid, so that it runs fast
SCENARIO = ScenarioSpec(
    id="mpe-spread-v0",
    parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
    params={"grid_width": 5, "grid_height": 5, "episode_length": 15},
    description="the outside team's spread",
)


class OldApiLearner:
    """Reports with run.checkpoint(episodes_done, policy), the form before budgets moved to steps."""

    @staticmethod
    def suggest(trial):
        return {}

    def __init__(self, scenario, hyperparameters, seed):
        from pytest_marl_algorithms.random_policy import RandomAlgorithm

        self.inner = RandomAlgorithm(scenario, {}, seed)

    def train(self, run):
        done = 0
        while True:
            done += 8
            if run.checkpoint(done, self.policy()):
                return

    def policy(self):
        return self.inner.policy()


ALGORITHM = AlgorithmSpec(name="old_api", factory="marl_outside:OldApiLearner", description="reports episodes")
'''


def test_an_outside_package_with_an_examples_name_and_the_old_checkpoint_api_runs(pytester: pytest.Pytester) -> None:
    """What an outside team publishes: a scenario named like a built-in example (``mpe-spread-v0``) is theirs, and
    their learner on the deprecated ``run.checkpoint`` still trains, with a warning that says what to write."""
    site = pytester.mkdir("site")
    (site / "marl_outside.py").write_text(OUTSIDE_PACKAGE)
    fake_distribution(
        site,
        "marl_outside",
        """
        [pytest_marl.scenarios]
        spread = marl_outside:SCENARIO
        [pytest_marl.algorithms]
        old_api = marl_outside:ALGORITHM
        """,
    )
    pytester.syspathinsert(site)
    listing = pytester.runpytest("--marl-list")
    listing.stdout.fnmatch_lines(["  mpe-spread-v0 *the outside team's spread*"])
    assert "registered twice" not in listing.stdout.str() and "broken registrations" not in listing.stdout.str()
    pytester.makepyfile(
        test_theirs="""
        from pytest_marl import get_scenario
        from pytest_marl.testing import check_scenario

        def test_their_spec_is_the_one_checked():
            assert get_scenario("mpe-spread-v0").spec.description == "the outside team's spread"
            assert "check_parallel_api" in check_scenario("mpe-spread-v0", max_examples=2)
        """
    )
    args = ["--marl-suite", "--marl-budget", "smoke", "--marl-hpo", "random", "--marl-eval-episodes", "20"]
    result = pytester.runpytest(*args, "--marl-scenarios", "mpe-spread-v0", "--marl-algorithms", "old_api")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(
        [
            "*DeprecationWarning: run.checkpoint(episodes_done, policy) is deprecated and will be removed in "
            "pytest-marl 0.3.0: after every batch, call run.collected(policy, steps=*"
        ]
    )
    assert re.search(r"^mpe-spread-v0-old_api-random .* passed$", result.stdout.str(), re.MULTILINE)


def test_a_missing_module_of_an_installed_package_is_not_called_a_missing_package() -> None:
    from pytest_marl.spec import resolve

    with pytest.raises(ImportError, match=r"the installed package 'pytest_marl_scenarios' has no module "):
        resolve("pytest_marl_scenarios.renamed:SPEC", what="scenario 'x-v0'")
    with pytest.raises(ImportError, match=r"is the package that provides it installed \(pip install not-here\)"):
        resolve("not_here.module:SPEC", what="scenario 'x-v0'")
