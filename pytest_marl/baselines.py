"""Stored baselines: one small, human-reviewable JSON file per case and budget (a building block of issue 4).

A baseline keeps the per-episode samples the gate compares (``pytest_marl.gate``), the summary a reviewer reads, and
the provenance of the run that made it (seed, package versions, git commit, machine). Files are written atomically
and read as JSON only: nothing is ever unpickled. A baseline recorded for another scenario version or budget is
never compared silently: ``mismatch`` says what differs.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from .files import write_json_atomically

FORMAT = 1
"""Bumped when the file layout changes; a file of another format is reported, not read."""

SAMPLE_KEYS = {"mean_episode_reward": "rewards", "mean_episode_length": "lengths", "success_rate": "successes"}
"""Which stored samples each gated metric is computed from."""


@dataclasses.dataclass
class Baseline:
    case: str
    scenario: str
    algorithm: str
    hpo: str | None
    budget: str
    samples: dict[str, list[float]]
    """``rewards``, ``lengths`` and ``successes`` (0/1) of every evaluation episode."""
    summary: dict[str, Any]
    provenance: dict[str, Any]

    def samples_for(self, metric: str) -> list[float]:
        return self.samples[SAMPLE_KEYS[metric]]


def baseline_path(root: str | Path, case_id: str, budget: str) -> Path:
    """``baselines/sar-v0-sweep@smoke.json``: the scenario's version is part of the case id."""
    return Path(root) / f"{case_id}@{budget}.json"


def save(baseline: Baseline, root: str | Path) -> Path:
    return write_json_atomically(
        baseline_path(root, baseline.case, baseline.budget), {"format": FORMAT, **dataclasses.asdict(baseline)}
    )


def load(path: str | Path) -> Baseline:
    """Read one baseline file; anything malformed is one sentence naming the file and what is wrong."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"baseline {path} is not valid JSON ({exc}); restore it from version control") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ValueError(f"baseline {path} has format {found!r}, this pytest-marl reads format {FORMAT}; re-record it")
    fields = {f.name for f in dataclasses.fields(Baseline)}
    missing = sorted(fields - set(data))
    if missing:
        raise ValueError(f"baseline {path} lacks {', '.join(missing)}; re-record it")
    baseline = Baseline(**{name: data[name] for name in fields})
    for key in SAMPLE_KEYS.values():
        values = baseline.samples.get(key)
        if not isinstance(values, list) or not all(isinstance(v, (int, float)) for v in values):
            raise ValueError(f"baseline {path}: samples[{key!r}] must be a list of numbers")
    return baseline


def mismatch(baseline: Baseline, case_id: str, scenario_id: str, budget: str) -> str | None:
    """Why ``baseline`` must not be compared with this case, or None when it may."""
    if baseline.scenario != scenario_id:
        return f"baseline of {case_id} was recorded on scenario {baseline.scenario}, not {scenario_id}"
    if baseline.budget != budget:
        return f"baseline of {case_id} was recorded at budget {baseline.budget!r}, not {budget!r}"
    if baseline.case != case_id:
        return f"baseline file names case {baseline.case}, not {case_id}"
    return None


def provenance(seed: int, root: str | Path | None = None) -> dict[str, Any]:
    """What is needed to reproduce a result: seed, versions, git commit (when available), machine, time."""
    versions = {}
    for name in ("pytest-marl", "torch", "torchrl", "tensordict", "optuna", "pettingzoo", "pytest"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "seed": seed,
        "versions": versions,
        "git_commit": commit,
        "machine": f"{platform.system()} {platform.machine()}, Python {platform.python_version()}",
        "recorded": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
