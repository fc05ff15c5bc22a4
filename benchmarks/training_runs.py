"""Training runs for the benchmarks, run as the suite runs them: each run in a plain process of its own, its result
written as it ends, the same command resuming what is missing.

- **A plain process per run** (``multiprocessing`` spawn, not a ``Pool``): a pool's workers are daemonic and a daemonic
  process may not start children, so a pool cannot run the learners that start actor processes (``a3c``, ``appo``,
  ``impala``, the Ape-X ``dqn``: ``AssertionError: daemonic processes are not allowed to have children``).
- **One JSON file per run** in ``folder``, written atomically when the run ends (``pytest_marl.core.files``): a run that
  crashes loses itself, not the runs already done, and its error is printed with its key.
- **Resume**: a run whose file is already in ``folder`` is not started again, so re-running the same command after an
  interruption or a crash trains only what is missing (delete a file to train that run again).

A job is any picklable value with a ``key`` (a file-name-safe string naming the run) handed to a module-level function
of the calling script; that function returns the run's result as a JSON-able dict.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def run_key(algorithm: str, seed: int, *depends_on: object) -> str:
    """A run's file name: its algorithm and seed, and a digest of everything else its result depends on (changes
    to the defaults, steps, evaluation episodes, ...), so that another configuration is never taken for it."""
    digest = hashlib.sha256(json.dumps(list(depends_on)).encode()).hexdigest()[:10]
    return f"{algorithm}-seed{seed}-{digest}"


def result_path(folder: Path, key: str) -> Path:
    return Path(folder) / f"{key}.json"


def _child(work: Callable[[Any], dict], job: Any, path: str) -> None:
    """One run in its own process: its result to ``path`` when it ends; on an error, the traceback and exit code 1."""
    from pytest_marl.core.files import jsonable, write_bytes_atomically

    try:
        result = work(job)
    except BaseException:
        traceback.print_exc()
        sys.stderr.flush()
        raise SystemExit(1) from None
    write_bytes_atomically(path, (json.dumps(jsonable(result), indent=1) + "\n").encode())


def run_jobs(
    work: Callable[[Any], dict],
    jobs: Sequence[Any],
    folder: Path,
    *,
    processes: int = 1,
    poll_seconds: float = 0.5,
) -> tuple[list[dict], list[str]]:
    """Run each job of ``jobs`` whose result file is not in ``folder`` yet, at most ``processes`` at a time, each in a
    plain process of its own; return every job's result found in ``folder`` (in job order) and the keys of the jobs
    that failed. Progress (runs done, failed, time so far, a rough time left) goes to stderr as each run ends."""
    if processes < 1:
        raise ValueError(f"processes must be >= 1 (got {processes})")
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"two jobs share a key: {sorted(k for k in set(keys) if keys.count(k) > 1)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    todo = [job for job in jobs if not result_path(folder, job.key).is_file()]
    kept = len(jobs) - len(todo)
    if kept:
        print(f"resuming from {folder}: {kept} of {len(jobs)} runs already there", file=sys.stderr, flush=True)
    context = multiprocessing.get_context("spawn")
    running: dict[str, Any] = {}
    failed: list[str] = []
    done = 0
    started = time.monotonic()
    pending = list(todo)
    while pending or running:
        while pending and len(running) < processes:
            job = pending.pop(0)
            process = context.Process(target=_child, args=(work, job, str(result_path(folder, job.key))), name=job.key)
            process.start()
            running[job.key] = process
        time.sleep(poll_seconds)
        for key, process in list(running.items()):
            if process.is_alive():
                continue
            process.join()
            del running[key]
            if process.exitcode != 0 or not result_path(folder, key).is_file():
                failed.append(key)
                print(f"run {key} failed (exit code {process.exitcode}); its error is above", file=sys.stderr)
            else:
                done += 1
            finished = done + len(failed)
            elapsed = time.monotonic() - started
            left = elapsed / finished * (len(todo) - finished)
            print(
                f"[{finished}/{len(todo)} runs ended, {len(failed)} failed] {key} after {elapsed / 60:.1f} min; "
                f"about {left / 60:.0f} min left",
                file=sys.stderr,
                flush=True,
            )
    results = [json.loads(result_path(folder, k).read_text()) for k in keys if result_path(folder, k).is_file()]
    return results, failed
