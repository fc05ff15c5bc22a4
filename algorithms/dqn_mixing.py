"""``dqn_vdn`` and ``dqn_qmix``: ``dqn``'s learner (Ape-X actors, prioritized n-step replay) on a team's value.

Variants of ``dqn``, not the paper's algorithm: instead of one ``DQNLoss`` per agent group, one TD loss on the
team's Q-value, which sums every agent's chosen Q-value (VDN, Sunehag et al. 2018) or mixes them with a monotonic
network conditioned on the joint observation (QMIX, Rashid et al. 2018), regressed on the team reward (the mean of the
agents' rewards). torchrl's ``QMixerLoss`` computes it (``pytest_marl.learn.mixing``); it has neither double
Q-learning nor importance weights, so ``double_dqn`` does not apply and priorities are updated but not weighted by.
Not kept from the papers: their recurrent agents and episode replay (``dqn_recurrent`` is the memory variant). The
actors run as ``dqn``'s, in processes of their own by default: **not deterministic under a seed** (``actor_processes
= 0``: exact replay).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch
from pytest_marl_algorithms.dqn import DQN, DQNConfig
from tensordict import TensorDictBase

from pytest_marl.learn import td_error_magnitude, team_q_loss, team_transitions

__all__ = ["MIXED", "QMIX", "VDN", "QMIXConfig"]


class MixedDQN(DQN):
    """``dqn`` with its per-group losses replaced by one loss on the team's mixed Q-value (``mixing``)."""

    mixing: ClassVar[str]

    def _losses(self) -> list[Any]:
        c = self.config
        embed_dim = getattr(c, "mixing_embed_dim", 0)  # VDN's sum has no network
        options = {"embed_dim": embed_dim, "loss_function": c.loss_function, "gamma": c.gamma, "what": self.name}
        return [team_q_loss(self.q_actors, self.groups, self.mixing, **options)]

    def _parameters(self) -> list[torch.nn.Parameter]:
        (loss,) = self.losses
        mixer = list(loss.mixer_network_params.values(True, True)) if self.mixing == "qmix" else []
        return super()._parameters() + mixer

    def _loss(self, sample: TensorDictBase) -> torch.Tensor:
        (loss,) = self.losses
        return loss(sample)["loss"]  # QMixerLoss takes no importance weights

    def _priorities(self, sample: TensorDictBase) -> torch.Tensor:
        """The largest |TD error| of the team's value over each item."""
        return td_error_magnitude(sample.get("td_error")).reshape(sample.shape[0], -1).amax(1).detach()

    def _transitions(self, batch: TensorDictBase, actor: Any, n_step: Any) -> TensorDictBase | None:
        """``dqn``'s n-step transitions with the team's action and reward at the root, where ``QMixerLoss`` reads."""
        transitions = super()._transitions(batch, actor, n_step)
        return None if transitions is None else team_transitions(transitions, self.groups)


class VDN(MixedDQN):
    """``dqn_vdn``: the team's Q-value is the sum of the agents' chosen Q-values."""

    name, mixing = "dqn_vdn", "vdn"


@dataclasses.dataclass
class QMIXConfig(DQNConfig):
    mixing_embed_dim: int = 32
    """Width of QMIX's mixing network, whose weights a hypernetwork computes from the joint observation."""


class QMIX(MixedDQN):
    """``dqn_qmix``: the team's Q-value mixes the agents' chosen Q-values by a monotonic network of the joint
    observation."""

    name, mixing = "dqn_qmix", "qmix"
    Config = QMIXConfig


MIXED = {"vdn": VDN, "qmix": QMIX}
"""Each mixing's variant, by the name ``dqn``'s deprecated ``value_mixing`` gave it."""
