"""The rows of the paper-style report: each case log read into a ``Row`` (the paper's Table 3 view: a learner
over its HPO trials, a reference policy over its episodes), grouped into one ``Table`` per scenario and budget, with
the ``Report`` that gathers them. Reading only: nothing is drawn or written here."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...core import shell, topics
from ...core.stats import mean_and_se, probability_of_improvement
from ...logs import PART_SUFFIX, log_files, read_log

LENGTH_COLUMN = "Mean Episode Length ± Standard Error"
REWARD_COLUMN = "Mean Reward ± Standard Error"
COLUMNS = ("Algorithm", LENGTH_COLUMN, REWARD_COLUMN, "n")
FIGURE_FILES = {"length": "figure7_episode_length", "reward": "figure8_reward"}
IMPROVEMENT_FIGURE = "probability_of_improvement"
TERMINAL_MARK = "*"


class ReportError(Exception):
    """A run that cannot be reported on; its message is one sentence for the user."""


def row_name(algorithm: str, hpo: str | None, learns: bool, hpo_label: str | None = None) -> str:
    """The paper's row name: "BASHA PPO", "Random DQN"; a reference policy is "sweep (reference)"."""
    if not learns:
        return f"{algorithm} (reference)"
    if not hpo:
        return algorithm.upper()
    return f"{hpo_label or _registered_label(hpo)} {algorithm.upper()}"


def _registered_label(hpo: str) -> str:
    """The label of an installed HPO method, for a log written before logs carried ``hpo_label``."""
    from ...core.registry import default_registry

    spec = default_registry().hpo_methods.get(hpo)
    return spec.label if spec is not None else hpo.capitalize()


@dataclass
class Row:
    """One line of Table 3: a learner (algorithm x HPO method, values over its trials) or a reference policy
    (values over its evaluation episodes)."""

    name: str
    algorithm: str
    hpo: str | None
    learns: bool
    cases: list[str] = field(default_factory=list)
    lengths: list[float] = field(default_factory=list)
    """Per-trial mean episode lengths (learner) or per-episode lengths (reference): what the mean is taken over."""
    rewards: list[float] = field(default_factory=list)
    pruned: int = 0
    fallback: dict[str, float] = field(default_factory=dict)
    """Values from ``/case/summary`` for a log without trials/episodes (nothing to plot then)."""
    directions: dict[str, str] | None = None
    """The scenario's declared ``metrics`` as its case logs recorded them; None in logs written before they did."""

    @property
    def n(self) -> int:
        return len(self.lengths)

    @property
    def length(self) -> tuple[float, float]:
        if self.lengths:
            return mean_and_se(self.lengths)
        return self._from_summary("mean_episode_length")

    @property
    def reward(self) -> tuple[float, float]:
        if self.rewards:
            return mean_and_se(self.rewards)
        return self._from_summary("mean_episode_reward")

    def _from_summary(self, metric: str) -> tuple[float, float]:
        key = f"trials_{metric}" if self.learns else metric
        value, se = self.fallback.get(key), self.fallback.get(f"{key}_se")
        return (math.nan if value is None else float(value)), (math.nan if se is None else float(se))

    @property
    def count(self) -> str:
        """The n column: what the mean is over."""
        if not self.learns:
            return f"{self.n} episodes"
        return f"{self.n} trials" + (f" ({self.pruned} pruned)" if self.pruned else "")

    def sort_key(self) -> tuple:
        return (not self.learns, self.algorithm, self.hpo or "")


PAPER_DIRECTIONS = {"mean_episode_length": "lower", "mean_episode_reward": "higher"}
"""The seed paper's reading (sar-v0), for logs written before a case recorded its scenario's ``metrics``."""


