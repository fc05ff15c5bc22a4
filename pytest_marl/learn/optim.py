"""Losses' keys and the optimisation step: the per-group key mapping every torchrl loss needs
(``group_keys``, ``actor_critic_keys``), the losses added up (``summed_loss``), what an update reads of a batch
(``update_keys``), zero-grad / backward / clip / step (``gradient_step``), and the schedules of a run's length
(``annealing_frames``, ``anneal_learning_rate``).

It must not know the networks' shapes or the environment: only losses, optimisers and the ``TrainingRun``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from ..api import TrainingRun
from ..core.groups import Group


def group_keys(group: Group, **keys: str) -> dict[str, tuple[str, str]]:
    """The keys a torchrl loss reads for one agent group: reward, action, done, terminated under the group's name,
    plus ``keys`` (``value="state_value"`` -> ``value=(group, "state_value")``)."""
    names = {"reward": "reward", "action": "action", "done": "done", "terminated": "terminated", **keys}
    return {key: (group.name, name) for key, name in names.items()}


ACTOR_CRITIC_TERMS = ("loss_objective", "loss_critic", "loss_entropy")
"""The terms of torchrl's actor-critic losses (``ClipPPOLoss``, ``A2CLoss``) that an update adds up."""


def actor_critic_keys(group: Group) -> dict[str, tuple[str, str]]:
    """``group_keys`` for an actor-critic loss built on ``categorical_actor`` and ``value_critic``: the sampled
    action's log-probability, the state value, and the advantage and value target ``estimate_advantages`` writes."""
    return group_keys(
        group,
        sample_log_prob="action_log_prob",
        value="state_value",
        advantage="advantage",
        value_target="value_target",
    )


def summed_loss(losses: Sequence[nn.Module], batch: TensorDictBase, terms: Sequence[str] = ACTOR_CRITIC_TERMS) -> Any:
    """Every group's loss on ``batch``, its ``terms`` added up in order: what one gradient step minimises."""
    total = 0.0
    for loss in losses:
        out = loss(batch)
        for term in terms:
            total = total + out[term]
    return total


def update_keys(losses: Sequence[nn.Module]) -> list[Any]:
    """What an actor-critic update reads of a batch once ``estimate_advantages`` has written its advantages: each
    loss's inputs (the actor's and the critic's, the action and its log-probability) with its advantage, value
    target and value, but not the next step's entries that only the value estimator reads. An update over
    minibatches indexes ``batch.select(*update_keys(losses))``, so that each minibatch copies only these (on
    ``sar-v0`` with the search memory, not the belief maps: 8% of a training step) and the numbers are the same."""
    keys: dict[Any, None] = {}
    for loss in losses:
        for key in loss.in_keys:
            if not (isinstance(key, tuple) and key[0] == "next"):
                keys[key] = None
        for name in ("advantage", "value_target", "value"):
            key = getattr(loss.tensor_keys, name, None)
            if key is not None:
                keys[key] = None
    return list(keys)


def gradient_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, *, parameters: Sequence[torch.Tensor], max_grad_norm: float
) -> None:
    """One update: zero the gradients, back-propagate ``loss``, clip the global norm, step."""
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    optimizer.step()


EXPLORATION_SHARE = 0.5
"""The share of a run's length in steps by which every epsilon schedule has finished annealing."""


def annealing_frames(epsilon_timesteps: int, run: TrainingRun, episode_limit: int | None) -> int:
    """Frames over which an epsilon schedule anneals: Table 2's "epsilon time-steps", capped at
    ``EXPLORATION_SHARE`` of the run's length in steps (its step budget, or, for a budget in episodes, the most steps
    that many episodes take one after another: episodes x the scenario's episode limit; the shorter where it has
    both), so that a trial shorter than its annealing (``paper``'s 200 episodes of ``sar-v0`` are at most 14,000
    steps) still ends exploiting, at every budget. Uncapped only for a budget in episodes on a scenario that
    declares no episode limit."""
    episodes = run.episodes * episode_limit if run.episodes is not None and episode_limit else None
    lengths = [n for n in (run.steps, episodes) if n is not None]
    return min(epsilon_timesteps, max(int(min(lengths) * EXPLORATION_SHARE), 1)) if lengths else epsilon_timesteps


def anneal_learning_rate(optimizer: torch.optim.Optimizer, initial: float, run: TrainingRun) -> None:
    """Set every parameter group's step size to ``initial`` times the budget still to spend (``1 - run.progress``):
    linear annealing to zero over the run, as CleanRL's PPO does by default (``anneal_lr``). Call it before each
    batch's updates; a trial pruned early stops at whatever step size it had reached."""
    for group in optimizer.param_groups:
        group["lr"] = initial * max(1.0 - run.progress, 0.0)


LOSS_FUNCTIONS = ("l2", "smooth_l1", "l1")
"""The TD losses of torchrl's ``DQNLoss``: squared error, Huber (DQN's clipped error), absolute error."""


def q_learning_loss(
    group: Group, actor: Any, *, loss_function: str, double_dqn: bool, gamma: float, what: str = "dqn"
) -> Any:
    """torchrl's ``DQNLoss`` of one group's ``QValueActor``, with a delayed (target) value network, a loss per
    transition and agent (importance weights are the caller's), and n-step bootstrapping: ``gamma **
    steps_to_next_obs``, fewer than n steps at an episode's end. A ``loss_function`` not in ``LOSS_FUNCTIONS`` is
    one sentence naming ``what`` learner asked for it."""
    from torchrl.objectives import DQNLoss

    if loss_function not in LOSS_FUNCTIONS:
        raise ValueError(f"{what}: loss_function must be 'l2', 'smooth_l1' or 'l1' (got {loss_function!r})")

    loss = DQNLoss(
        actor,
        loss_function=loss_function,
        delay_value=True,
        double_dqn=double_dqn,
        action_space="categorical",
        reduction="none",
        use_prioritized_weights=False,
    )
    loss.set_keys(**group_keys(group, action_value="action_value", value="chosen_action_value", priority="td_error"))
    loss.make_value_estimator(gamma=gamma)
    loss.value_estimator.set_keys(steps_to_next_obs=(group.name, "steps_to_next_obs"))
    return loss
