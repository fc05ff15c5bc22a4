"""A third-party algorithm package registered by entry point, exactly as a user's installed package would be."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

SITE = Path(__file__).parent.parent / "data" / "site"


@pytest.fixture
def installed(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    # What `pip install marl-thirdparty` leaves behind: the package and its .dist-info on sys.path.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(SITE), os.environ.get("PYTHONPATH")])))


def test_appears_in_collect_only_with_an_hpo_axis(pytester: pytest.Pytester, installed: None) -> None:
    result = pytester.runpytest_subprocess("--marl-suite", "--collect-only", "-q")
    result.stdout.fnmatch_lines(
        ["pytest-marl::case[[]sar-v0-greedy_hr-basha[]]", "pytest-marl::case[[]sar-v0-greedy_hr-random[]]"]
    )
    listing = pytester.runpytest_subprocess("--marl-list")
    listing.stdout.fnmatch_lines(["  greedy_hr *third-party test learner*[[]learning[]]"])


def test_runs_through_hpo_end_to_end(pytester: pytest.Pytester, installed: None) -> None:
    result = pytester.runpytest_subprocess("--marl-suite", "--marl-algorithms", "greedy_hr", "--marl-hpo", "basha")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["*HPO trials*", "sar-v0-greedy_hr-basha * 4 * #*"])
    assert re.search(r"sar-v0-greedy_hr-basha\s+\d+\.\d+ ± \d+\.\d+", result.stdout.str())
