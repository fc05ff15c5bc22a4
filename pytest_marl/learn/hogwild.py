"""Hogwild workers' shared pieces (Recht et al. 2011; A3C's, Mnih et al. 2016): an Adam whose moments live in shared
memory (``shared_adam``), what a worker reports its steps to, in a process of its own (``SharedCounters``) or in the
learner's (``ForwardingRun``), and two measures of how the workers' updates interleaved (``update_overlap``,
``update_interleaving``).

It must not know networks, losses or environments.
"""

from __future__ import annotations

from typing import Any

import torch

from ..api import TrainingRun


def shared_adam(parameters: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """An Adam whose step counts and moments are created now and moved to shared memory, so that every worker's
    ``step`` updates the same moments (the "shared statistics" variant of Mnih et al. 2016)."""
    optimizer = torch.optim.Adam(parameters, lr=lr)
    for p in parameters:
        state = optimizer.state[p]
        state["step"] = torch.zeros(()).share_memory_()
        state["exp_avg"] = torch.zeros_like(p.data).share_memory_()
        state["exp_avg_sq"] = torch.zeros_like(p.data).share_memory_()
    return optimizer


class SharedCounters:
    """What ``pytest_marl.learn.collect`` reports to inside a worker process: its steps and episodes added to counters
    in shared memory (``multiprocessing.Array``), and whether the main process set ``stop``."""

    def __init__(self, seed: int, counters: Any, stop: Any) -> None:
        self.seed, self.counters, self.stop = seed, counters, stop

    def collected(self, policy: Any, *, steps: int, episodes: int) -> bool:
        with self.counters.get_lock():
            self.counters[0] += steps
            self.counters[1] += episodes
        return self.stop.is_set()


def update_overlap(timeline: list[list[tuple[float, float]]]) -> float:
    """The fraction of all workers' update time during which at least one other worker was updating too (0: the
    workers took turns; 1: every update ran beside another)."""
    events = sorted(
        (t, +1 if start else -1) for intervals in timeline for a, b in intervals for t, start in ((a, 1), (b, 0))
    )
    total = sum(b - a for intervals in timeline for a, b in intervals)
    overlapped, running, last = 0.0, 0, None
    for t, change in events:
        if last is not None and running >= 2:
            overlapped += (t - last) * running
        running, last = running + change, t
    return overlapped / total if total else 0.0


def update_interleaving(timeline: list[list[tuple[float, float]]]) -> float:
    """The fraction of consecutive updates (in order of their start) that came from different workers: about 0 when
    the workers ran one after another, about 1 - 1/workers when they ran side by side at the same pace, whatever the
    load on the machine (unlike ``update_overlap``, which shrinks when the workers share one core)."""
    starts = sorted((a, worker) for worker, intervals in enumerate(timeline) for a, _ in intervals)
    changes = sum(1 for (_, w0), (_, w1) in zip(starts, starts[1:]) if w0 != w1)
    return changes / (len(starts) - 1) if len(starts) > 1 else 0.0


class ForwardingRun:
    """What a worker in the learner's own process reports to: the case's run itself, with ``policy`` (the shared
    parameters' policy) as what its checkpoints evaluate."""

    def __init__(self, run: TrainingRun, policy: Any) -> None:
        self.run, self.policy, self.seed = run, policy, run.seed

    def collected(self, policy: Any, *, steps: int, episodes: int) -> bool:
        return self.run.collected(self.policy(), steps=steps, episodes=episodes)
