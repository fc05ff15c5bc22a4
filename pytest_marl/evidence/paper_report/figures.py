"""The report's figures: box plots of the per-trial values like the paper's Figures 7 (episode length) and 8
(reward), and the probability-of-improvement heat map; matplotlib is imported only here, when one is drawn."""

from __future__ import annotations

import io
import math
import re
from pathlib import Path
from typing import Any

from ...core.files import write_bytes_atomically
from .rows import FIGURE_FILES, Table, _table_improvement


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
