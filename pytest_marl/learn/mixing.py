"""Value decomposition for Q-learners whose agent groups share no parameters: VDN (Sunehag et al., 2018) and QMIX
(Rashid et al., 2018) through torchrl's ``QMixerLoss`` with its ``VDNMixer`` or ``QMixer``. ``TeamQValues`` stacks
the heterogeneous groups' values into the one agent dimension the mixer reads; ``team_transitions`` gives a batch
the root-level keys the loss reads; ``team_q_loss`` builds the loss.

It must not know how the groups' Q-networks are built or how transitions are collected and replayed.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules import QMixer, QValueActor, VDNMixer
from torchrl.objectives import QMixerLoss

from ..core.groups import Group

TEAM = "team"
"""The nested key under which ``TeamQValues`` writes the stacked values of every agent."""
MIXINGS = ("none", "vdn", "qmix")
"""``none``: independent Q-learners (no mixing); ``vdn``: the sum of the agents' values; ``qmix``: a monotonic
mixing network conditioned on the team's state (every agent's observation side by side)."""


class TeamQValues(TensorDictModuleBase):
    """Every group's ``QValueActor``, then their action values, greedy actions and chosen values concatenated over
    the agents (``(TEAM, "action_value")`` of shape ``(*B, all agents, n_actions)``): the one agent dimension that
    torchrl's ``QMixerLoss`` mixes, for groups that share no parameters."""

    def __init__(self, actors: list[QValueActor], groups: list[Group]) -> None:
        super().__init__()
        self.actors = nn.ModuleList(actors)
        self.groups = groups
        self.in_keys = list(dict.fromkeys(key for actor in actors for key in actor.in_keys))
        self.out_keys = [*(key for actor in actors for key in actor.out_keys)] + [
            (TEAM, name) for name in ("action_value", "action", "chosen_action_value", "state")
        ]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for actor in self.actors:
            actor(td)
        for name, dim in (("action_value", -2), ("action", -1), ("chosen_action_value", -2)):
            td.set((TEAM, name), torch.cat([td.get((g.name, name)) for g in self.groups], dim=dim))
        observations = [td.get((g.name, "observation")) for g in self.groups]
        td.set((TEAM, "state"), torch.cat([o.flatten(-2) for o in observations], dim=-1))  # QMixer's state
        return td


def team_transitions(batch: TensorDictBase, groups: Sequence[Group]) -> TensorDictBase:
    """The root-level keys ``QMixerLoss`` reads, from a batch of (n-step) group transitions: the team's actions,
    the team reward (the mean of the agents' rewards; sar-v0 pays every UAV the same) and ``steps_to_next_obs``."""
    batch.set((TEAM, "action"), torch.cat([batch.get((g.name, "action")) for g in groups], dim=-1))
    rewards = torch.cat([batch.get(("next", g.name, "reward")) for g in groups], dim=-2)
    batch.set(("next", "reward"), rewards.mean(-2))
    batch.set("steps_to_next_obs", batch.get((groups[0].name, "steps_to_next_obs"))[..., 0, :])
    return batch


def team_q_loss(
    q_actors: list[QValueActor],
    groups: list[Group],
    mixing: str,
    *,
    embed_dim: int,
    loss_function: str,
    gamma: float,
    what: str,
) -> QMixerLoss:
    """torchrl's ``QMixerLoss`` over every group's Q-values (``mixing``: ``vdn`` or ``qmix``), bootstrapping
    ``gamma ** steps_to_next_obs`` (n-step transitions); one sentence when the groups' action counts differ."""
    if len({g.n_actions for g in groups}) > 1:
        actions = ", ".join(f"{g.name} {g.n_actions}" for g in groups)
        raise ValueError(f"{what}: {mixing} mixing needs every group to have as many actions (got {actions})")
    n_agents = sum(g.n_agents for g in groups)
    state_size = sum(g.n_agents * g.observation_size for g in groups)
    mixer = (
        TensorDictModule(
            VDNMixer(n_agents=n_agents, device="cpu"),
            in_keys=[(TEAM, "chosen_action_value")],
            out_keys=["chosen_action_value"],
        )
        if mixing == "vdn"
        else TensorDictModule(
            QMixer((state_size,), embed_dim, n_agents, device="cpu"),
            in_keys=[(TEAM, "chosen_action_value"), (TEAM, "state")],
            out_keys=["chosen_action_value"],
        )
    )
    loss = QMixerLoss(
        TeamQValues(q_actors, groups), mixer, loss_function=loss_function, delay_value=True, action_space="categorical"
    )
    loss.set_keys(
        action=(TEAM, "action"),
        action_value=(TEAM, "action_value"),
        local_value=(TEAM, "chosen_action_value"),
        global_value="chosen_action_value",
        priority="td_error",
    )
    loss.make_value_estimator(gamma=gamma)
    loss.value_estimator.set_keys(steps_to_next_obs="steps_to_next_obs")
    return loss
