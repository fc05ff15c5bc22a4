"""The end-of-session table, laid out like the seed paper's Table 3 (mean +- standard error per case)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

COLUMNS = ("case", "mean episode length ± SE", "mean reward ± SE", "success", "verdict")


def format_results_table(rows: Mapping[str, Mapping[str, Any]], outcomes: Mapping[str, str]) -> list[str]:
    """One line per case, sorted by case id; cases without a result (skipped, crashed) show only their verdict."""
    body = []
    for nodeid in sorted(set(rows) | set(outcomes), key=lambda n: rows.get(n, {}).get("case", n)):
        row = rows.get(nodeid)
        verdict = outcomes.get(nodeid, "?")
        if row is None:
            name = nodeid.split("case[", 1)[-1].rstrip("]")
            body.append((name, "-", "-", "-", verdict))
            continue
        body.append(
            (
                row["case"],
                f"{row['mean_episode_length']:.2f} ± {row['mean_episode_length_se']:.2f}",
                f"{row['mean_episode_reward']:.2f} ± {row['mean_episode_reward_se']:.2f}",
                f"{row['success_rate']:.1%}",
                verdict,
            )
        )
    widths = [max(len(str(r[i])) for r in [COLUMNS, *body]) for i in range(len(COLUMNS))]

    def line(cells: tuple) -> str:
        return "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    return [line(COLUMNS), "  ".join("-" * w for w in widths), *(line(r) for r in body)]
