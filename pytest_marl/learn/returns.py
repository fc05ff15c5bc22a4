"""Returns and advantages: every group's advantages and value targets from its loss's value estimator
(``estimate_advantages``), V-trace from the taken actions' log-probabilities (``vtrace``, ``vtrace_advantages``,
``lagged_advantages``: IMPALA, APPO), and n-step returns for a replay learner (``NStepReturns``, ``n_step_returns``).

It must not know networks, optimisers or how batches were collected: it reads batches by their keys.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from ..core.groups import Group


def estimate_advantages(batch: TensorDictBase, losses: Sequence[nn.Module]) -> None:
    """Write each group's advantage and value target into ``batch`` with its loss's value estimator (GAE, TD(1),
    ...), without gradients: the first step of every on-policy update (PPO, A2C, PG)."""
    with torch.no_grad():
        for loss in losses:
            loss.value_estimator(
                batch,
                params=getattr(loss, "critic_network_params", None),
                target_params=getattr(loss, "target_critic_network_params", None),
            )


def vtrace(
    log_pi: torch.Tensor,
    log_mu: torch.Tensor,
    value: torch.Tensor,
    next_value: torch.Tensor,
    reward: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    rho_clip: float = 1.0,
    c_clip: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """V-trace (Espeholt et al. 2018, eq. 1 and sec. 4.2) on tensors shaped ``(envs, time, *agents, 1)``: the
    policy-gradient advantages ``rho_t (r_t + gamma v_{t+1} - V(x_t))`` and the value targets ``v_t``, with
    ``rho_t = min(rho_clip, pi(a_t|x_t) / mu(a_t|x_t))`` and ``c_t = min(c_clip, pi / mu)``, from ``log_pi``, the
    *taken* action's log-probability under the learner's current policy, and ``log_mu``, the behaviour policy's.

    The recursion is torchrl's ``vtrace_advantage_estimate`` (its ``log_pi`` is the target policy's, ``log_mu`` the
    behaviour's, whatever its docstring says); this only moves time next to the feature dimension, where it expects
    it. At a ``done`` step the recursion stops (``gamma * (1 - done)``), and ``v_{t+1}`` is the step's own next value:
    a truncation inside a batch bootstraps from the truncated episode's last observation, never from the next
    episode's first (torchrl's issue 4209); a termination does not bootstrap at all."""
    from torchrl.objectives.value.functional import vtrace_advantage_estimate

    def timed(x: torch.Tensor) -> torch.Tensor:  # (envs, time, *agents, 1) -> (envs, *agents, time, 1)
        return x.movedim(1, -2)

    advantage, target = vtrace_advantage_estimate(
        gamma,
        timed(log_pi),
        timed(log_mu),
        timed(value),
        timed(next_value),
        timed(reward),
        timed(done),
        timed(terminated),
        rho_thresh=rho_clip,
        c_thresh=c_clip,
    )
    return advantage.movedim(-2, 1), target.movedim(-2, 1)


def vtrace_advantages(
    batch: TensorDictBase, losses: Sequence[nn.Module], groups: Sequence[Group], gamma: float
) -> dict[str, torch.Tensor]:
    """Write each group's V-trace advantage and value target into a collected ``batch`` ``(envs, time)``, for the
    actor-critic ``losses`` (``A2CLoss``, ``ClipPPOLoss``) built on ``categorical_actor`` and ``value_critic``,
    without gradients. log pi is the taken action's log-probability under the loss's actor as it is now (the
    learner's weights), log mu the one the collecting actor stored in ``(group, "action_log_prob")``. (torchrl's
    ``VTrace`` estimator cannot be used: its log pi is that of a fresh sample or of the policy's mode, not of the
    action taken, so with a categorical policy every rho it computes is clipped to 1.) Returns each group's
    unclipped importance ratio ``pi / mu``, for tests and diagnostics."""
    ratios = {}
    with torch.no_grad():
        for group, loss in zip(groups, losses):
            name, actor, critic = group.name, loss.actor_network, loss.critic_network
            action = batch.get((name, "action"))
            log_pi = actor.get_dist(batch.select(*actor.in_keys).clone(False)).log_prob(action).unsqueeze(-1)
            log_mu = batch.get((name, "action_log_prob")).reshape(log_pi.shape)
            value = critic(batch.select(*critic.in_keys).clone(False)).get((name, "state_value"))
            next_value = critic(batch.get("next").select(*critic.in_keys).clone(False)).get((name, "state_value"))
            reward = batch.get(("next", name, "reward"))
            done, terminated = (batch.get(("next", name, key)).reshape(reward.shape) for key in ("done", "terminated"))
            advantage, target = vtrace(log_pi, log_mu, value, next_value, reward, done, terminated, gamma)
            batch.set((name, "advantage"), advantage)
            batch.set((name, "value_target"), target)
            ratios[name] = (log_pi - log_mu).exp()
    return ratios


def lagged_advantages(
    batch: TensorDictBase, losses: Sequence[nn.Module], groups: Sequence[Group], *, gamma: float, use_vtrace: bool
) -> None:
    """Advantages and value targets of a batch that actor processes collected with older weights (IMPALA, APPO):
    V-trace against the collecting policy's log-probabilities (``vtrace_advantages``), or, with ``use_vtrace`` off
    (Table 2 draws it), each loss's own estimator (GAE) as if the batch were on-policy."""
    if use_vtrace:
        vtrace_advantages(batch, losses, groups, gamma)
    else:
        estimate_advantages(batch, losses)


