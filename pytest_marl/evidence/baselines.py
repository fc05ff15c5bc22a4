"""Stored baselines: one small, human-reviewable JSON file per case and budget, ``baselines/<case>@<budget>.json``.

A baseline keeps the samples the gate compares (``pytest_marl.evidence.gate``), the summary a reviewer reads, and the
provenance of the run that made it (seed, package versions, git commit, machine). Samples are per evaluation
episode for a reference policy (``unit = "episode"``) and per HPO trial for a learner (``unit = "trial"``): a
re-run of a learner with another seed trains other networks, so its independent units are its trials, not the
episodes of one trained policy. Files are written atomically and read as JSON only: nothing is ever unpickled.
A learner's baseline also keeps ``final``: one sample per **re-training seed** of the best trial (that seed's mean
over its final evaluation episodes, each seed on episodes of its own), which the gate compares as a second family
of training runs where both sides have two or more (budgets with ``retrain_seeds >= 2``). A baseline recorded for
another scenario version, scenario parameters, budget or unit is never compared silently: ``mismatch`` says what
differs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import re
import subprocess
import time
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from ..core import topics
from ..core.files import write_bytes_atomically
from ..core.metrics import GATED, TEAM_PREFIX, episode_value, lookup, team_metric

FORMAT = 1
"""Bumped when the file layout changes; a file of another format is reported, not read."""

SAMPLE_KEYS = {metric.name: metric.sample_key for metric in GATED}
"""Which stored samples each gated metric is computed from."""


def episode_samples(
    rewards: Any, lengths: Any, successes: Any, teams: Mapping[str, Any] | None = None
) -> dict[str, list[float]]:
    """The gate's samples of one evaluation, one per episode (success as 0/1; ``teams``: each team's returns)."""
    samples = {"rewards": list(rewards), "lengths": list(lengths), "successes": [int(s) for s in successes]}
    return samples | {team_metric(team).sample_key: list(returns) for team, returns in (teams or {}).items()}


def trial_samples(summaries: Any) -> dict[str, list[float]]:
    """The gate's samples of an HPO study, one per trial (a training run): each trial's evaluation means, and their
    standard errors under ``<key>_se`` (the trials share their evaluation episodes, and the gate counts that)."""
    summaries = list(summaries)
    samples = {key: [summary[metric] for summary in summaries] for metric, key in SAMPLE_KEYS.items()}
    named = summaries[0] if summaries else {}
    teams = [lookup(key) for key in named if key.startswith(TEAM_PREFIX) and not key.endswith("_se")]
    teams = [m for m in teams if all(m.name in summary for summary in summaries)]
    for metric in teams:  # each team's return, for a scenario that declares teams
        samples[metric.sample_key] = [summary[metric.name] for summary in summaries]
    for metric in (*GATED, *teams):
        if all(metric.se_key in summary for summary in summaries):
            samples[f"{metric.sample_key}_se"] = [summary[metric.se_key] for summary in summaries]
    return samples


def final_samples(episodes: Any) -> dict[str, list[float]]:
    """The gate's samples of a learner's re-training, one per seed: the means of that seed's final episodes
    (``/evaluation/episode`` messages with their ``retrain`` index). No standard errors: each seed is evaluated on
    episodes of its own, so the spread over seeds already holds the episodes' noise."""
    by_seed: dict[int, list[dict[str, Any]]] = {}
    for episode in episodes:
        by_seed.setdefault(int(episode.get("retrain", 0)), []).append(episode)
    if not by_seed:
        return {}
    first = next(iter(by_seed.values()))[0]
    teams = tuple(team_metric(team) for team in first.get("teams", {}))
    return {
        metric.sample_key: [
            math.fsum(float(episode_value(metric, e)) for e in seed) / len(seed) for _, seed in sorted(by_seed.items())
        ]
        for metric in (*GATED, *teams)
    }


