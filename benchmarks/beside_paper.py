"""Our Table 3 beside the seed paper's: one Markdown row per algorithm x HPO method of a finished run.

    python benchmarks/beside_paper.py marl-runs-paper/<run>          # the run's logs/ folder works too

Reads the run's case logs with ``pytest_marl.evidence.paper_report`` (the rows ``python -m pytest_marl report`` draws:
learners over their HPO trials, mean ± SE over trials) and prints each beside the values the seed paper publishes in
its Table 3 for the same row (section 4.2; sar-v0 read literally, 100 trials), and the difference in episode length.
The re-trained best of each case comes from the case's summary: the mean of its re-training seeds' means ± the
standard error over seeds (the training run is the unit), and where the budget has a reference (``long``, ``ci``) the
reference policy on the same episodes, the one-sided Welch p over training runs that the learner is better, and the
case's wall time.
"""

from __future__ import annotations

import argparse
import math

from pytest_marl.core import topics
from pytest_marl.core.stats import mean_and_se
from pytest_marl.evidence.paper_report import load_rows, resolve
from pytest_marl.logs import read_log

PAPER_TABLE_3 = {
    # row name: (mean episode length, SE, mean reward, SE), as printed in the paper's Table 3
    "BASHA PG": (66.97, 0.58, 6.44, 1.04),
    "Random PG": (68.16, 0.50, 4.26, 1.01),
    "BASHA RAINBOW": (67.73, 0.10, 8.51, 0.22),
    "Random RAINBOW": (67.49, 0.10, 8.08, 0.25),
    "BASHA A2C": (67.48, 0.57, 5.05, 1.08),
    "Random A2C": (68.89, 0.39, 2.86, 0.87),
    "BASHA A3C": (70.00, 0.00, 0.00, 0.00),
    "Random A3C": (69.99, 0.01, 0.06, 0.06),
    "BASHA SAC": (68.31, 0.18, 6.49, 0.38),
    "Random SAC": (69.12, 0.13, 2.72, 0.35),
    "BASHA PPO": (67.77, 0.45, 7.28, 1.00),
    "Random PPO": (69.02, 0.23, 3.27, 0.62),
    "BASHA DQN": (60.60, 1.46, 10.63, 1.59),
    "Random DQN": (67.79, 0.75, 2.55, 0.82),
    "BASHA APPO": (65.91, 0.68, 5.41, 0.76),
    "Random APPO": (67.34, 0.64, 3.52, 0.70),
    "BASHA IMPALA": (67.61, 0.59, 4.49, 0.75),
    "Random IMPALA": (69.65, 0.21, 1.28, 0.31),
}


def _pm(mean: float, se: float) -> str:
    return f"{mean:.2f} ± {se:.2f}" if math.isfinite(se) else f"{mean:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a finished run's folder (or its logs/ folder)")
    args = parser.parse_args()
    _, files = resolve(args.run)
    retrained = {}
    for path in files:
        if path.suffix == ".mcap":
            log = read_log(path)
            summary = (log.topic(topics.SUMMARY) or [{}])[-1]
            retrained[log.info().get("case")] = summary
    for (scenario, budget, _), rows in sorted(load_rows(files, lambda message: None).items()):
        print(f"{scenario}, budget {budget}\n")
        print(
            "| row | ours over trials: length | reward | trials (pruned) | re-trained best: length (seeds) | "
            "reference on the same episodes | p (better) | case wall min | paper: length | paper: reward | "
            "length over trials, ours - paper |"
        )
        print("| --- " * 11 + "|")
        for row in sorted(rows, key=lambda r: (not r.learns, r.algorithm, r.hpo or "")):
            paper = PAPER_TABLE_3.get(row.name)
            best = retrained.get(row.cases[0], {}) if row.cases else {}
            count = f"{row.n} ({row.pruned})" if row.learns else f"{row.n} episodes"
            cells = [row.name, _pm(*row.length), _pm(*row.reward), count, *_retrained_cells(best, row.learns)]
            if paper:
                cells += [_pm(paper[0], paper[1]), _pm(paper[2], paper[3]), f"{row.length[0] - paper[0]:+.2f}"]
            else:
                cells += ["", "", ""]
            print("| " + " | ".join(cells) + " |")
        print()


def _retrained_cells(summary: dict, learns: bool) -> list[str]:
    """Re-trained best (mean of seed means ± SE over seeds), the reference on the same episodes, p, wall minutes."""
    if not learns or "mean_episode_length" not in summary:
        return ["", "", "", ""]
    seeds = (summary.get("runs") or {}).get("values") or []
    if len(seeds) >= 2:
        mean, se = mean_and_se(seeds)
        length = f"{_pm(mean, se)} ({len(seeds)})"
    else:
        length = _pm(summary["mean_episode_length"], summary.get("mean_episode_length_se", math.nan))
    reference = summary.get("reference_mean_episode_length")
    p = summary.get("reference_p_mean_episode_length")
    return [
        length,
        f"{reference:.2f} {summary.get('reference', '')}" if reference is not None else "",
        f"{p:.2g}" if p is not None else "",
        f"{summary['seconds'] / 60:.1f}" if "seconds" in summary else "",
    ]


if __name__ == "__main__":
    main()
