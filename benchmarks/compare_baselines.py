"""Is one case better than another? Two committed baselines compared over their training runs.

    python benchmarks/compare_baselines.py baselines/sar-v0-ppo_search-basha@long.json \
        baselines/sar-v0-ppo-basha@long.json

Reads each baseline's re-trained seeds (``final``: one mean per training run, the unit of replication) and prints,
for the mean episode length (lower is better) and the mean reward, each case's mean ± SE over its runs, the
difference, and the one-sided Welch p that the first case is better than the second (``pytest_marl.core.stats``, the
test
the gate uses). Baselines are JSON, read as such; a file that is not one is named with what was expected.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pytest_marl.core.stats import mean_and_se, worse_p_value

MEASURES = (("lengths", "mean episode length", False), ("rewards", "mean episode reward", True))


def runs_of(path: Path) -> tuple[str, dict[str, list[float]]]:
    try:
        record = json.loads(path.read_text())
        final = record["final"]
        return f"{record['case']}@{record['budget']}", {key: [float(v) for v in final[key]] for key, _, _ in MEASURES}
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise SystemExit(
            f"{path}: not a pytest-marl baseline with re-trained seeds ({error!r}); give a "
            "baselines/<case>@<budget>.json recorded by --marl-save-baselines"
        ) from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path, help="the case claimed to be better")
    parser.add_argument("second", type=Path, help="the case it is compared with")
    args = parser.parse_args()
    (a_name, a), (b_name, b) = runs_of(args.first), runs_of(args.second)
    for key, label, higher in MEASURES:
        (ma, sa), (mb, sb) = mean_and_se(a[key]), mean_and_se(b[key])
        # worse_p_value(baseline, current): p that current is worse than baseline; "first better" = second worse
        p = worse_p_value(a[key], b[key], higher_is_better=higher)
        print(
            f"{label}: {a_name} {ma:.2f} ± {sa:.2f} ({len(a[key])} runs) against {b_name} {mb:.2f} ± {sb:.2f} "
            f"({len(b[key])} runs): difference {ma - mb:+.2f}, one-sided Welch p = {p:.2g} that the first is better"
        )


if __name__ == "__main__":
    main()