@dataclass
class Table:
    """Table 3 for one scenario (with its parameters) and budget; learners first, then reference policies."""

    scenario: str
    budget: str
    scenario_params: dict[str, Any]
    rows: list[Row]
    top: int
    best_length: set[int] = field(default_factory=set)
    """Indices into ``rows`` of the top ``top`` lengths (lowest), ties at 2 decimals with the last included."""
    best_reward: set[int] = field(default_factory=set)
    """Indices into ``rows`` of the top ``top`` rewards (highest), ties at 2 decimals with the last included."""
    directions: dict[str, str] = field(default_factory=lambda: dict(PAPER_DIRECTIONS))
    """What the scenario declares better for each metric its cases gate (the case logs' ``metrics`` metadata):
    the marks, the sentence under the title and the probability of improvement follow it."""

    @property
    def length_direction(self) -> str | None:
        """``lower`` (sar-v0), ``higher`` (cartpole) or None: the scenario does not gate its episode length."""
        return self.directions.get("mean_episode_length")

    @property
    def reward_higher(self) -> bool:
        """The reward is the HPO objective, maximised, unless the scenario declares it lower-is-better."""
        return self.directions.get("mean_episode_reward", "higher") == "higher"

    @property
    def compared_on(self) -> str:
        """What the probability of improvement compares: the episode length where it is gated, else the reward."""
        return "length" if self.length_direction else "reward"

    @property
    def learners(self) -> list[Row]:
        return [row for row in self.rows if row.learns]

    @property
    def learners_with_trials(self) -> list[Row]:
        """The learners whose trials were read (a row from a summary alone has no runs to compare)."""
        return [row for row in self.learners if row.lengths]

    @property
    def references(self) -> list[Row]:
        return [row for row in self.rows if not row.learns]

    @property
    def title(self) -> str:
        params = ", ".join(f"{k}={v}" for k, v in sorted(self.scenario_params.items()))
        return f"{self.scenario}" + (f" ({params})" if params else "") + f", budget {self.budget}"


def default_top(rows: int) -> int:
    """The paper bolds the top 5 of its 10+ rows; a smaller table marks only the best."""
    return 5 if rows >= 10 else 1


def top_indices(values: Sequence[float], top: int, lower_is_better: bool) -> set[int]:
    """Indices of the ``top`` best finite values, plus every value equal to the ``top``-th at 2 decimals."""
    shown = [(i, float(f"{v:.2f}")) for i, v in enumerate(values) if math.isfinite(v)]
    if top <= 0 or not shown:
        return set()
    ordered = sorted(value for _, value in shown)
    if not lower_is_better:
        ordered.reverse()
    limit = ordered[min(top, len(ordered)) - 1]
    return {i for i, value in shown if (value <= limit if lower_is_better else value >= limit)}


def resolve(path: str | os.PathLike[str]) -> tuple[Path, list[Path]]:
    """(run dir, case log files) for a run dir, its ``logs`` folder, or a single log file."""
    try:
        files = log_files(path)
    except FileNotFoundError as exc:
        raise ReportError(f"{exc}.") from None
    path = Path(path)
    folder = path.parent if path.is_file() else (path / "logs" if (path / "logs").is_dir() else path)
    run_dir = folder.parent if folder.name == "logs" else folder
    return run_dir, files


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _read(path: Path) -> Any:
    try:
        return read_log(path)
    except Exception as exc:  # the MCAP reader raises its own errors, EOFError, ValueError, OSError ...
        detail = _one_line(exc) or type(exc).__name__
        if str(path) in detail:
            raise ReportError(detail.rstrip(".") + ".") from None
        raise ReportError(f"cannot read the case log {path}: {detail.rstrip('.')}.") from None


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def load_rows(
    files: Sequence[Path], warn: Callable[[str], None], last_summaries: dict[str, dict] | None = None
) -> dict[tuple, list[Row]]:
    """Read the logs into rows grouped by (scenario, budget, scenario params); ``.part`` files are skipped. Each
    log's last case summary goes into ``last_summaries`` (by path) where one is given (the ranking's input)."""
    groups: dict[tuple, dict[tuple, Row]] = {}
    for path in files:
        if path.name.endswith(PART_SUFFIX):
            warn(
                f"skipped {path}: an interrupted log; recover it with `{shell.PYTHON} -m pytest_marl salvage {path}` "
                "and report again"
            )
            continue
        log = _read(path)
        info = log.info()
        if last_summaries is not None and log.topic(topics.SUMMARY):
            last_summaries[str(path)] = dict(log.topic(topics.SUMMARY)[-1])
        if not info.get("algorithm"):
            warn(f"skipped {path}: it has no case metadata (algorithm, scenario, ...), so it is not a case log")
            continue
        if log.status not in ("complete", "unknown"):
            warn(f"{path} is {log.status}: its values may cover only part of the case")
        algorithm, hpo = str(info["algorithm"]), info.get("hpo") or None
        trials = log.topic(topics.TRIAL)
        learns = bool(info.get("learns", hpo is not None or bool(trials)))
        params = info.get("scenario_params") or {}
        group_key = (str(info.get("scenario", "?")), str(info.get("budget", "?")), json.dumps(params, sort_keys=True))
        rows = groups.setdefault(group_key, {})
        name = row_name(algorithm, hpo, learns, info.get("hpo_label"))
        row = rows.setdefault((algorithm, hpo, learns), Row(name, algorithm, hpo, learns))
        if isinstance(info.get("metrics"), dict):
            row.directions = {str(k): str(v) for k, v in info["metrics"].items()}
        row.cases.append(str(info.get("case", path.stem)))
        before = row.n
        if learns:
            for trial in trials:
                summary = trial.get("summary") or {}
                length, reward = summary.get("mean_episode_length"), summary.get("mean_episode_reward")
                if _finite(length) and _finite(reward):
                    row.lengths.append(float(length))
                    row.rewards.append(float(reward))
                    row.pruned += trial.get("state") == "pruned"
        else:
            for episode in log.topic(topics.EPISODE):
                if _finite(episode.get("length")) and _finite(episode.get("reward")):
                    row.lengths.append(float(episode["length"]))
                    row.rewards.append(float(episode["reward"]))
        if row.n == before:
            what = f"{topics.TRIAL} trials with a summary" if learns else f"{topics.EPISODE} episodes"
            summaries = log.topic(topics.SUMMARY)
            if summaries and before == 0:
                row.fallback = dict(summaries[-1])
                warn(f"{path} has no {what}: its row uses {topics.SUMMARY} and has no box")
            else:
                warn(f"{path} has no {what}: it adds nothing to {row.name}")
    return {key: list(rows.values()) for key, rows in groups.items()}


