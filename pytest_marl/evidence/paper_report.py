"""The paper's Table 3 and Figures 7-8, rebuilt from a finished run's case logs (``python -m pytest_marl report``).

Reads every ``RUN_DIR/logs/*.mcap`` through ``pytest_marl.logs.read_log`` and writes, per scenario and budget, the
table of mean episode length and mean reward ± standard error (learners: over their HPO trials, as the paper's
Table 3 reports the distribution over all models trained during HPO; reference policies: over their evaluation
episodes) as ``table3.md``, and box plots of the per-trial values like Figures 7 (length) and 8 (reward) as PNGs.
Beside the paper's view, each learner's trials are treated as what they are, training runs, the way rliable
(Agarwal et al. 2021) reports RL results: the interquartile mean with a 95% bootstrap confidence interval, and the
probability that a run of one algorithm beats a run of another (a matrix in ``table3.md`` and a heat map PNG).
Nothing here needs pytest or torch; matplotlib (a dependency) is imported only to draw the figures. An HPO method's
row name comes from its label in the log's metadata (``BASHA PPO``), so a third-party method needs no entry here.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core import shell, topics
from ..core.files import write_bytes_atomically
from ..core.stats import bootstrap_ci, interquartile_mean, mean_and_se, probability_of_improvement
from ..core.tables import column_widths, text_line
from ..logs import PART_SUFFIX, log_files, read_log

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
    from ..core.registry import default_registry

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


@dataclass
class Report:
    """What ``build_report`` read and wrote."""

    run_dir: Path
    out_dir: Path
    logs: list[Path]
    tables: list[Table]
    files: list[Path] = field(default_factory=list)
    figures: dict[tuple[int, str], Path] = field(default_factory=dict)
    """(table index, "length" | "reward") -> PNG written."""
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    ranking: list[str] = field(default_factory=list)
    """``pytest_marl.evidence.ranking``'s lines over the cases' re-trained runs (empty where no case re-trained two or
    more)."""

    def text(self) -> str:
        return render_text(self)

    def markdown(self) -> str:
        return render_markdown(self)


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


def _pm(value: tuple[float, float]) -> str:
    mean, se = value
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.2f} ± {se:.2f}" if math.isfinite(se) else f"{mean:.2f}"


def table_cells(
    table: Table, bold: Callable[[str], str], plain: Callable[[str], str] = str
) -> list[tuple[str, str, str, str]]:
    """The table's rows as text, with ``bold`` applied to the marked cells and ``plain`` to the other values."""
    cells = []
    for index, row in enumerate(table.rows):
        length, reward = _pm(row.length), _pm(row.reward)
        cells.append(
            (
                row.name,
                bold(length) if index in table.best_length else plain(length),
                bold(reward) if index in table.best_reward else plain(reward),
                row.count,
            )
        )
    return cells


def _rule(table: Table) -> str:
    n = table.top
    if n <= 0:
        return "nothing (top 0 asked for)"
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    which, nth = (f"top {n}", f"the {n}{suffix}") if n != 1 else ("best", "it")
    length = {"lower": "lowest length, ", "higher": "highest length, "}.get(table.length_direction or "", "")
    reward = "highest reward" if table.reward_higher else "lowest reward"
    return (
        f"the {which} in each column ({length}{reward}) among the learners, and any value identical "
        f"to {nth} at 2 decimals"
    )


def render_text(report: Report) -> str:
    """The tables as aligned plain text for the terminal; marked cells end with ``*``."""
    out: list[str] = []
    for table in report.tables:
        body = table_cells(table, lambda text: text + TERMINAL_MARK, lambda text: text + " ")
        widths = column_widths(COLUMNS, body)

        def line(cells: Sequence[str], widths: list[int] = widths) -> str:
            return text_line(cells, widths)

        out += [f"Table 3: {table.title}", line(COLUMNS), line(["-" * w for w in widths])]
        learners = len(table.learners)
        out += [line(cells) for cells in body[:learners]]
        if table.references:
            out.append("reference policies (over evaluation episodes):")
            out += [line(cells) for cells in body[learners:]]
        out += [f"{TERMINAL_MARK} {_rule(table)}", ""]
    if report.ranking:
        out += ["Which learner is best, over the re-trained runs:", *report.ranking]
    return "\n".join(out).rstrip("\n")


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def render_markdown(report: Report) -> str:
    out = [
        "# Table 3 and Figures 7-8: algorithm × HPO method",
        "",
        f"- Run: `{report.run_dir}`",
        f"- Logs: {len(report.logs)} case logs",
        "- Learners (e.g. *BASHA PPO*): the mean over all the HPO trials of each trial's mean episode length and "
        "mean reward, ± standard error over trials (sample std / √n), i.e. the distribution over all models trained "
        "during HPO, as in the paper's Table 3. n counts the trials (pruned ones included).",
        "- Reference policies (*(reference)*, after the learners): the mean over their evaluation episodes ± "
        "standard error over episodes; n counts the episodes.",
        "",
    ]
    for index, table in enumerate(report.tables):
        out += [
            f"## {_md_escape(table.title)}",
            "",
            f"Scenario: `{table.scenario}`"
            + (f" with `{json.dumps(table.scenario_params, sort_keys=True)}`" if table.scenario_params else "")
            + f"; budget: `{table.budget}`. {_directions_sentence(table)} "
            f"**Bold**: {_rule(table)}.",
            "",
            "| " + " | ".join(COLUMNS) + " |",
            "|" + "|".join([":---", "---:", "---:", "---:"]) + "|",
        ]
        out += ["| " + " | ".join(_md_escape(c) for c in cells) + " |" for cells in table_cells(table, "**{}**".format)]
        out.append("")
        for metric, label in (
            ("length", "Figure 7: mean episode length per trial"),
            ("reward", "Figure 8: mean reward per trial"),
        ):
            figure = report.figures.get((index, metric))
            if figure is not None:
                out += [f"![{label}]({figure.name})", ""]
        out += _training_runs_markdown(table, report.figures.get((index, "improvement")))
    if report.ranking:
        out += [
            "## Which learner is best: the re-trained runs",
            "",
            "Each learner case's best hyperparameters re-trained on the budget's fresh seeds, one value per training "
            "run, the reference policy pooled over the cases it was played beside: the share of bootstrap resamples "
            "in which each is the best, and the probability that a run of one beats a run of another "
            "(`pytest_marl.evidence.ranking`, as the pytest session's summary shows it).",
            "",
            "```text",
            *report.ranking,
            "```",
            "",
        ]
    out += [f"_{note}_\n" for note in report.notes]
    return "\n".join(out).rstrip("\n") + "\n"


