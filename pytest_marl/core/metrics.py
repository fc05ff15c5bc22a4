"""The metrics a case reports and gates: one table, read by evaluation, thresholds, the gate, baselines, robustness
checks, the case log's schemas and the reports.

Each metric has a direction (a shorter episode means the target was found sooner), a default minimum effect for the
regression gate in the metric's own units, the key of its samples in a baseline (``rewards``, ``lengths``,
``successes``: one per evaluation episode, or one per HPO trial) and the field of an ``/evaluation/episode`` message
it is computed from. A summary holds ``<name>`` and ``<name>_se``; a learner's also ``trials_<name>`` and
``trials_<name>_se`` (the mean over its HPO trials, the paper's Table 3 view).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any


@dataclasses.dataclass(frozen=True, kw_only=True)
class Metric:
    name: str
    higher_is_better: bool
    """Direction: whether a larger value is an improvement."""
    min_effect: float
    """The gate's default minimum effect in the metric's units: smaller differences never fail a case."""
    sample_key: str
    """Key of its samples in a baseline and in the gate's inputs."""
    episode_field: str
    """Field of an ``/evaluation/episode`` log message it is computed from."""
    description: str

    @property
    def se_key(self) -> str:
        return f"{self.name}_se"


GATED = (
    Metric(
        name="mean_episode_reward",
        higher_is_better=True,
        min_effect=1.0,
        sample_key="rewards",
        episode_field="reward",
        description="team reward summed once per step",
    ),
    Metric(
        name="mean_episode_length",
        higher_is_better=False,
        min_effect=1.0,
        sample_key="lengths",
        episode_field="length",
        description="steps until every target was verified, or L_e",
    ),
    Metric(
        name="success_rate",
        higher_is_better=True,
        min_effect=0.05,
        sample_key="successes",
        episode_field="found",
        description="fraction of episodes that terminated before L_e",
    ),
)
"""Every metric a case reports and the gate compares, in the order the gate reports them."""

BY_NAME = {metric.name: metric for metric in GATED}
NAMES = tuple(BY_NAME)

TRIALS_PREFIX = "trials_"
"""Prefix of a learner's metrics over all its HPO trials (``trials_mean_episode_reward``)."""

DIRECTIONS = ("higher", "lower")
"""What a scenario's ``metrics`` declaration says of each metric it gates: which way is better."""

UNDECLARED = {"mean_episode_reward": "higher"}
"""What a scenario that declares no ``metrics`` gates: its episode reward, higher is better. Its episode length and
success rate are reported but not gated, as only the scenario knows which way they are better (on CartPole a longer
episode is better and an early end is a failure; on sar-v0 the other way round)."""


TEAM_PREFIX = "return_"
"""Prefix of a team's return (``return_prey``): a scenario that declares ``teams`` reports one per team."""


def team_metric(team: str) -> Metric:
    """Team ``team``'s episode return: the reward of its agents (once per step with ``team_reward``), summed over the
    episode; its samples are ``rewards_<team>``, its field in an ``/evaluation/episode`` message ``teams.<team>``."""
    description = f"team {team}'s reward summed over the episode"
    return Metric(
        name=TEAM_PREFIX + team,
        higher_is_better=True,
        min_effect=1.0,
        sample_key=f"rewards_{team}",
        episode_field=f"teams.{team}",
        description=description,
    )


def is_team_return(name: str) -> bool:
    """``return_prey`` or ``trials_return_prey``: a team's return (``ScenarioSpec.teams``), which a threshold may
    gate too."""
    base = name.removeprefix(TRIALS_PREFIX)
    return base.startswith(TEAM_PREFIX) and len(base) > len(TEAM_PREFIX)


