"""Checkpoint selection: early stopping on held-out episodes (``CheckpointSelection``), which keeps the
weights of the evaluation that scored best over a run's last stretch; ``averaged_module``: an exponential average of
the weights to evaluate instead; ``CheckpointOptions``: the options that switch either on, for a learner's config.

It must not know any algorithm: it evaluates whatever policy it is handed, through ``pytest_marl.evaluation``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import torch

from ..api import TrainingRun


class CheckpointSelection:
    """Early stopping on held-out episodes, for the policy a run hands over (off when ``count`` is 0).

    At ``count`` evenly spaced points of the last ``window`` of a run's budget, the last at its end, the learner's
    current policy is evaluated on ``episodes`` seeded episodes that are not the suite's (their seed comes from the
    run's seed and this purpose, as the suite's evaluation and checkpoint seeds come from the case's), and
    ``finish`` loads the weights of the one with the shortest mean episode length: the run hands over the best of
    its late checkpoints instead of whichever one its last update left. It pays only where late checkpoints differ
    by more than the held-out episodes' noise; for ``dqn`` on ``sar-v0`` they do not, and selecting made the final
    policy 0.6 steps worse over 5 seeds (``docs/learning-curves/README.md``, "How noisy one checkpoint is"). The
    held-out episodes are not training: they are counted in ``steps`` and listed in ``history``, not in the run's
    budget. A pruned run selects nothing."""

    def __init__(self, scenario: Any, count: int, episodes: int, window: float, *, what: str) -> None:
        if count < 0 or (count and episodes < 1) or not 0 < window <= 1:
            raise ValueError(
                f"{what}: select_checkpoints must be >= 0, select_episodes >= 1 and select_window in (0, 1] "
                f"(got {count}, {episodes}, {window})"
            )
        self.scenario, self.count, self.episodes, self.window = scenario, int(count), int(episodes), float(window)
        self.history: list[dict[str, float]] = []
        self.steps = 0
        self.chosen: int | None = None
        """The index in ``history`` of the checkpoint whose weights are kept."""
        self._best_state: dict[str, torch.Tensor] = {}

    def after_batch(self, run: TrainingRun, policy: Callable[[], Any]) -> None:
        """Evaluate the current policy if the run has reached the next selection point (the last is ``finish``'s)."""
        done = len(self.history)
        if self.count and done < self.count - 1 and not run.pruned:
            if run.progress >= 1 - self.window + self.window * (done + 1) / self.count:
                self._evaluate(run, policy())

    def finish(self, run: TrainingRun, policy: Callable[[], Any]) -> None:
        """Evaluate the final policy, then load the best weights seen into it (and so into the learner's module)."""
        if not self.count or run.pruned:
            return
        final = policy()
        self._evaluate(run, final)
        final.load_state_dict(self._best_state)

    def _evaluate(self, run: TrainingRun, policy: Any) -> None:
        from ..core.case import stable_seed
        from ..evaluation import evaluate

        result = evaluate(policy, self.scenario, self.episodes, stable_seed(run.seed, "checkpoint selection"))
        length = result.summary()["mean_episode_length"]
        self.steps += sum(result.lengths)
        self.history.append({"steps": run.steps_done, "episodes": run.episodes_done, "length": length})
        if self.chosen is None or length < self.history[self.chosen]["length"]:
            self.chosen = len(self.history) - 1
            self._best_state = {key: value.detach().clone() for key, value in policy.state_dict().items()}


def averaged_module(module: torch.nn.Module, decay: float, *, what: str) -> Any:
    """torch's ``AveragedModel`` of ``module``: an exponential moving average of its weights with this decay, to
    be evaluated instead of the last weights (None when ``decay`` is 0); a decay outside [0, 1) is one sentence."""
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    if not 0.0 <= decay < 1.0:
        raise ValueError(f"{what}: eval_average must be in [0, 1) (got {decay})")
    return AveragedModel(module, multi_avg_fn=get_ema_multi_avg_fn(decay)) if decay else None


@dataclasses.dataclass
class CheckpointOptions:
    """What a run hands over, as options a learner's config may inherit (off by default, never drawn by HPO)."""

    eval_average: float = 0.0
    """Evaluate an exponential moving average of the networks with this decay (``averaged_module``; 0: off)."""
    select_checkpoints: int = 0
    """Hand over the best of this many late checkpoints, each on ``select_episodes`` held-out episodes over the last
    ``select_window`` of the budget (``CheckpointSelection``; 0: the last)."""
    select_episodes: int = 500
    """Held-out episodes per selection checkpoint (``select_checkpoints`` only)."""
    select_window: float = 0.5
    """The last fraction of the budget over which the selection checkpoints are spread, the last at its end."""