def _directions_sentence(table: Table) -> str:
    """What the scenario declares better, as the table's reader needs it (sar-v0: the paper's reading)."""
    length = {
        "lower": "Lower length is better",
        "higher": "Higher length is better",
    }.get(table.length_direction or "", "The scenario does not gate its episode length (shown, not marked)")
    return f"{length}, {'higher' if table.reward_higher else 'lower'} reward is better."


def _iqm_cell(values: Sequence[float]) -> str:
    if not values:
        return "–"
    low, high = bootstrap_ci(values)
    return f"{interquartile_mean(values):.2f} [{low:.2f}, {high:.2f}]"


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


def _training_runs_markdown(table: Table, figure: Path | None) -> list[str]:
    learners = table.learners_with_trials
    if not learners:
        return []
    out = [
        "### Training runs: interquartile mean and probability of improvement",
        "",
        "Each HPO trial is one training run. IQM: the mean of the middle 50% of the runs' values (rliable's robust "
        "statistic), with a 95% percentile-bootstrap confidence interval over runs (scipy, 2,000 resamples, seed 0).",
        "",
        "| Algorithm | IQM Episode Length [95% CI] | IQM Reward [95% CI] | n |",
        "|:---|---:|---:|---:|",
    ]
    out += [
        f"| {_md_escape(row.name)} | {_iqm_cell(row.lengths)} | {_iqm_cell(row.rewards)} | {row.count} |"
        for row in learners
    ]
    names = [_md_escape(row.name) for row in learners]
    matrix, what, how = _table_improvement(table)
    out += [
        "",
        f"Probability of improvement on {what}: the chance that a run of the row's algorithm {how} a run of the "
        "column's (ties count half; 0.50: neither is better).",
        "",
        "| P(row beats column) | " + " | ".join(names) + " |",
        "|:---|" + "---:|" * len(names),
    ]
    out += [
        f"| {name} | " + " | ".join("–" if i == j else f"{p:.2f}" for j, p in enumerate(line)) + " |"
        for i, (name, line) in enumerate(zip(names, matrix, strict=True))
    ]
    if figure is not None:
        out += ["", f"![Probability of improvement on {what}]({figure.name})"]
    return [*out, ""]


