"""A third-party algorithm package registered by entry point, exactly as a user's installed package would be."""

from __future__ import annotations

import json
import os
import re
import statistics
import sys
import tomllib
from pathlib import Path

import pytest

SITE = Path(__file__).parent.parent / "data" / "site"


@pytest.fixture
def installed(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    # What `pip install marl-thirdparty` leaves behind: the package and its .dist-info on sys.path.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(SITE), os.environ.get("PYTHONPATH")])))


def test_appears_in_collect_only_with_an_hpo_axis(pytester: pytest.Pytester, installed: None) -> None:
    result = pytester.runpytest_subprocess("--marl-suite", "--marl-budget=smoke", "--collect-only", "-q")
    result.stdout.fnmatch_lines(
        ["pytest-marl::case[[]sar-v0-greedy_hr-basha[]]", "pytest-marl::case[[]sar-v0-greedy_hr-random[]]"]
    )
    listing = pytester.runpytest_subprocess("--marl-list")
    listing.stdout.fnmatch_lines(["  greedy_hr *third-party test learner*[[]learning, discrete actions only[]]"])


def test_runs_through_hpo_end_to_end(pytester: pytest.Pytester, installed: None) -> None:
    result = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget=smoke", "--marl-algorithms", "greedy_hr", "--marl-hpo", "basha"
    )
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["*HPO trials*", "sar-v0-greedy_hr-basha * 4 * #*"])
    assert re.search(r"sar-v0-greedy_hr-basha\s+\d+\.\d+ ± \d+\.\d+", result.stdout.str())


def table_rows(text: str) -> list[str]:
    """Rows of the results and trials tables (the baselines section's lines start with the case id and a colon)."""
    return [line for line in text.splitlines() if line.startswith("sar-v0-greedy_hr") and ": " not in line[:30]]


@pytest.mark.slow(seconds=40)
def test_hpo_results_do_not_depend_on_xdist(pytester: pytest.Pytester, installed: None) -> None:
    args = ["--marl-suite", "--marl-budget=smoke", "--marl-algorithms", "greedy_hr"]
    serial = pytester.runpytest_subprocess(*args)
    parallel = pytester.runpytest_subprocess(*args, "-n", "2")
    serial.assert_outcomes(passed=2)
    parallel.assert_outcomes(passed=2)
    assert len(table_rows(serial.stdout.str())) == 4  # two cases, in the results and the trials tables
    assert table_rows(serial.stdout.str()) == table_rows(parallel.stdout.str())
    parallel.stdout.fnmatch_lines(["[[]pytest-marl[]] sar-v0-greedy_hr-basha: trial 1/4 *best * s left"])


@pytest.mark.slow
def test_a_shared_rdb_storage_holds_every_study(pytester: pytest.Pytester, installed: None) -> None:
    import optuna

    url = f"sqlite:///{pytester.path / 'studies.db'}"
    result = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget=smoke", "--marl-algorithms", "greedy_hr", "-n", "2", "--marl-storage", url
    )
    result.assert_outcomes(passed=2)
    names = sorted(s.study_name.split("/")[-1] for s in optuna.get_all_study_summaries(url))
    # each case's study, and its re-training (one slot per re-training seed of the best trial)
    assert names == [
        "sar-v0-greedy_hr-basha",
        "sar-v0-greedy_hr-basha:final",
        "sar-v0-greedy_hr-random",
        "sar-v0-greedy_hr-random:final",
    ]