def lookup(name: str) -> Metric:
    """The metric called ``name``: one of ``GATED``, or a team's return (``return_<team>``)."""
    if name in BY_NAME:
        return BY_NAME[name]
    if name.startswith(TEAM_PREFIX) and len(name) > len(TEAM_PREFIX):
        return team_metric(name.removeprefix(TEAM_PREFIX))
    raise ValueError(f"unknown metric {name!r}: the metrics are {', '.join(NAMES)} and return_<team> of each team")


def reported(spec: Any) -> tuple[Metric, ...]:
    """Every metric a case of scenario ``spec`` reports: ``GATED``'s, then each declared team's return."""
    return GATED + tuple(team_metric(team) for team in getattr(spec, "teams", None) or ())


def episode_value(metric: Metric, episode: Mapping[str, Any]) -> Any:
    """The metric's value in one ``/evaluation/episode`` message (a team's return sits under ``teams``)."""
    head, _, team = metric.episode_field.partition(".")
    return episode[head][team] if team else episode[head]


def declared(spec: Any) -> tuple[Metric, ...]:
    """The metrics the cases of scenario ``spec`` gate, in ``reported`` order, each with the scenario's direction:
    ``ScenarioSpec.metrics`` (``{name: "higher" | "lower"}``); else, for a scenario with ``teams``, the return of each
    team the learner plays (higher is better; an opponent's team is reported only); else ``UNDECLARED``."""
    table: Mapping[str, str] | None = getattr(spec, "metrics", None)
    if not table:
        learning = getattr(spec, "learning_teams", ())
        table = {TEAM_PREFIX + team: "higher" for team in learning} if learning else UNDECLARED
    return tuple(
        dataclasses.replace(metric, higher_is_better=table[metric.name] == "higher")
        for metric in reported(spec)
        if metric.name in table
    )


def lead(spec: Any) -> Metric:
    """The one metric a learning gate's table and progress line show beside the reference policy: the episode
    length where the scenario gates it (sar-v0: the paper's headline), else the first metric it gates."""
    return lead_of(declared(spec))


def lead_of(gated: Sequence[Metric]) -> Metric:
    """``lead`` of a scenario that gates ``gated``: the episode length among them, else the first."""
    return next((m for m in gated if m.name == "mean_episode_length"), gated[0] if gated else BY_NAME[HPO_OBJECTIVE])


def check_declaration(owner: str, table: Mapping[str, Any], teams: tuple[str, ...] = ()) -> None:
    """One sentence when a ``metrics`` declaration names an unknown metric or direction."""
    known = (*NAMES, *(TEAM_PREFIX + team for team in teams))
    for name, direction in table.items():
        if name not in known or direction not in DIRECTIONS:
            raise ValueError(
                f"metrics of {owner!r} must map metric names ({', '.join(known)}) to 'higher' or 'lower' (which way "
                f"is better); got {name!r}: {direction!r}"
            )


HPO_OBJECTIVE = "mean_episode_reward"
"""What an HPO trial maximises: the paper's objective, equation (1): the episode reward of the agents the learner
plays. On a cooperative env that is the team's (or, with individual rewards, the sum over agents); on a competitive
env with ``opponents`` it is the return of the learner's teams against the fixed opponents, not the sum over all
teams, which a zero-sum game holds constant, so a search for it would search for nothing."""


TABLE_ORDER = ("mean_episode_length", "mean_episode_reward", "success_rate")
"""The order tables and messages list the metrics in, as the paper's Table 3 does (length, then reward)."""


def thresholdable() -> dict[str, str]:
    """Every metric a threshold may gate, with the key of its standard error in a case summary."""
    ordered = [BY_NAME[name] for name in TABLE_ORDER]
    out = {m.name: m.se_key for m in ordered}
    out |= {TRIALS_PREFIX + m.name: TRIALS_PREFIX + m.se_key for m in ordered}
    return out


def base_metric(name: str) -> Metric:
    """``trials_success_rate`` -> the ``success_rate`` metric."""
    return BY_NAME[name.removeprefix(TRIALS_PREFIX)]