class NStepReturns:
    """n-step transitions that carry across batch boundaries: every transition gets its ``n`` steps unless its
    episode ended sooner. The last ``n - 1`` steps of each batch wait for the next batch of the same actor process
    (``actor_of``: a ``collect_async`` batch comes from one actor's environments) and are emitted with it, so after
    the first batch every batch of ``T`` steps per environment yields ``T`` transitions, the first ``n - 1`` of which
    are the previous batch's last steps. A transition is emitted ``n - 1`` steps late; nothing else changes (Ape-X's
    actors keep such a local buffer for the same reason). ``n = 1``: each batch as it came."""

    def __init__(self, groups: Sequence[Group], n: int, gamma: float) -> None:
        self.groups, self.n, self.gamma = list(groups), max(int(n), 1), float(gamma)
        self.pending: dict[int, TensorDictBase] = {}

    def __call__(self, batch: TensorDictBase, actor: int = 0) -> TensorDictBase | None:
        """The transitions ``batch`` completes, ``(envs, steps)``; None while fewer than ``n`` steps have come."""
        waiting = self.pending.pop(actor, None)
        joined = batch if waiting is None else torch.cat([waiting, batch], dim=1)
        keep = min(self.n - 1, joined.shape[1])
        if keep:
            self.pending[actor] = joined[:, joined.shape[1] - keep :]
        if keep == joined.shape[1]:
            return None
        return n_step_returns(joined, self.groups, n=self.n, gamma=self.gamma)[:, : joined.shape[1] - keep]


def n_step_returns(batch: TensorDictBase, groups: Sequence[Group], *, n: int, gamma: float) -> TensorDictBase:
    """n-step transitions of a collected batch ``(envs, time)``: for each step t, the rewards of steps t .. t+m-1
    discounted and summed into its ``("next", group, "reward")``, and its ``"next"`` entries (observation, done,
    terminated) those of step t+m-1, where m <= n stops at the episode's end or the batch's (``NStepReturns``
    carries the batch's last steps over to the next batch instead); ``(group,
    "steps_to_next_obs")`` = m, which torchrl's TD(0) estimator turns into ``gamma ** m``. (torchrl's ``MultiStep``
    handles a root-level reward only.) n = 1 returns the batch unchanged but for ``steps_to_next_obs``."""
    envs, horizon = batch.shape
    done = batch.get(("next", "done")).reshape(envs, horizon)
    times = torch.arange(horizon).expand(envs, horizon)
    last = times.clone()
    alive = torch.ones(envs, horizon, dtype=torch.bool)
    steps = torch.zeros(envs, horizon, dtype=torch.int64)
    rewards = {g.name: batch.get(("next", g.name, "reward")) for g in groups}
    returns = {name: torch.zeros_like(reward) for name, reward in rewards.items()}
    for k in range(max(int(n), 1)):
        index = (times + k).clamp(max=horizon - 1)
        valid = alive & (times + k < horizon)
        for name, reward in rewards.items():
            step_reward = reward.gather(1, index.view(envs, horizon, *[1] * (reward.dim() - 2)).expand_as(reward))
            mask = valid.view(envs, horizon, *[1] * (reward.dim() - 2))
            returns[name] += torch.where(mask, step_reward * gamma**k, 0.0)
        steps += valid
        last = torch.where(valid, index, last)
        alive = valid & ~done.gather(1, index)
    out = batch.clone(False)
    out.set("next", batch.get("next")[torch.arange(envs).unsqueeze(1), last])
    for group in groups:
        out.set(("next", group.name, "reward"), returns[group.name])
        shape = returns[group.name].shape
        out.set((group.name, "steps_to_next_obs"), steps.view(envs, horizon, *[1] * (len(shape) - 2)).expand(shape))
    return out


def expand_done_keys(batch: TensorDictBase, groups: Sequence[Group]) -> None:
    """Copy the team's ``done``/``terminated`` into each group, shaped like its reward, for torchrl's losses."""
    for group in groups:
        shape = batch.get(("next", group.name, "reward")).shape
        for key in ("done", "terminated"):
            batch.set(("next", group.name, key), batch.get(("next", key)).unsqueeze(-1).expand(shape))