def make_table(key: tuple, rows: list[Row], top: int | None, directions: dict[str, str] | None = None) -> Table:
    scenario, budget, params = key
    rows = sorted(rows, key=Row.sort_key)
    directions = directions or next((row.directions for row in rows if row.directions is not None), None)
    # Marks rank the learners, as the paper's do; reference policies are context (a scripted sweep would
    # otherwise take every mark). A table of reference policies alone ranks them.
    ranked = [i for i, row in enumerate(rows) if row.learns] or list(range(len(rows)))
    n_top = default_top(len(ranked)) if top is None else top
    table = Table(scenario, budget, json.loads(params), rows, n_top)
    if directions is not None:
        table.directions = dict(directions)
    lengths = [rows[i].length[0] if i in ranked else math.nan for i in range(len(rows))]
    rewards = [rows[i].reward[0] if i in ranked else math.nan for i in range(len(rows))]
    if table.length_direction:  # an ungated length has no better side to mark
        table.best_length = top_indices(lengths, n_top, lower_is_better=table.length_direction == "lower")
    table.best_reward = top_indices(rewards, n_top, lower_is_better=not table.reward_higher)
    return table


def improvement_matrix(
    rows: Sequence[Row], metric: str = "length", higher_is_better: bool | None = None
) -> list[list[float]]:
    """``[i][j]``: the probability that a training run (trial) of row i beats one of row j on ``metric`` (by default
    shorter episodes, or more reward; ``higher_is_better``: the scenario's declaration), ties counted half
    (rliable's probability of improvement)."""
    values = [row.lengths if metric == "length" else row.rewards for row in rows]
    higher = metric != "length" if higher_is_better is None else higher_is_better
    return [[probability_of_improvement(a, b, higher_is_better=higher) for b in values] for a in values]


def _table_improvement(table: Table) -> tuple[list[list[float]], str, str]:
    """The matrix of the table's learners on what it compares, and how to say it: ``("episode length", "ends its
    episodes sooner on average than")``."""
    learners = table.learners_with_trials
    if table.compared_on == "length":
        higher = table.length_direction == "higher"
        how = "lasts longer on average than" if higher else "ends its episodes sooner on average than"
        return improvement_matrix(learners, "length", higher), "episode length", how
    higher = table.reward_higher
    how = "gets more reward on average than" if higher else "gets less reward on average than"
    return improvement_matrix(learners, "reward", higher), "reward", how