@dataclasses.dataclass
class Baseline:
    case: str
    scenario: str
    algorithm: str
    hpo: str | None
    budget: str
    samples: dict[str, list[float]]
    """``rewards``, ``lengths`` and ``successes`` of every unit: per episode (success 0/1) or per trial (means)."""
    summary: dict[str, Any]
    provenance: dict[str, Any]
    unit: str = "episode"
    """What one sample is: ``episode`` (reference policies) or ``trial`` (learners: one HPO trial's means)."""
    scenario_params: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The scenario's parameter overrides when recorded (a changed default is a mismatch, not a regression)."""
    variations: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Robustness variations (``pytest_marl.run.robustness``): each ``overrides`` with its per-episode ``rewards``,
    ``lengths`` and ``successes``; the same seed draws the same variations, so each is compared with its own."""
    final: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    """A learner's re-trained best, one sample per re-training seed (``final_samples``); empty for a reference
    policy and in baselines recorded before the gate compared it."""

    def samples_for(self, metric: str) -> list[float]:
        return self.samples[SAMPLE_KEYS[metric]]


def from_log(log: Any) -> Baseline:
    """The baseline a finished case log stands for (``pytest_marl.logs.CaseLog``): what ``--marl-save-baselines``
    writes, and what ``python -m pytest_marl baselines RUN_DIR`` promotes from a run's logs (a CI artifact, say)."""
    info = log.info()
    summaries = log.topic(topics.SUMMARY)
    if log.status != "complete" or not summaries or summaries[-1].get("verdict") == "error" or "case" not in info:
        raise ValueError(
            f"{log.path} is not the log of a finished case (status {log.status!r}); only a complete run's log "
            "can become a baseline"
        )
    summary = summaries[-1]
    final: dict[str, list[float]] = {}
    if info.get("learns"):
        unit, samples = "trial", trial_samples(trial["summary"] for trial in log.topic(topics.TRIAL))
        final = final_samples(log.topic(topics.EPISODE))
    else:
        episodes = list(log.topic(topics.EPISODE))
        unit = "episode"
        named = episodes[0].get("teams", {}) if episodes else {}
        teams = {team: [e["teams"][team] for e in episodes] for team in named}
        samples = episode_samples(
            (e["reward"] for e in episodes), (e["length"] for e in episodes), (e["found"] for e in episodes), teams
        )
    scalars = {
        key: value
        for key, value in summary.items()
        if key.startswith(("mean_", "success_", "trials", "episodes", "best_trial", "reference_", TEAM_PREFIX))
        and (isinstance(value, (int, float)) or (isinstance(value, list) and key.startswith("reference_seeds_")))
        and not isinstance(value, bool)
    }
    return Baseline(
        case=info["case"],
        scenario=info["scenario"],
        algorithm=info["algorithm"],
        hpo=info["hpo"],
        budget=info["budget"],
        samples=samples,
        summary=scalars,
        provenance={**log.info("provenance"), "log": log.path.name},
        unit=unit,
        scenario_params=info.get("scenario_params", {}),
        variations=[
            {"overrides": v["overrides"], **{key: v[key] for key in SAMPLE_KEYS.values()}}
            for v in log.topic(topics.VARIATION)
            if "rewards" in v
        ],
        final=final,
    )


def variation_key(overrides: Any) -> str:
    """How a robustness variation is matched with its baseline: its overrides as canonical JSON."""
    return json.dumps(overrides, sort_keys=True)


def baseline_path(root: str | Path, case_id: str, budget: str) -> Path:
    """``baselines/sar-v0-sweep@smoke.json``: the scenario's version is part of the case id."""
    return Path(root) / f"{case_id}@{budget}.json"


