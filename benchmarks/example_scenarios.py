"""Every built-in learner at the ``smoke`` budget on every example scenario: does it run, and where does it land
beside the random policy? Writes the table of docs/scenarios.md.

Run it from the repository root (measured here with -n 2: 5 to 15 minutes per MPE or Gymnasium example, KAZ far
longer; each scenario is one suite run)::

    python benchmarks/example_scenarios.py                      # run every example, write the table
    python benchmarks/example_scenarios.py --scenarios example-mpe-tag-v0
    python benchmarks/example_scenarios.py --table-only         # re-render from docs/example-smoke-runs.json

Each scenario runs as ``python -m pytest --marl-suite -m marl --marl-budget smoke --marl-scenarios <id> --marl-hpo
random -n 2`` (``-m marl``: the suite's cases, not the project's own tests; one HPO method per learner, ``random``:
``basha`` runs the same learners), then its case logs are read: each case's verdict, its re-trained best's mean
episode reward (for a scenario with teams, each team's return: the team the learner plays and the fixed
opponent's), and random's on the same scenario. One training run per learner (the budget's one re-training seed),
so the table shows that every learner trains and evaluates end to end on an env nobody here wrote, not which one
learns better. Results are kept per scenario in docs/example-smoke-runs.json as each run ends, so an interrupted run
keeps the scenarios it finished.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pytest_marl.core import topics  # noqa: E402
from pytest_marl.core.files import write_between_markers, write_bytes_atomically  # noqa: E402
from pytest_marl.core.metrics import TEAM_PREFIX  # noqa: E402
from pytest_marl.core.registry import default_registry  # noqa: E402
from pytest_marl.logs import read_run  # noqa: E402

RUNS = ROOT / "docs" / "example-smoke-runs.json"
PAGE = ROOT / "docs" / "scenarios.md"
BEGIN, END = "<!-- example-smoke-table: begin -->", "<!-- example-smoke-table: end -->"
"""The lines between these two in docs/scenarios.md are the table this script writes."""


def examples() -> list[str]:
    return sorted(sid for sid, spec in default_registry().scenarios.items() if "example" in spec.tags)


def run_scenario(scenario: str, workers: int) -> dict:
    """One suite run at ``smoke`` on ``scenario``; each case's row from its log."""
    with tempfile.TemporaryDirectory(prefix="marl-smoke-") as out:
        command = [sys.executable, "-m", "pytest", "--marl-suite", "-m", "marl", "--marl-budget", "smoke"]
        command += ["--marl-scenarios", scenario, "--marl-hpo", "random", f"--marl-output={out}"]
        command += [f"--marl-baselines={Path(out) / 'baselines'}", "-p", "no:cacheprovider", "-q"]
        command += ["-n", str(workers)] if workers > 1 else ["-p", "no:xdist"]
        print("$", " ".join(command[1:]), flush=True)
        started = time.monotonic()
        finished = subprocess.run(command, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        seconds = time.monotonic() - started
        cases = {}
        for run in Path(out).iterdir():
            if run.name == "baselines":
                continue
            for case, log in read_run(run).items():
                summaries = log.topic(topics.SUMMARY)
                if summaries:
                    cases[case] = summaries[-1]
    rows = {case: _row(summary) for case, summary in sorted(cases.items())}
    return {"scenario": scenario, "exit": finished.returncode, "seconds": round(seconds), "cases": rows}


def _row(summary: dict) -> dict:
    keep = ("algorithm", "verdict", "seconds", "mean_episode_reward", "mean_episode_reward_se", "mean_episode_length")
    row = {key: summary.get(key) for key in keep}
    row["teams"] = {
        key.removeprefix(TEAM_PREFIX): [summary[key], summary.get(key + "_se")]
        for key in summary
        if key.startswith(TEAM_PREFIX) and not key.endswith("_se")
    }
    row["failures"] = summary.get("failures", [])
    row["error"] = summary.get("error")
    return row


def _pm(value, se) -> str:
    return "-" if value is None else f"{value:.2f} ± {se:.2f}" if se is not None else f"{value:.2f}"


def _shown(row: dict | None, opponents: dict) -> str:
    """The mean reward ± SE; for a scenario with teams, each team's return instead (the reward is the sum over the
    teams the learner plays), an opponent's marked."""
    if row is None or row.get("mean_episode_reward") is None:
        return "-"
    if not row["teams"]:
        return _pm(row["mean_episode_reward"], row["mean_episode_reward_se"])
    return ", ".join(
        f"{team}{' (opponent)' if team in opponents else ''} {_pm(*value)}" for team, value in row["teams"].items()
    )


def table(runs: dict) -> list[str]:
    lines = [
        "| scenario | learner | verdict | mean reward ± SE (or each team's return) | random's | mean length | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    registry = default_registry().scenarios
    for scenario, run in sorted(runs.items()):
        cases = run["cases"]
        random = next((row for row in cases.values() if row["algorithm"] == "random"), None)
        opponents = registry[scenario].opponents if scenario in registry else {}
        for _, row in sorted(cases.items(), key=lambda kv: (kv[1]["algorithm"] == "random", kv[0])):
            verdict = row["verdict"] + (f": {row['error']}" if row.get("error") else "")
            length = "-" if row.get("mean_episode_length") is None else f"{row['mean_episode_length']:.1f}"
            seconds = "-" if row.get("seconds") is None else f"{row['seconds']:.0f}"
            beside = "" if row is random else _shown(random, opponents)
            cells = [f"`{scenario}`", row["algorithm"], verdict, _shown(row, opponents), beside, length, seconds]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append(f"| `{scenario}` | (the run) | exit {run['exit']} | | | | {run['seconds']} |")
    return lines


def write_table(runs: dict) -> None:
    write_between_markers(PAGE, BEGIN, END, table(runs))
    print(f"wrote the table of {len(runs)} scenario(s) into {PAGE}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", help="comma-separated example ids (default: every registered example)")
    parser.add_argument("--workers", type=int, default=2, help="pytest-xdist workers per suite run (default 2)")
    parser.add_argument("--table-only", action="store_true", help=f"re-render the table from {RUNS.name}")
    args = parser.parse_args(argv)
    runs = json.loads(RUNS.read_text()) if RUNS.exists() else {}
    if not args.table_only:
        chosen = args.scenarios.split(",") if args.scenarios else examples()
        unknown = sorted(set(chosen) - set(examples()))
        if unknown:
            known = ", ".join(examples())
            parser.error(f"{', '.join(unknown)} is not a registered example scenario; the examples: {known}")
        for scenario in chosen:
            runs[scenario] = run_scenario(scenario, args.workers)
            write_bytes_atomically(RUNS, (json.dumps(runs, indent=1, sort_keys=True) + "\n").encode())
    for line in table(runs):
        print(line)
    write_table(runs)
    return 0 if all(run["exit"] == 0 for run in runs.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
