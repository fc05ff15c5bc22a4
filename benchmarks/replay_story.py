"""What a team did in one recorded episode: the replay in a case log (the one Foxglove opens) told step by step.

    python benchmarks/replay_story.py marl-runs/<run>/logs/sar-v0-ppo_search-basha.mcap --episode 0

Reads the ``/replay/episode_<k>/step`` messages of a ``sar`` case log (``pytest_marl.ReplayStep``: each agent's cell
and the targets after every step) and prints the target's cell, one line per step with each agent's cell and move,
the step at which a UAV_LR first had the target in its view (its cue: read from the scenario's geometry, the log's
``scenario_params``), the step a UAV_HR verified it, and how many distinct cells each agent occupied. The log is
MCAP, read with ``pytest_marl.logs.read_log``; a log without replays says which option records them.
"""

from __future__ import annotations

import argparse

from pytest_marl import get_scenario
from pytest_marl.logs import read_log

MOVES = {(0, -1): "up", (0, 1): "down", (-1, 0): "left", (1, 0): "right", (0, 0): "stays"}


def in_view(geometry, agent: int, cell: list[int], target: list[int]) -> bool:
    dx_low, dx_high, dy_low, dy_high = geometry.footprint_offsets(geometry.footprint_of(agent))
    dx, dy = target[0] - cell[0], target[1] - cell[1]
    return dx_low <= dx <= dx_high and dy_low <= dy <= dy_high


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", help="a case log (.mcap) recorded with --marl-replay-episodes > 0")
    parser.add_argument("--episode", type=int, default=0, help="which recorded episode (0 is the first)")
    args = parser.parse_args()
    log = read_log(args.log)
    steps = log.topic(f"/replay/episode_{args.episode}/step")
    if not steps:
        recorded = sorted({t.split("/")[2] for t in log.messages if t.startswith("/replay/")})
        raise SystemExit(
            f"{args.log} has no replay of episode {args.episode} (it has: {', '.join(recorded) or 'none'}); record "
            "replays with --marl-replay-episodes N (3 by default)"
        )
    info = log.info()
    geometry = get_scenario(info["scenario"], **(info.get("scenario_params") or {})).geometry()
    names = list(geometry.agent_names)
    target = steps[0]["targets"][0]
    print(f"{info['case']}, recorded episode {args.episode}: target at {tuple(target)}")
    cued = verified = None
    visited = {name: set() for name in names}
    previous = None
    for frame in steps:
        cells = frame["positions"]
        moves = []
        for a, name in enumerate(names):
            visited[name].add(tuple(cells[name]))
            if previous is not None:
                delta = (cells[name][0] - previous[name][0], cells[name][1] - previous[name][1])
                moves.append(f"{name} {MOVES.get(delta, '?')} to {tuple(cells[name])}")
            else:
                moves.append(f"{name} at {tuple(cells[name])}")
            if cued is None and a < geometry.n_lr and in_view(geometry, a, cells[name], target):
                cued = frame["step"]
                moves[-1] += " (cue: the target is in its view)"
        if verified is None and frame["found"]:
            verified = frame["step"]
        print(f"  step {frame['step']:>3}: " + "; ".join(moves) + (" - verified" if frame["found"] else ""))
        previous = cells
    end = steps[-1]["step"]
    print(
        f"cue at step {cued if cued is not None else 'never'}, verified at step "
        f"{verified if verified is not None else 'never'} (episode length {end}, "
        f"reward {steps[-1]['total_reward']:.2f}); "
        + ", ".join(f"{name} occupied {len(cells)} cells" for name, cells in visited.items())
    )


if __name__ == "__main__":
    main()
