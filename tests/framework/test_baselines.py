"""Baseline files: round trip, provenance, clear errors, and no silent comparison across versions or budgets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pytest_marl.baselines import Baseline, baseline_path, load, mismatch, provenance, save


def example(**changes) -> Baseline:
    values = dict(
        case="sar-v0-sweep",
        scenario="sar-v0",
        algorithm="sweep",
        hpo=None,
        budget="smoke",
        samples={"rewards": [19.25, 0.5], "lengths": [51, 70], "successes": [1, 0]},
        summary={"mean_episode_reward": 9.875},
        provenance=provenance(seed=0),
    )
    return Baseline(**{**values, **changes})


def test_round_trip_is_reviewable_json(tmp_path: Path) -> None:
    path = save(example(), tmp_path)
    assert path == baseline_path(tmp_path, "sar-v0-sweep", "smoke") == tmp_path / "sar-v0-sweep@smoke.json"
    data = json.loads(path.read_text())
    assert data["format"] == 1 and data["samples"]["lengths"] == [51, 70]
    back = load(path)
    assert back == example(provenance=back.provenance)
    assert back.samples_for("success_rate") == [1, 0]
    assert set(back.provenance) == {"seed", "versions", "git_commit", "machine", "recorded"}
    assert back.provenance["versions"]["torch"]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "is not valid JSON"),
        ('{"format": 99}', "has format 99, this pytest-marl reads format 1"),
        ('{"format": 1, "case": "x"}', "lacks algorithm, budget, hpo, provenance, samples, scenario, summary"),
    ],
)
def test_a_broken_file_is_one_sentence_naming_it(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "sar-v0-sweep@smoke.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=message) as error:
        load(path)
    assert str(path) in str(error.value)


def test_bad_samples_are_rejected(tmp_path: Path) -> None:
    path = save(example(samples={"rewards": ["x"], "lengths": [1], "successes": [1]}), tmp_path)
    with pytest.raises(ValueError, match=r"samples\['rewards'\] must be a list of numbers"):
        load(path)


def test_mismatches_are_reported_never_compared() -> None:
    baseline = example()
    assert mismatch(baseline, "sar-v0-sweep", "sar-v0", "smoke") is None
    assert mismatch(baseline, "sar-v0-sweep", "sar-v1", "smoke") == (
        "baseline of sar-v0-sweep was recorded on scenario sar-v0, not sar-v1"
    )
    assert "recorded at budget 'smoke', not 'paper'" in mismatch(baseline, "sar-v0-sweep", "sar-v0", "paper")
