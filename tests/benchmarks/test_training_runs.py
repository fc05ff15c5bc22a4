"""``benchmarks/training_runs.py``: each run a plain process (so a learner may start actor processes), its result
written as it ends, a crash losing that run alone, and the same call resuming only what is missing."""

from __future__ import annotations

import dataclasses
import importlib
import json
import multiprocessing
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module")
def runs():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield importlib.import_module("training_runs")
    finally:
        sys.path.remove(str(BENCHMARKS))


@dataclasses.dataclass(frozen=True)
class Job:
    key: str
    value: int
    fail: bool = False


def _square(value: int, queue) -> None:
    queue.put(value * value)


def work_with_a_child(job: Job) -> dict:
    """What an asynchronous learner does: start a process of its own (a daemonic pool worker may not)."""
    if job.fail:
        raise RuntimeError(f"planted failure in {job.key}")
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    child = context.Process(target=_square, args=(job.value, queue))
    child.start()
    squared = queue.get(timeout=60)
    child.join()
    return {"key": job.key, "squared": squared}


def test_each_run_may_start_processes_and_writes_its_result_as_it_ends(runs, tmp_path):
    jobs = [Job("a", 2), Job("b", 3)]
    results, failed = runs.run_jobs(work_with_a_child, jobs, tmp_path, processes=2, poll_seconds=0.05)
    assert failed == []
    assert [r["squared"] for r in results] == [4, 9]
    assert json.loads((tmp_path / "b.json").read_text()) == {"key": "b", "squared": 9}


def test_a_crashed_run_loses_itself_alone_and_the_same_call_resumes_only_what_is_missing(runs, tmp_path, capfd):
    jobs = [Job("ok", 2), Job("broken", 3, fail=True), Job("also-ok", 4)]
    results, failed = runs.run_jobs(work_with_a_child, jobs, tmp_path, processes=1, poll_seconds=0.05)
    assert failed == ["broken"]
    assert [r["key"] for r in results] == ["ok", "also-ok"]
    assert "planted failure in broken" in capfd.readouterr().err
    (tmp_path / "ok.json").write_text(json.dumps({"key": "ok", "squared": "kept"}))  # a result already there
    fixed = [Job("ok", 2), Job("broken", 3), Job("also-ok", 4)]
    results, failed = runs.run_jobs(work_with_a_child, fixed, tmp_path, processes=2, poll_seconds=0.05)
    assert failed == []
    assert [r["squared"] for r in results] == ["kept", 9, 16]  # "ok" was not trained again
    assert "2 of 3 runs already there" in capfd.readouterr().err


def test_two_jobs_with_one_key_are_refused_before_anything_runs(runs, tmp_path):
    with pytest.raises(ValueError, match="two jobs share a key"):
        runs.run_jobs(work_with_a_child, [Job("a", 1), Job("a", 2)], tmp_path)
    assert list(tmp_path.iterdir()) == []