def save(baseline: Baseline, root: str | Path) -> Path:
    """Write the baseline atomically, laid out for review: one line per sample list, so a diff shows what moved."""
    data = {"format": FORMAT, **dataclasses.asdict(baseline)}
    data["samples"] = {k: [_rounded(v) for v in values] for k, values in data["samples"].items()}
    data["final"] = {k: [_rounded(v) for v in values] for k, values in data["final"].items()}
    for variation in data["variations"]:
        for key in SAMPLE_KEYS.values():
            variation[key] = [_rounded(v) for v in variation[key]]
    text = json.dumps(data, indent=2, sort_keys=True)
    # json's indent puts every number on its own line; fold flat lists of numbers back onto one line.
    text = re.sub(r"\[\s*\n\s*([-+0-9.eE,\s]*?)\s*\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text)
    return write_bytes_atomically(baseline_path(root, baseline.case, baseline.budget), (text + "\n").encode())


def _rounded(value: float) -> float | int:
    return round(value, 6) if isinstance(value, float) else value  # ints stay ints; the loader rejects the rest


def load(path: str | Path) -> Baseline:
    """Read one baseline file; anything malformed is one ValueError sentence naming the file, the field, what it
    holds and what is valid (the gate reports it as a broken baseline)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"baseline {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); a baseline is a JSON file written "
            "by --marl-save-baselines: restore it from version control or re-record it"
        ) from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"baseline {path} is not valid JSON ({exc}); restore it from version control") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ValueError(f"baseline {path} has format {found!r}, this pytest-marl reads format {FORMAT}; re-record it")
    fields = {f.name for f in dataclasses.fields(Baseline)}
    required = {
        f.name
        for f in dataclasses.fields(Baseline)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }
    missing = sorted(required - set(data))
    if missing:
        raise ValueError(f"baseline {path} lacks {', '.join(missing)}; re-record it")
    baseline = Baseline(**{name: data[name] for name in fields if name in data})
    where = f"baseline {path}"
    for name in ("case", "scenario", "algorithm", "budget"):
        _expect(isinstance(getattr(baseline, name), str), where, name, getattr(baseline, name), "a string")
    _expect(baseline.hpo is None or isinstance(baseline.hpo, str), where, "hpo", baseline.hpo, "a string or null")
    for name in ("summary", "provenance", "scenario_params"):
        _expect(isinstance(getattr(baseline, name), dict), where, name, getattr(baseline, name), "an object")
    if baseline.unit not in ("episode", "trial"):
        raise ValueError(f"{where}: unit must be 'episode' or 'trial' (got {baseline.unit!r})")
    _check_samples(baseline.samples, where, "samples")
    if baseline.final != {}:
        _check_samples(baseline.final, where, "final")
    _expect(isinstance(baseline.variations, list), where, "variations", baseline.variations, "a list of objects")
    for index, variation in enumerate(baseline.variations):
        field = f"variations[{index}]"
        _expect(isinstance(variation, dict), where, field, variation, "an object with overrides and samples")
        overrides = variation.get("overrides")
        _expect(isinstance(overrides, dict), where, f"{field}.overrides", overrides, "an object of scenario parameters")
        _check_samples(variation, where, field)
    return baseline


def _expect(ok: bool, where: str, field: str, value: Any, valid: str) -> None:
    if not ok:
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
        raise ValueError(f"{where}: {field} must be {valid} (got {shown}); re-record it with --marl-save-baselines")


def _check_samples(samples: Any, where: str, field: str) -> None:
    """``rewards``, ``lengths`` and ``successes``: lists of finite numbers (successes in 0..1) of one length; and
    their standard errors (``rewards_se``...: finite numbers >= 0), where a learner's baseline has them."""
    keys = list(SAMPLE_KEYS.values())
    _expect(isinstance(samples, dict), where, field, samples, f"an object with {', '.join(keys)}")
    present = keys + [f"{key}_se" for key in keys if f"{key}_se" in samples]
    lengths = set()
    for key in present:
        values = samples.get(key)
        name = f"{field}.{key}" if field != "samples" else f"samples[{key!r}]"
        _expect(isinstance(values, list), where, name, values, "a list of numbers")
        for index, value in enumerate(values):
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            _expect(number, where, f"{name}[{index}]", value, "a number")
            _expect(math.isfinite(value), where, f"{name}[{index}]", value, "a finite number")
            if key == "successes":
                _expect(0 <= value <= 1, where, f"{name}[{index}]", value, "a number in 0..1")
            if key.endswith("_se"):
                _expect(value >= 0, where, f"{name}[{index}]", value, "a standard error, a number >= 0")
        lengths.add(len(values))
    if len(lengths) > 1:
        counts = ", ".join(f"{key} {len(samples[key])}" for key in present)
        raise ValueError(
            f"{where}: {field} must hold one value per episode or trial in each of {', '.join(present)} "
            f"(got {counts}); re-record it with --marl-save-baselines"
        )


def mismatch(
    baseline: Baseline,
    case_id: str,
    scenario_id: str,
    budget: str,
    unit: str | None = None,
    scenario_params: dict[str, Any] | None = None,
) -> str | None:
    """Why ``baseline`` must not be compared with this case, or None when it may."""
    if baseline.scenario != scenario_id:
        return f"baseline of {case_id} was recorded on scenario {baseline.scenario}, not {scenario_id}"
    if baseline.budget != budget:
        return f"baseline of {case_id} was recorded at budget {baseline.budget!r}, not {budget!r}"
    if baseline.case != case_id:
        return f"baseline file names case {baseline.case}, not {case_id}"
    if unit is not None and baseline.unit != unit:
        return f"baseline of {case_id} holds one sample per {baseline.unit}, this case gives one per {unit}"
    if scenario_params is not None and _plain(baseline.scenario_params) != _plain(scenario_params):
        return (
            f"baseline of {case_id} was recorded with scenario parameters {baseline.scenario_params}, "
            f"now {scenario_params}"
        )
    return None


def _plain(value: Any) -> Any:
    """Tuples and lists compare equal once a value has been through JSON."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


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


def case_samples(case: Any, outcome: Any) -> tuple[str, dict[str, list[float]]]:
    """The gate's samples: per evaluation episode for a reference policy, per HPO trial for a learner."""
    if case.algorithm.learns:
        return "trial", trial_samples(t.summary for t in outcome.trials)
    evaluation = outcome.evaluation
    return "episode", episode_samples(evaluation.rewards, evaluation.lengths, evaluation.successes, evaluation.teams)
