"""Is one case better than another? Two cases compared over their training runs, from their baselines or logs.

    python benchmarks/compare_baselines.py baselines/sar-v0-ppo_search-basha@long.json \
        baselines/sar-v0-ppo-basha@long.json
    python benchmarks/compare_baselines.py marl-runs/ex/logs/example-mpe-spread-v0-ppo_search-defaults.mcap \
        marl-runs/ex/logs/example-mpe-spread-v0-ppo-defaults.mcap

Reads each case's re-trained seeds (one mean per training run, the unit of replication): a committed baseline's
``final`` (the mean episode length, lower is better, and the mean reward), or a case log's summary (the MCAP a
suite run writes: its gated metric's runs, for a case that recorded no baseline). It prints, for each measure both
hold, each case's mean ± SE over its runs, the difference, and the one-sided Welch p that the first case is better
than the second (``pytest_marl.core.stats``, the test the gate uses). Baselines are JSON and logs MCAP, read as such;
a file that is neither is named with what was expected.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pytest_marl.core.stats import mean_and_se, worse_p_value

MEASURES = {
    "mean_episode_length": ("lengths", "mean episode length", False),
    "mean_episode_reward": ("rewards", "mean episode reward", True),
}


def _from_log(path: Path) -> tuple[str, dict[str, list[float]]]:
    from pytest_marl.core import topics
    from pytest_marl.logs import read_log

    summary = read_log(path).topic(topics.SUMMARY)[-1]
    runs = summary["runs"]
    return f"{summary['case']}@{summary['budget']}", {runs["metric"]: [float(v) for v in runs["values"]]}


def runs_of(path: Path) -> tuple[str, dict[str, list[float]]]:
    """The case's name and its runs, by measure (``mean_episode_length``, ``mean_episode_reward``)."""
    try:
        if path.suffix == ".mcap":
            return _from_log(path)
        record = json.loads(path.read_text())
        final = record["final"]
        runs = {metric: [float(v) for v in final[key]] for metric, (key, _, _) in MEASURES.items()}
        return f"{record['case']}@{record['budget']}", runs
    except (OSError, ValueError, KeyError, TypeError, IndexError) as error:
        raise SystemExit(
            f"{path}: not a pytest-marl baseline or case log with re-trained seeds ({error!r}); give a "
            "baselines/<case>@<budget>.json recorded by --marl-save-baselines, or a case's .mcap log of a run "
            "that re-trained it"
        ) from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path, help="the case claimed to be better")
    parser.add_argument("second", type=Path, help="the case it is compared with")
    args = parser.parse_args()
    (a_name, a), (b_name, b) = runs_of(args.first), runs_of(args.second)
    shared = [m for m in MEASURES if m in a and m in b]
    if not shared:
        raise SystemExit(f"{a_name} and {b_name} share no measure ({', '.join(a)} against {', '.join(b)})")
    for metric in shared:
        _, label, higher = MEASURES[metric]
        (ma, sa), (mb, sb) = mean_and_se(a[metric]), mean_and_se(b[metric])
        # worse_p_value(baseline, current): p that current is worse than baseline; "first better" = second worse
        p = worse_p_value(a[metric], b[metric], higher_is_better=higher)
        print(
            f"{label}: {a_name} {ma:.2f} ± {sa:.2f} ({len(a[metric])} runs) against {b_name} {mb:.2f} ± {sb:.2f} "
            f"({len(b[metric])} runs): difference {ma - mb:+.2f}, one-sided Welch p = {p:.2g} that the first is better"
        )


if __name__ == "__main__":
    main()
