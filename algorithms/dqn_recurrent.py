"""``dqn_recurrent``: ``dqn``'s learner with a memory, trained R2D2-style on replayed sequences.

A variant of ``dqn``, not the paper's algorithm: each group's Q-network reads a GRU (``RecurrentMemory``) between its
first hidden layer and its dueling Q-head, and the replay stores sequences of ``sequence_length`` steps of every
environment with the recurrent state they started from (R2D2, Kapturowski et al. 2019, with its stored state and
without its burn-in or value rescaling): at each update ``replayed_memories`` unrolls the memories from that state,
and the n-step returns of a sequence stop at its end. Its actors run in the learner's process (``actor_processes =
0``: the recurrent state is not carried across processes), so it replays exactly under a seed. The replay ratio is
``dqn``'s: ``updates_per_batch`` gradient steps per ``steps_per_batch`` steps of every environment.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pytest_marl_algorithms.dqn import DQN, DQNConfig
from tensordict import TensorDictBase

from pytest_marl.learn import (
    MEMORY,
    Group,
    ObservationFeatures,
    dueling_q_actor,
    n_step_returns,
    recurrent_memory,
    replayed_memories,
    with_recurrent_state,
)

__all__ = ["RecurrentDQN", "RecurrentDQNConfig"]


@dataclasses.dataclass
class RecurrentDQNConfig(DQNConfig):
    actor_processes: int = 0
    """Must be 0: the actors take turns with the learner in its process (the memories' state stays there)."""
    recurrent_size: int = 64
    """Units of each group's GRU, between the Q-network's first hidden layer and its Q-head."""
    sequence_length: int = 16
    """Steps of every environment per collected batch, and per replayed sequence."""


class RecurrentDQN(DQN):
    """``dqn_recurrent``: the build, the update and the replay of ``dqn`` with a GRU before each Q-head."""

    name = "dqn_recurrent"
    Config = RecurrentDQNConfig

    def _check(self, config: RecurrentDQNConfig) -> None:
        if config.actor_processes or config.recurrent_size < 1 or config.sequence_length < 1:
            raise ValueError(
                f"{self.name}: actor_processes must be 0, recurrent_size and sequence_length >= 1 (got "
                f"{config.actor_processes}, {config.recurrent_size} and {config.sequence_length})"
            )

    @property
    def item_length(self) -> int:  # the replay stores sequences, counted in transitions all the same
        return self.config.sequence_length

    @property
    def steps_per_batch(self) -> int:
        return self.config.sequence_length

    def _with_state(self, env: Any) -> Any:
        self.memory_inputs: list[dict[str, Any]] = []  # each memory's in_keys by argument name (``_q_actor``'s)
        return with_recurrent_state(env, self.groups, self.config.recurrent_size)

    def _q_actor(self, group: Group, features: ObservationFeatures) -> Any:
        """The group's memory (kept in ``memories``, run before the Q-networks) and a dueling Q-head reading it."""
        config, hidden_sizes = self.config, tuple(self.config.hidden_sizes)
        memory, inputs = recurrent_memory(
            group, features=features, width=hidden_sizes[0], recurrent_size=config.recurrent_size
        )
        self.memories.append(memory)
        self.memory_inputs.append(inputs)
        head = ObservationFeatures(config.recurrent_size)
        in_keys = {"observation": (group.name, MEMORY)}  # one hidden layer: the dueling head alone
        return dueling_q_actor(
            group, head, hidden_sizes[1:] or (config.recurrent_size,), dueling=config.dueling, in_keys=in_keys
        )

    def _memory_size(self) -> int:
        return self.config.recurrent_size  # the policy carries each group's recurrent state between steps

    def _update(self, sample: TensorDictBase) -> None:
        replayed_memories(sample, self.groups, memories=self.memories, inputs=self.memory_inputs)
        super()._update(sample)

    def _transitions(self, batch: TensorDictBase, actor: Any, n_step: Any) -> TensorDictBase | None:
        """Every environment's batch as one sequence, its n-step returns stopping at the sequence's end (the run's
        ``n_step``, which carries steps across batches, is not used: a sequence never spans two batches)."""
        return n_step_returns(batch, self.groups, n=self.config.n_steps, gamma=self.config.gamma)