def build_improvement_figure(table: Table) -> Any:
    """A heat map of ``improvement_matrix`` on what the table compares (episode length where the scenario gates it)
    for the table's learners (matplotlib ``Figure``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    learners = table.learners_with_trials
    matrix, what, _ = _table_improvement(table)
    size = max(5.0, 0.55 * len(learners) + 3.0)
    figure = Figure(figsize=(size + 1.2, size), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    image = axes.imshow(matrix, vmin=0, vmax=1, cmap="RdBu")
    names = [row.name for row in learners]
    axes.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    axes.set_yticks(range(len(names)), names, fontsize=8)
    for i, line in enumerate(matrix):
        for j, p in enumerate(line):
            if i != j:
                axes.text(j, i, f"{p:.2f}", ha="center", va="center", fontsize=7)
    figure.colorbar(image, ax=axes, label="P(a run of the row beats a run of the column)")
    figure.suptitle(f"Probability of improvement on mean {what} (training runs)", fontsize=11)
    axes.set_title(table.title, fontsize=9)
    return figure


def write_text_atomically(path: Path, text: str) -> Path:
    return write_bytes_atomically(path, text.encode("utf-8"))


def save_figure_atomically(figure: Any, path: Path, dpi: int = 120) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return write_bytes_atomically(path, buffer.getvalue())


def build_figure(table: Table, metric: str) -> Any:
    """Figure 7 (``metric="length"``) or 8 (``"reward"``) for one table: a box per learner row of its per-trial
    values, a dashed line per reference policy at its mean. Returns a matplotlib ``Figure`` (Agg canvas, no pyplot,
    so nothing global changes); the boxes are on ``figure.axes[0]``, labelled like the table's rows."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if metric not in FIGURE_FILES:
        raise ValueError(f"metric must be 'length' or 'reward', not {metric!r}")
    length = metric == "length"
    learners = table.learners
    width = max(6.4, 0.95 * len(learners) + 2.5)
    figure = Figure(figsize=(width, 5.6), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    samples = [row.lengths if length else row.rewards for row in learners]
    names = [row.name for row in learners]
    if learners:
        drawn = axes.boxplot(
            samples,
            tick_labels=names,
            showmeans=True,
            meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "black", "markersize": 5},
            medianprops={"color": "tab:orange", "linewidth": 1.5},
            flierprops={"marker": "o", "markersize": 4, "alpha": 0.6},
            widths=0.55,
        )
        for box in drawn["boxes"]:
            box.set_gid("box")
        if len(learners) > 4 or max(len(name) for name in names) > 12:
            for label in axes.get_xticklabels():
                label.set_rotation(30)
                label.set_horizontalalignment("right")
    else:
        axes.set_xticks([])
    colours = ("tab:green", "tab:purple", "tab:brown", "tab:gray", "tab:olive", "tab:cyan")
    for i, row in enumerate(table.references):
        mean = (row.length if length else row.reward)[0]
        if math.isfinite(mean):
            axes.axhline(
                mean, linestyle="--", linewidth=1.3, color=colours[i % len(colours)], label=f"{row.name}: {mean:.2f}"
            ).set_gid("reference")
    what = "Mean episode length" if length else "Mean reward"
    better = "lower is better" if length else "higher is better"
    number = 7 if length else 8
    figure.suptitle(f"Figure {number}: {what.lower()} of each HPO trial ({better})", fontsize=12)
    axes.set_title(table.title, fontsize=10)
    axes.set_ylabel(f"{what} per trial ({better})")
    axes.set_xlabel("Algorithm × HPO method (one box per method; ◇ mean, — median)")
    axes.grid(axis="y", alpha=0.3)
    if table.references:
        axes.legend(title="Reference policies (mean)", fontsize=8, title_fontsize=8, loc="best", framealpha=0.9)
    return figure


def _figure_name(metric: str, table: Table, index: int, tables: int) -> str:
    base = FIGURE_FILES[metric]
    if tables == 1:
        return f"{base}.png"
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", f"{table.scenario}-{table.budget}").strip("_")
    return f"{base}-{slug}-{index + 1}.png"


def _ranking(summaries: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The ranking of the logs' learner cases over their re-trained runs, from each log's last case summary."""
    from .ranking import summary_lines

    return summary_lines({k: v for k, v in summaries.items() if {"case", "scenario", "budget"} <= set(v)})


def build_report(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    top: int | None = None,
    warn: Callable[[str], None] | None = None,
) -> Report:
    """Read a run's case logs and write ``table3.md`` and the Figure 7/8 PNGs into ``out_dir``
    (default ``RUN_DIR/report``). ``run_dir`` may also be the logs folder or one ``.mcap`` log. ``top`` is how many
    cells per column are bold (default: 5 with 10 or more rows, else 1). Warnings go to ``warn`` and into
    ``Report.warnings``. Raises ``ReportError`` (one-sentence message) for a missing path, no logs, or a bad log."""
    warnings: list[str] = []

    def note(message: str) -> None:
        warnings.append(message)
        if warn is not None:
            warn(message)

    root, files = resolve(run_dir)
    summaries: dict[str, dict] = {}
    groups = load_rows(files, note, summaries)
    if not groups:
        found = "only interrupted (.mcap.part) logs" if files else "no .mcap case logs"
        raise ReportError(f"{Path(run_dir)} holds {found}, so there is nothing to report.")
    tables = [make_table(key, rows, top) for key, rows in sorted(groups.items())]
    target = Path(out_dir) if out_dir is not None else root / "report"
    report = Report(root, target, [f for f in files if not f.name.endswith(PART_SUFFIX)], tables, warnings=warnings)
    report.ranking = _ranking(summaries)
    for index, table in enumerate(tables):
        if not table.learners:
            continue
        for metric in FIGURE_FILES:
            path = target / _figure_name(metric, table, index, len(tables))
            save_figure_atomically(build_figure(table, metric), path)
            report.figures[(index, metric)] = path
            report.files.append(path)
        if len(table.learners_with_trials) >= 2:
            name = _figure_name("length", table, index, len(tables)).replace(FIGURE_FILES["length"], IMPROVEMENT_FIGURE)
            path = target / name
            save_figure_atomically(build_improvement_figure(table), path)
            report.figures[(index, "improvement")] = path
            report.files.append(path)
    report.files.insert(0, write_text_atomically(target / "table3.md", render_markdown(report)))
    return report
