"""What a case log holds: its topics, their JSON schemas, its metadata records and its attachment.

One home for these names: the suite writes them, ``logs.read_log`` and ``logs.salvage`` read them, the baselines and
the paper report look messages up by them, and ``python -m pytest_marl topics`` prints this table as the reference.
Foxglove shows JSON messages (schema encoding ``jsonschema``) in its raw-message and plot panels; a scenario's
step-by-step replay topics (``/replay/episode_<k>/...``) carry the official Foxglove schemas of their own.
"""

from __future__ import annotations

from typing import Any

from .metrics import GATED

TRIAL = "/hpo/trial"
PROGRESS = "/training/progress"
EPISODE = "/evaluation/episode"
SUMMARY = "/case/summary"
VARIATION = "/robustness/variation"
FILTERED = "/robustness/filtered"
REPLAY_PREFIX = "/replay/episode_"
"""Topics of a scenario's replay: ``/replay/episode_<k>/<name>``, one group per recorded episode."""

CASE_METADATA = "case"
"""Metadata record of what the case is: case, scenario, scenario_params, algorithm, hpo, budget, seed, ..."""
PROVENANCE_METADATA = "provenance"
"""Metadata record of where it ran: package versions, git commit, machine, time."""
STATUS_METADATA = "pytest_marl"
"""Metadata record that says how the file was closed: complete, error, interrupted or salvaged."""
WEIGHTS_ATTACHMENT = "policy.pt"
"""Attachment holding the evaluated policy's ``state_dict`` (``torch.save``; read with ``logs.load_weights``)."""

_METRIC_PROPERTIES = {m.name: {"type": "number", "description": m.description} for m in GATED}

SCHEMAS: dict[str, dict[str, Any]] = {
    TRIAL: {
        "title": "pytest_marl.HpoTrial",
        "type": "object",
        "description": "one HPO trial, written as it ends",
        "properties": {
            "number": {"type": "integer"},
            "state": {"type": "string", "description": "complete or pruned"},
            "params": {"type": "object", "description": "Optuna's sampled values"},
            "hyperparameters": {"type": "object", "description": "what the algorithm was built with"},
            "value": {"type": ["number", "null"], "description": "the objective: mean episode reward"},
            "intermediate": {"type": "object", "description": "steps (or episodes) trained -> checkpoint score"},
            "summary": {"type": "object", "description": "the trial's evaluation: means and standard errors"},
            "episodes_trained": {"type": "integer"},
            "steps_trained": {"type": "integer", "description": "environment steps of training"},
            "steps_per_second": {"type": "number", "description": "training throughput, checkpoints included"},
            "seconds": {"type": "number"},
        },
    },
    PROGRESS: {
        "title": "pytest_marl.TrainingProgress",
        "type": "object",
        "description": "every checkpoint evaluation, during HPO and during the re-training of the best trial",
        "properties": {
            "phase": {"type": "string", "description": "hpo (a trial) or retrain (the best trial on a fresh seed)"},
            "trial": {"type": "integer"},
            "retrain": {"type": "integer"},
            "at": {
                "type": "integer",
                "description": "where training was: environment steps (episodes for an episodes-only budget)",
            },
            **_METRIC_PROPERTIES,
            "pruned": {"type": "boolean"},
        },
    },
    EPISODE: {
        "title": "pytest_marl.EvaluationEpisode",
        "type": "object",
        "description": "every final evaluation episode, with per-agent detail",
        "properties": {
            "episode": {"type": "integer"},
            "retrain": {
                "type": "integer",
                "description": "which re-training seed's policy played it (0 for references)",
            },
            "length": {"type": "integer"},
            "reward": {"type": "number"},
            "found": {"type": "boolean", "description": "terminated (every target verified) before truncation"},
            "teams": {
                "type": "object",
                "description": "each team's return (a scenario that declares teams); reward is the learner's teams'",
            },
            "agents": {
                "type": "object",
                "description": "per agent: its summed reward and its action counts ('actions'), or for continuous "
                "actions each entry's mean over the episode ('action_mean')",
            },
            "last": {"type": "boolean", "description": "the last episode of this evaluation"},
        },
    },
    VARIATION: {
        "title": "pytest_marl.RobustnessVariation",
        "type": "object",
        "description": "the evaluated policy on one generated scenario variation, with its per-episode samples",
        "properties": {
            "index": {"type": "integer"},
            "family": {"type": "string"},
            "overrides": {"type": "object", "description": "the scenario parameters this variation changes"},
            "misses": {"type": "array", "description": "thresholds it missed, one line each"},
            "error": {"type": "string", "description": "set when the variation broke the algorithm"},
            **_METRIC_PROPERTIES,
        },
    },
    FILTERED: {
        "title": "pytest_marl.RobustnessFiltered",
        "type": "object",
        "description": "a drawn variation the scenario rejected, with the scenario's reason",
    },
    SUMMARY: {
        "title": "pytest_marl.CaseSummary",
        "type": "object",
        "description": "the case's result row and verdict (passed, failed, error or interrupted)",
    },
}
"""The JSON schema of every topic the suite writes; a topic not listed gets a plain object schema."""


def schema_of(topic: str) -> dict[str, Any]:
    return SCHEMAS.get(topic, {"title": f"pytest_marl{topic.replace('/', '.')}", "type": "object"})


def reference() -> list[str]:
    """The log reference as Markdown lines (``python -m pytest_marl topics``): topics, metadata, attachment."""
    lines = ["| topic | schema | what |", "| --- | --- | --- |"]
    lines += [
        f"| `{topic}` | `{schema['title']}` | {schema.get('description', '')} |" for topic, schema in SCHEMAS.items()
    ]
    lines.append(
        f"| `{REPLAY_PREFIX}<k>/...` | the scenario's (Foxglove) | a replayed evaluation episode, step by step |"
    )
    lines += [
        "",
        f"Metadata records: `{CASE_METADATA}` (what the case is), `{PROVENANCE_METADATA}` (versions, commit, "
        f"machine, time), `{STATUS_METADATA}` (how the file was closed). Attachment: `{WEIGHTS_ATTACHMENT}` "
        "(the evaluated policy's weights; load with `pytest_marl.logs.load_weights`).",
    ]
    return lines


def declarations() -> list[str]:
    """What each registered scenario gates (``ScenarioSpec.metrics``; the case log's ``case`` metadata records it
    as ``metrics``), as ``python -m pytest_marl topics`` prints it after the topics."""
    from .metrics import declared, reported
    from .registry import default_registry

    lines = [
        "## Metrics each registered scenario gates",
        "",
        "A scenario with teams reports each team's return (`return_<team>`); its episode reward, the HPO objective, is "
        "the return of the teams the learner plays (a team that a fixed opponent plays is reported, never gated).",
        "",
        "| scenario | gated (which way is better) | reported only | teams (groups; who plays them) |",
    ]
    lines.append("| --- | --- | --- | --- |")
    for sid, spec in sorted(default_registry().scenarios.items()):
        gated = declared(spec)
        shown = ", ".join(f"{m.name} ({'higher' if m.higher_is_better else 'lower'})" for m in gated)
        if not spec.metrics:
            shown += " (declares none: the default)"
        rest = ", ".join(m.name for m in reported(spec) if m.name not in {g.name for g in gated}) or "-"
        teams = "; ".join(
            f"{team} ({', '.join(groups)}; {spec.opponents.get(team, 'the learner')})"
            for team, groups in spec.teams.items()
        )
        lines.append(f"| `{sid}` | {shown} | {rest} | {teams or 'one team'} |")
    return lines
