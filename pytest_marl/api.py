"""The public interface between the suite and an algorithm: what a third party implements and registers.

An algorithm is a callable ``factory(scenario, hyperparameters, seed) -> Algorithm`` named by an ``AlgorithmSpec``.
The suite then calls ``train(run)`` once (learning algorithms only) and ``policy()`` to evaluate. ``train`` owns its
loop entirely: a synchronous learner steps a batched env in place, an asynchronous one (A3C, APPO, IMPALA, Ape-X
actors) may start its own processes or threads inside ``train``, as long as it returns when the run's budget is spent
and reports through ``run``. Nothing here imports torch; tensors only appear in the type hints.

A policy acts on a batch of environments at once: ``act`` takes each agent group's observations
``(num_envs, agents_in_group, observation_size)`` and returns each group's actions ``(num_envs, agents_in_group)``.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from .spec import ScenarioSpec, resolve

if TYPE_CHECKING:
    import torch
    from pettingzoo import ParallelEnv
    from torchrl.envs import EnvBase


@runtime_checkable
class Policy(Protocol):
    """A (possibly stateful) batched policy."""

    def reset(self, num_envs: int) -> None:
        """Forget any per-episode state; ``num_envs`` fresh episodes start now."""

    def act(self, observations: Mapping[str, torch.Tensor]) -> Mapping[str, torch.Tensor]:
        """Actions for every group, as int64 tensors ``(num_envs, agents_in_group)``."""


@runtime_checkable
class Algorithm(Protocol):
    """What the factory named by an ``AlgorithmSpec`` returns."""

    def train(self, run: TrainingRun) -> None:
        """Train within ``run``'s budget, calling ``run.collected(policy, steps=..., episodes=...)`` after every batch
        and returning as soon as it is True."""

    def policy(self) -> Policy:
        """The policy to evaluate (the trained one, or the scripted one for reference algorithms)."""


@runtime_checkable
class Learner(Protocol):
    """What the factory of a learning algorithm (``AlgorithmSpec.learns``) is: a callable building an ``Algorithm``,
    with a static ``suggest`` that draws its hyperparameters for one HPO trial (compose the Table 2 regions of
    ``pytest_marl.hpo``)."""

    def __call__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> Algorithm: ...

    def suggest(self, trial: Any) -> dict[str, Any]: ...


CHECKPOINT_REMOVED_IN = "0.3.0"
"""The release that removes ``TrainingRun.checkpoint`` (docs/reference/public-api.md: the version policy)."""

CHECKPOINT_DEPRECATION = (
    "run.checkpoint(episodes_done, policy) is deprecated and will be removed in pytest-marl "
    f"{CHECKPOINT_REMOVED_IN}: after every batch, call run.collected(policy, steps=<environment steps in the batch>, "
    "episodes=<episodes that ended in it>) and stop when it returns True"
)


@dataclasses.dataclass
class TrainingRun:
    """The budget and the reporting channel of one training run (one HPO trial, or one re-training).

    A learner calls ``collected(policy, steps=..., episodes=...)`` after every batch of experience (the environment
    steps it took and the episodes that ended in it), from whichever thread or process owns the learner, and stops as
    soon as it returns True: the budget is spent, or the HPO pruner stopped the trial. The run counts both; at each
    ``1 / checkpoints`` of the budget the suite evaluates ``policy`` and reports the score to the HPO method
    (asynchronous successive halving prunes on these reports). An environment step is one step of one environment,
    every agent acting once (a team transition): a batch of N environments stepped T times is N * T steps.
    ``checkpoint(episodes_done, policy)`` is the older form (deprecated; see ``CHECKPOINT_DEPRECATION``).
    """

    episodes: int | None = None
    """Training budget in finished episodes (the paper: 200 per trial); None: steps alone."""
    seed: int = 0
    """Seed of this run; the same seed must give the same result on CPU."""
    on_checkpoint: Callable[[int, Policy], bool] | None = None
    """Set by the suite: evaluates and reports; returns True when the trial is pruned."""
    checkpoints: int = 4
    """Intermediate evaluations per run (the budget's quarters by default)."""
    steps: int | None = None
    """Training budget in environment steps (see above); None: episodes alone."""
    pruned: bool = False
    """True once the HPO method stopped this run early."""
    episodes_done: int = 0
    """Training episodes the learner has reported so far."""
    steps_done: int = 0
    """Environment steps the learner has reported so far."""
    episode_steps: int | Callable[[], int | None] | None = None
    """The most steps an episode of the run's scenario lasts, or a callable that finds it (the suite's, called only
    when the deprecated ``checkpoint`` first needs it); None where the scenario declares no limit: what one episode
    reported through ``checkpoint`` counts as on a steps budget."""
    _next_checkpoint: int = dataclasses.field(default=1, repr=False)
    _warned: bool = dataclasses.field(default=False, repr=False)

    def __post_init__(self) -> None:
        if self.steps is None and self.episodes is None:
            raise ValueError("a TrainingRun needs a budget: steps, episodes or both")

    @property
    def progress(self) -> float:
        """The fraction of the budget spent: steps or episodes, whichever is further along."""
        fractions = [
            done / budget
            for done, budget in ((self.steps_done, self.steps), (self.episodes_done, self.episodes))
            if budget
        ]
        return max(fractions)

    @property
    def position(self) -> int:
        """Where the run is in the budget's main unit (steps when it has a steps budget): the pruner's step."""
        return self.steps_done if self.steps is not None else self.episodes_done

    def collected(self, policy: Policy, *, steps: int, episodes: int) -> bool:
        """Count a batch of ``steps`` environment steps in which ``episodes`` episodes ended; True when training must
        stop now: the budget is spent or the trial was pruned."""
        self.steps_done += int(steps)
        self.episodes_done += int(episodes)
        return self._due(policy)

    def checkpoint(self, episodes_done: int, policy: Policy) -> bool:
        """Deprecated since 0.1.0, removed in ``CHECKPOINT_REMOVED_IN``: report each batch with ``collected(policy,
        steps=..., episodes=...)``. The older form: the learner reports the episodes it has finished in all. On a
        steps budget each new episode counts as ``episode_steps`` steps (the scenario's episode limit, which the
        suite sets: an upper bound, so the run never spends more than its budget)."""
        if not self._warned:  # once per run, not once per batch
            self._warned = True
            warnings.warn(CHECKPOINT_DEPRECATION, DeprecationWarning, stacklevel=2)
        new_episodes = int(episodes_done) - self.episodes_done
        if self.steps is not None:
            if callable(self.episode_steps):
                self.episode_steps = self.episode_steps()
            if self.episode_steps is None:
                raise TypeError(
                    f"this training run's budget is {self.steps:,} environment steps and its scenario declares no "
                    "episode limit, so the episodes that run.checkpoint reports cannot be counted as steps; report "
                    "each batch with run.collected(policy, steps=..., episodes=...)"
                )
            self.steps_done += new_episodes * self.episode_steps
        self.episodes_done = int(episodes_done)
        return self._due(policy)

    def _due(self, policy: Policy) -> bool:
        progress = self.progress
        if progress >= 1:
            return True
        if self.on_checkpoint is None or progress < self._next_checkpoint / self.checkpoints:
            return False
        self._next_checkpoint = int(progress * self.checkpoints) + 1
        self.pruned = bool(self.on_checkpoint(self.position, policy))
        return self.pruned


class Scenario:
    """One scenario with its parameters resolved: what algorithms and the evaluator build environments from."""

    def __init__(self, spec: ScenarioSpec, params: Mapping[str, Any] | None = None) -> None:
        self.spec = spec
        self.params: dict[str, Any] = {**spec.params, **(params or {})}

    @property
    def id(self) -> str:
        return self.spec.id

    def make_parallel_env(self, **overrides: Any) -> ParallelEnv:
        factory = resolve(self.spec.parallel_env, what=f"scenario {self.id!r}")
        return factory(**{**self.params, **overrides})

    def make_batched_env(self, num_envs: int, device: str = "cpu", **overrides: Any) -> EnvBase:
        """``num_envs`` environments as one torchrl env: the spec's ``batched_env``, or, when it names none, the
        suite's own batched face over ``parallel_env`` (``pytest_marl.vector_env.VectorParallelEnv``)."""
        params = {**self.params, **overrides}
        if self.spec.batched_env is None:
            import functools

            from .vector_env import VectorParallelEnv

            return VectorParallelEnv(
                functools.partial(self.make_parallel_env, **overrides),
                num_envs,
                device,
                pool_key=(self.spec.parallel_env, repr(sorted(params.items()))),
                what=f"scenario {self.id!r}",
                action_space=self.spec.action_space,
                opponents={
                    group: policy for team, policy in self.spec.opponents.items() for group in self.spec.teams[team]
                },
            )
        factory = resolve(self.spec.batched_env, what=f"scenario {self.id!r}")
        return factory(num_envs=num_envs, device=device, **params)

    def geometry(self) -> Any:
        """What a scripted policy may read about this scenario (``ScenarioSpec.geometry``)."""
        if self.spec.geometry is None:
            raise NotImplementedError(
                f"scenario {self.id!r} exposes no geometry (ScenarioSpec.geometry); a scripted policy can use only "
                "its observation and action spaces"
            )
        return resolve(self.spec.geometry, what=f"geometry of scenario {self.id!r}")(dict(self.params))

    def __repr__(self) -> str:
        return f"Scenario({self.id!r}, params={self.params!r})"
