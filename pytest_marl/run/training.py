"""One training run: build an algorithm, train it within its budget with evaluations at each checkpoint, return its
policy. The HPO objective (``hpo.run_study``) and the re-training of the best trial (``runner.run_case``) both train
through ``train_once``, so the two cannot drift apart.

Every checkpoint evaluation plays the same seeded episodes (``checkpoint_seed``), so scores of one run, and of the
trials of one study, are comparable; ``report(episodes_done, score)`` receives each score and returns True to stop
the run (the HPO pruner's verdict).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from typing import Any

from ..api import Algorithm, Policy, Scenario, TrainingRun
from ..evaluation import evaluate

CheckpointReport = Callable[[int, dict[str, float]], bool]
"""``report(episodes_done, score)`` -> True to stop the run now; ``score`` is an evaluation's summary."""


@dataclasses.dataclass
class TrainedRun:
    policy: Policy
    """The policy after training: what gets evaluated."""
    run: TrainingRun
    """Its budget and what the learner reported: ``episodes_done``, ``pruned``."""
    seconds: float

    @property
    def steps_per_second(self) -> float:
        """Training throughput: environment steps per wall second of the whole run (checkpoint evaluations included)."""
        return self.run.steps_done / self.seconds if self.seconds > 0 else 0.0


def build(factory: Any, *, name: str, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> Algorithm:
    """``factory(scenario, hyperparameters, seed)``, checked against the ``pytest_marl.api.Algorithm`` protocol."""
    algorithm = factory(scenario, dict(hyperparameters), seed)
    if not isinstance(algorithm, Algorithm):
        raise TypeError(
            f"algorithm {name!r}: {factory!r} returned {type(algorithm).__name__}, "
            "which lacks the train(run) and policy() methods of pytest_marl.api.Algorithm"
        )
    return algorithm


def train_once(
    factory: Any,
    *,
    name: str,
    scenario: Scenario,
    hyperparameters: Mapping[str, Any],
    seed: int,
    steps: int | None,
    episodes: int | None,
    checkpoints: int = 4,
    checkpoint_episodes: int,
    checkpoint_seed: int,
    report: CheckpointReport | None = None,
) -> TrainedRun:
    """Build and train one run within ``steps`` environment steps and/or ``episodes`` episodes, scoring its policy on
    ``checkpoint_episodes`` seeded episodes at each of ``checkpoints`` checkpoints and handing each score (with the
    run's position: steps, or episodes without a steps budget) to ``report``."""
    started = time.monotonic()
    algorithm = build(factory, name=name, scenario=scenario, hyperparameters=hyperparameters, seed=seed)

    def on_checkpoint(episodes_done: int, policy: Policy) -> bool:
        score = evaluate(policy, scenario, checkpoint_episodes, checkpoint_seed).summary()
        return bool(report(episodes_done, score)) if report is not None else False

    run = TrainingRun(
        episodes=episodes,
        steps=steps,
        seed=seed,
        on_checkpoint=on_checkpoint,
        checkpoints=checkpoints,
        episode_steps=functools.partial(episode_limit, scenario),  # called only if a learner reports by checkpoint
    )
    algorithm.train(run)
    return TrainedRun(algorithm.policy(), run, time.monotonic() - started)


def episode_limit(scenario: Scenario) -> int | None:
    """The most steps an episode of ``scenario`` lasts, as its PettingZoo env declares it (None where it does not):
    what an episode reported through the deprecated ``TrainingRun.checkpoint`` counts as on a steps budget."""
    from ..learn import episode_limit_of

    env = scenario.make_parallel_env()
    try:
        return episode_limit_of(env)
    finally:
        env.close()