def test_a_bad_storage_url_is_a_usage_error(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("--marl-suite", "--marl-storage", "nosuchdb://x")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(
        [
            "ERROR: --marl-storage nosuchdb://x: cannot use it as an Optuna storage (Can't load plugin: "
            "sqlalchemy.dialects:nosuchdb); give the URL of a database this user can reach, such as *"
        ]
    )


SITE_HPO = Path(__file__).parent.parent / "data" / "site_hpo"


def test_a_third_party_hpo_method_registers_by_entry_point_and_tunes(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    # marl-hyperband (TPE + Optuna's HyperbandPruner) installed beside marl-thirdparty, as pip would leave them.
    paths = [str(SITE), str(SITE_HPO), os.environ.get("PYTHONPATH")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, paths)))
    listing = pytester.runpytest_subprocess("--marl-list")
    listing.stdout.fnmatch_lines(["HPO methods*", "  basha *", "  hyperband *HyperbandPruner*", "  random *"])
    collected = pytester.runpytest_subprocess(
        "--marl-suite", "--marl-budget=smoke", "--collect-only", "-q", "--marl-algorithms", "greedy_hr"
    )
    collected.stdout.fnmatch_lines(["*case[[]sar-v0-greedy_hr-basha[]]", "*case[[]sar-v0-greedy_hr-hyperband[]]"])
    pytester.makeconftest(
        """
        import marl_hyperband

        def pytest_sessionfinish(session):
            (session.config.rootpath / "made.txt").write_text(",".join(marl_hyperband.MADE))
        """
    )
    args = ["--marl-suite", "--marl-budget=smoke", "--marl-algorithms", "greedy_hr", "--marl-hpo", "hyperband"]
    args += ["--marl-log-dir", "logs"]
    result = pytester.runpytest_subprocess(*args)
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["sar-v0-greedy_hr-hyperband * 4 * #*"])
    # the study was built from the spec: its pruner once, its sampler once per trial slot (seeded by the slot)
    assert (pytester.path / "made.txt").read_text() == "pruner,sampler,sampler,sampler,sampler"
    from pytest_marl.evidence.paper_report import build_report

    report = build_report(pytester.path / "logs")
    assert [row.name for row in report.tables[0].rows] == ["Hyperband GREEDY_HR"]


@pytest.mark.slow(seconds=160)
def test_init_sets_a_project_up_so_that_its_ci_gates_its_learner(pytester: pytest.Pytester, installed: None) -> None:
    """docs/how-to/gate-in-ci.md's example: ``python -m pytest_marl init --scenarios sar-v0 --algorithms
    lab_ppo,random`` records the baselines at the ci budget and writes a threshold for the learner, between what it
    reached and the random policy on the same episodes; the project's CI command, the one the page gives, then fails
    a learner that stopped learning (its learning rate / 100, a units bug) on the threshold and on its baseline, and
    passes the unchanged reference beside it.

    That the unchanged learner passes is not re-run here: ``lab_ppo`` is ppo, repeatable under a seed, so its
    re-training is its baseline seed for seed (tests/algorithms/test_contract.py), which lies under the threshold
    (asserted below); the broken run shows that the CI command finds both the threshold and the baseline."""
    init = pytester.run(
        sys.executable, "-m", "pytest_marl", "init", "--scenarios", "sar-v0", "--algorithms", "lab_ppo,random"
    )
    assert init.ret == 0, init.stdout.str()[-2000:]
    settings = tomllib.loads((pytester.path / "pyproject.toml").read_text())["tool"]["pytest_marl"]
    assert settings["algorithms"] == ["lab_ppo", "random"]
    ((key, table),) = settings["thresholds"].items()
    assert key == "sar-v0-lab_ppo-defaults@ci"
    bound = float(table["mean_episode_length"].removeprefix("<="))
    baseline = json.loads((pytester.path / "baselines" / "sar-v0-lab_ppo-defaults@ci.json").read_text())
    reached = statistics.fmean(baseline["final"]["lengths"])
    assert len(baseline["final"]["lengths"]) == 5  # ci's baseline_seeds name the built-ins only
    assert reached < bound < baseline["summary"]["reference_mean_episode_length"] - 1, (reached, bound)

    pytester.makeconftest(
        "import marl_thirdparty.algorithm as lab\n"
        "lab.LabPPO.DEFAULTS = {**lab.LabPPO.DEFAULTS, 'learning_rate': lab.LabPPO.DEFAULTS['learning_rate'] / 100}\n"
    )
    broken = pytester.runpytest_subprocess("-n", "2", "--marl-suite", "-m", "marl", "--marl-strict-baselines")
    broken.assert_outcomes(passed=1, failed=1)
    broken.stdout.fnmatch_lines(
        [
            f"sar-v0-lab_ppo-defaults: threshold: mean_episode_length * missed threshold <= {bound:g} *",
            "sar-v0-lab_ppo-defaults: baseline: re-trained best: mean_episode_length regressed: *",
            f"sar-v0-lab_ppo-defaults * 5 * random * <= {bound:g} *",
        ],
        consecutive=False,
    )
    assert re.search(r"^sar-v0-random .* no significant change +passed$", broken.stdout.str(), re.MULTILINE)
