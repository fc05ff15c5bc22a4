"""Baseline files: round trip, provenance, clear errors, and no silent comparison across versions or budgets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pytest_marl.evidence.baselines import Baseline, baseline_path, load, mismatch, provenance, save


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
    with pytest.raises(ValueError, match=r"samples\['rewards'\]\[0\] must be a number \(got 'x'\)"):
        load(path)


def test_mismatches_are_reported_never_compared() -> None:
    baseline = example()
    assert mismatch(baseline, "sar-v0-sweep", "sar-v0", "smoke") is None
    assert mismatch(baseline, "sar-v0-sweep", "sar-v1", "smoke") == (
        "baseline of sar-v0-sweep was recorded on scenario sar-v0, not sar-v1"
    )
    assert "recorded at budget 'smoke', not 'paper'" in mismatch(baseline, "sar-v0-sweep", "sar-v0", "paper")


def _case_log(path: Path, learns: bool, status_summary: str = "passed"):
    from pytest_marl.logs import CaseLogWriter

    info = {
        "case": "sar-v0-x-basha" if learns else "sar-v0-x",
        "scenario": "sar-v0",
        "scenario_params": {"grid_width": 8},
        "algorithm": "x",
        "hpo": "basha" if learns else None,
        "learns": learns,
        "budget": "smoke",
    }
    with CaseLogWriter(path, metadata={"case": info, "provenance": provenance(seed=3)}) as log:
        for number, reward in enumerate([1.5, 2.5, 0.5]):
            summary = {"mean_episode_reward": reward, "mean_episode_length": 70 - reward, "success_rate": reward / 10}
            log.write("/hpo/trial", {"number": number, "summary": summary})
        for episode, (length, reward, retrain) in enumerate([(70, 0.0, 0), (20, 50.0, 1), (30, 40.0, 1)]):
            log.write(
                "/evaluation/episode",
                {"episode": episode, "retrain": retrain, "length": length, "reward": reward, "found": length < 70},
            )
        log.write("/case/summary", {"verdict": status_summary, "mean_episode_reward": 25.0, "misses": []})
    return path


def test_a_finished_log_becomes_a_baseline_of_the_right_unit(tmp_path: Path) -> None:
    from pytest_marl.evidence.baselines import from_log
    from pytest_marl.logs import read_log

    learner = from_log(read_log(_case_log(tmp_path / "l.mcap", learns=True)))
    assert learner.unit == "trial" and learner.case == "sar-v0-x-basha" and learner.hpo == "basha"
    assert learner.samples == {
        "rewards": [1.5, 2.5, 0.5],
        "lengths": [68.5, 67.5, 69.5],
        "successes": [0.15, 0.25, 0.05],
    }
    # the re-trained best: one sample per re-training seed, that seed's mean over its own final episodes
    assert learner.final == {"rewards": [0.0, 45.0], "lengths": [70.0, 25.0], "successes": [0.0, 1.0]}
    assert learner.scenario_params == {"grid_width": 8} and learner.provenance["seed"] == 3
    assert learner.summary == {"mean_episode_reward": 25.0}
    assert load(save(learner, tmp_path / "b")) == learner
    reference = from_log(read_log(_case_log(tmp_path / "r.mcap", learns=False)))
    assert reference.unit == "episode" and reference.hpo is None and reference.final == {}
    assert reference.samples == {"rewards": [0.0, 50.0, 40.0], "lengths": [70, 20, 30], "successes": [0, 1, 1]}
    assert load(save(reference, tmp_path / "b")) == reference


def test_an_unfinished_log_is_refused(tmp_path: Path) -> None:
    from pytest_marl.evidence.baselines import from_log
    from pytest_marl.logs import read_log

    with pytest.raises(ValueError, match="is not the log of a finished case"):
        from_log(read_log(_case_log(tmp_path / "e.mcap", learns=False, status_summary="error")))
