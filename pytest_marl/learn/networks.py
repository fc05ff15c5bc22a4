"""The networks of the built-in learners: ``mlp``, a categorical actor, a bounded Gaussian one and a value critic on the
features (``categorical_actor``, ``gaussian_actor``, ``stochastic_actor`` choosing between them by the group's
actions, ``value_critic`` and MAPPO's ``centralised_value_critic``), Q-networks (``q_network``,
``action_value_network`` over continuous actions, the dueling ``dueling_q_actor``, Rainbow's
``DistributionalQNetwork``), and memory (a GRU between the features and the logits or Q-head: ``RecurrentMemory``,
``recurrent_categorical_actor``, ``recurrent_memory``, ``with_recurrent_state``, whose state torchrl's
``TensorDictPrimer`` and ``InitTracker`` carry from step to step).

It must not know losses, collection or training budgets: a network is built from a ``Group`` and hyperparameters.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import (
    EnvBase,
    InitTracker,
    TensorDictPrimer,
    TransformedEnv,
)
from torchrl.modules import MLP, NoisyLinear, ProbabilisticActor, ValueOperator

from ..core.groups import Group
from .features import COVERAGE, IS_INIT, STEP_COUNT, ObservationFeatures
from .search import SEARCH


def mlp(in_features: int, out_features: int, hidden_sizes: Sequence[int], activation: type[nn.Module] = nn.Tanh) -> MLP:
    """torchrl's MLP with one entry of ``hidden_sizes`` per hidden layer (the paper's "ANN architecture")."""
    return MLP(
        in_features=in_features, out_features=out_features, num_cells=list(hidden_sizes), activation_class=activation
    )


class _Featurised(nn.Module):
    def __init__(self, features: ObservationFeatures, network: nn.Module) -> None:
        super().__init__()
        self.features, self.network = features, network

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        return self.network(self.features(observation, **named))


def _sampling(group: Group, logits: Any) -> ProbabilisticActor:
    """The group's action sampled from the categorical over ``(group, "logits")``, with its log-probability."""
    return ProbabilisticActor(
        logits,
        in_keys={"logits": (group.name, "logits")},
        out_keys=[(group.name, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=(group.name, "action_log_prob"),
    )


def featurised_in_keys(group: Group, features: ObservationFeatures) -> dict[str, Any]:
    """What a featurised module reads, by name: ``{argument of ObservationFeatures.forward: tensordict key}``, as
    a ``TensorDictModule``'s ``in_keys`` takes it (the observation, and the step count and coverage where
    ``features`` uses them, and the search features)."""
    return {
        "observation": (group.name, "observation"),
        **({"step_count": STEP_COUNT} if features.time_horizon else {}),
        **({"coverage": (group.name, COVERAGE)} if features.coverage_bins else {}),
        **({"search": (group.name, SEARCH)} if features.search_size else {}),
    }


def recurrent_in_keys(group: Group, features: ObservationFeatures) -> dict[str, Any]:
    """What a ``RecurrentMemory`` of ``group`` reads, by name: its features' inputs, the state entering the step
    (``recurrent_state_key``) and ``is_init``."""
    return {**featurised_in_keys(group, features), "state": recurrent_state_key(group), "is_init": IS_INIT}


def categorical_actor(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ProbabilisticActor:
    """A categorical policy over the group's actions: logits from an MLP of the (transformed) observation; samples
    ``(group, "action")`` with its ``(group, "action_log_prob")``."""
    from tensordict.nn import TensorDictModule

    features = features or ObservationFeatures(group.observation_size)
    logits = TensorDictModule(
        _Featurised(features, mlp(features.out_features, group.n_actions, hidden_sizes)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "logits")],
    )
    return _sampling(group, logits)


class _GaussianParameters(_Featurised):
    """The (transformed) observation to a Gaussian's location and scale, ``(..., size)`` each: an MLP with twice
    the action's entries out, split by tensordict's ``NormalParamExtractor`` (the scale through a biased
    softplus, so it starts near 1 and stays positive)."""

    def __init__(self, features: ObservationFeatures, network: nn.Module) -> None:
        from tensordict.nn import NormalParamExtractor

        super().__init__(features, network)
        self.extract = NormalParamExtractor()

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extract(super().forward(observation, **named))


def gaussian_actor(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ProbabilisticActor:
    """A bounded Gaussian policy over the group's continuous actions: torchrl's ``TanhNormal`` (a Normal squashed by
    tanh into the group's bounds, ``action_low``/``action_high``) with location and scale from an MLP of the
    (transformed) observation; samples ``(group, "action")`` ``(..., agents, size)`` within the bounds, with its
    ``(group, "action_log_prob")`` (summed over the entries). Its deterministic action (greedy evaluation) is the
    squashed location."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import TanhNormal

    features = features or ObservationFeatures(group.observation_size)
    parameters = TensorDictModule(
        _GaussianParameters(features, mlp(features.out_features, 2 * group.action_size, hidden_sizes)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "loc"), (group.name, "scale")],
    )
    return ProbabilisticActor(
        parameters,
        in_keys={"loc": (group.name, "loc"), "scale": (group.name, "scale")},
        out_keys=[(group.name, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": torch.tensor(group.action_low), "high": torch.tensor(group.action_high)},
        return_log_prob=True,
        log_prob_key=(group.name, "action_log_prob"),
    )


def stochastic_actor(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ProbabilisticActor:
    """The group's policy for its kind of action: ``categorical_actor`` over discrete actions, ``gaussian_actor``
    over continuous ones (what the actor-critic learners build, so each acts in either)."""
    build = gaussian_actor if group.continuous else categorical_actor
    return build(group, hidden_sizes=hidden_sizes, features=features)


def value_critic(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ValueOperator:
    """A state-value critic of the group's (transformed) observation, writing ``(group, "state_value")``."""
    features = features or ObservationFeatures(group.observation_size)
    return ValueOperator(
        _Featurised(features, mlp(features.out_features, 1, hidden_sizes)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "state_value")],
    )


class _Centralised(nn.Module):
    """Each agent's value of its own features beside every agent's of the group (``(..., agents, F)`` ->
    ``(..., agents, 1)``): MAPPO's agent-specific global state (Yu et al. 2022), with one network for the group."""

    def __init__(self, features: ObservationFeatures, n_agents: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.features = features
        self.network = mlp(features.out_features * (1 + n_agents), 1, hidden_sizes)

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        own = self.features(observation, **named)
        team = own.flatten(-2).unsqueeze(-2).expand(*own.shape[:-1], -1)
        return self.network(torch.cat([own, team], dim=-1))


def centralised_value_critic(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ValueOperator:
    """MAPPO's centralised critic over the agents of the group: agent i's value reads its own (transformed)
    observation and those of all the group's agents, in the group's order, through one network shared by the agents.
    The actor stays decentralised (each agent acts on its own observation). A group of one agent has nothing to
    centralise: it gets ``value_critic`` itself, so a scenario whose groups each hold one agent (``sar-v0``) trains
    exactly as without it."""
    if group.n_agents == 1:
        return value_critic(group, hidden_sizes=hidden_sizes, features=features)
    features = features or ObservationFeatures(group.observation_size)
    return ValueOperator(
        _Centralised(features, group.n_agents, hidden_sizes),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "state_value")],
    )


def recurrent_state_key(group: Group) -> str:
    """Root key of a group's recurrent state, ``(envs, agents, size)``: the state *entering* each step, written by
    the policy into ``("next", key)`` and carried to the next step by the collector (and by ``ModulePolicy``)."""
    return f"{group.name}_recurrent_state"


class RecurrentMemory(nn.Module):
    """A group's memory over the episode's steps: features -> Linear + tanh -> ``nn.GRUCell``.

    ``forward(observation, state=..., is_init=..., **features' inputs)`` (``recurrent_in_keys``) returns the memory
    after the step twice (as the module's output
    and as the state entering the next step). One step, as collected and evaluated: ``observation`` is ``(envs,
    agents, size)``, ``is_init`` ``(envs, 1)``. A sequence, as trained: ``(envs, time, agents, size)`` and ``(envs,
    time, 1)``; the GRU starts from the state stored at the sequence's first step and is reset wherever ``is_init``
    is set, so back-propagation runs through the collected steps (truncated at the sequence's start, as CleanRL's
    recurrent PPO and R2D2's stored state). torchrl's ``GRUModule`` takes the last batch dimension as time, and a
    group's data has the agents there, hence a cell and a loop here. ``advance`` takes one step from given states
    without a reset: the memory of an n-step transition's next observation."""

    def __init__(self, features: ObservationFeatures, width: int, recurrent_size: int) -> None:
        super().__init__()
        self.features = features
        self.encoder = nn.Sequential(nn.Linear(features.out_features, width), nn.Tanh())
        self.cell = nn.GRUCell(width, recurrent_size)

    def forward(
        self, observation: torch.Tensor, *, state: torch.Tensor, is_init: torch.Tensor, **named: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.encoder(self.features(observation, **named))
        if is_init.dim() == 2:  # one step
            h = self._step(x, state, is_init)
            return h, h
        h, outputs = state[:, 0], []
        for t in range(x.shape[1]):
            h = self._step(x[:, t], h, is_init[:, t])
            outputs.append(h)
        hidden = torch.stack(outputs, 1)
        return hidden, hidden

    def advance(self, observation: torch.Tensor, *, state: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        return self._cell(self.encoder(self.features(observation, **named)), state)

    def _step(self, x: torch.Tensor, h: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        return self._cell(x, torch.where(is_init.unsqueeze(-1), torch.zeros_like(h), h))

    def _cell(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        return self.cell(x.reshape(-1, x.shape[-1]), h.reshape(-1, h.shape[-1])).view(*x.shape[:-1], -1)


class _RecurrentLogits(RecurrentMemory):
    """``RecurrentMemory`` (after the first hidden layer) -> MLP -> logits, and the state entering the next step."""

    def __init__(
        self, features: ObservationFeatures, hidden_sizes: Sequence[int], recurrent_size: int, n_actions: int
    ) -> None:
        super().__init__(features, hidden_sizes[0] if hidden_sizes else recurrent_size, recurrent_size)
        self.head = mlp(recurrent_size, n_actions, hidden_sizes[1:])

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden, state = super().forward(observation, **named)
        return self.head(hidden), state


def recurrent_categorical_actor(
    group: Group, *, hidden_sizes: Sequence[int], features: ObservationFeatures, recurrent_size: int
) -> ProbabilisticActor:
    """``categorical_actor`` with memory: a GRU of ``recurrent_size`` units after the first hidden layer. The env
    must carry the state (``with_recurrent_state``); a batch trains as sequences ``(envs, time)``."""
    from tensordict.nn import TensorDictModule

    key = recurrent_state_key(group)
    logits = TensorDictModule(
        _RecurrentLogits(features, hidden_sizes, recurrent_size, group.n_actions),
        in_keys=recurrent_in_keys(group, features),
        out_keys=[(group.name, "logits"), ("next", key)],
    )
    return _sampling(group, logits)


def with_recurrent_state(env: EnvBase, groups: Sequence[Group], recurrent_size: int) -> EnvBase:
    """The env with torchrl's ``InitTracker`` (``is_init``) and a ``TensorDictPrimer`` that gives every group's
    recurrent state (zeros at each reset) a spec, so that the collector carries it from step to step."""
    primers = {recurrent_state_key(g): Unbounded(shape=(g.n_agents, recurrent_size)) for g in groups}
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(InitTracker())
    env.append_transform(TensorDictPrimer(primers, expand_specs=True))
    return env


def q_network(group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None) -> Any:
    """One value per action of the group's (transformed) observation, written to ``(group, "action_value")``: the
    action-value twin of ``value_critic`` (SAC's Q-networks)."""
    from tensordict.nn import TensorDictModule

    features = features or ObservationFeatures(group.observation_size)
    return TensorDictModule(
        _Featurised(features, mlp(features.out_features, group.n_actions, hidden_sizes, activation=nn.ReLU)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "action_value")],
    )


class _ActionValue(nn.Module):
    """Q(s, a) of a continuous action: an MLP of the (transformed) observation and the action side by side, one value
    out (SAC's Q-network for Box actions)."""

    def __init__(self, features: ObservationFeatures, network: nn.Module) -> None:
        super().__init__()
        self.features, self.network = features, network

    def forward(self, observation: torch.Tensor, action: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        return self.network(torch.cat([self.features(observation, **named), action], -1))


def action_value_network(group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None) -> Any:
    """Q(s, a) over a group's continuous actions, from its (transformed) observation and ``(group, "action")``,
    written to ``(group, "state_action_value")`` (what torchrl's ``SACLoss`` reads)."""
    from tensordict.nn import TensorDictModule

    features = features or ObservationFeatures(group.observation_size)
    network = mlp(features.out_features + group.action_size, 1, hidden_sizes, activation=nn.ReLU)
    return TensorDictModule(
        _ActionValue(features, network),
        in_keys={**featurised_in_keys(group, features), "action": (group.name, "action")},
        out_keys=[(group.name, "state_action_value")],
    )


class QNetwork(nn.Module):
    """An MLP from the (transformed) observation to one Q-value per action, optionally with a dueling head (DQN's
    and Ape-X's Q-network)."""

    def __init__(self, group: Group, features: ObservationFeatures, hidden_sizes: tuple[int, ...], dueling: bool):
        super().__init__()
        self.dueling = dueling
        width = hidden_sizes[-1]
        self.observation_features = features
        self.features = mlp(features.out_features, width, hidden_sizes[:-1], activation=nn.ReLU)
        self.advantage = nn.Linear(width, group.n_actions)
        self.value = nn.Linear(width, 1) if dueling else None

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        hidden = torch.relu(self.features(self.observation_features(observation, **named)))
        advantage = self.advantage(hidden)
        if self.value is None:
            return advantage
        return self.value(hidden) + advantage - advantage.mean(-1, keepdim=True)


def dueling_q_actor(
    group: Group, features: ObservationFeatures, hidden_sizes: Sequence[int], *, dueling: bool, in_keys: Any = None
) -> Any:
    """torchrl's ``QValueActor`` on a ``QNetwork``: acts greedily on the group's Q-values, writing ``(group,
    "action_value")``, ``"action"`` and ``"chosen_action_value"``; it reads the featurised observation, or
    ``in_keys`` (``{argument: key}``) where given (a Q-head on memories)."""
    from torchrl.modules import QValueActor

    return QValueActor(
        QNetwork(group, features, tuple(hidden_sizes), dueling),
        in_keys=featurised_in_keys(group, features) if in_keys is None else in_keys,
        action_space="categorical",
        action_value_key=(group.name, "action_value"),
        action_key=(group.name, "action"),
        chosen_action_value_key=(group.name, "chosen_action_value"),
    )


class DistributionalQNetwork(nn.Module):
    """The (transformed) observation to the logits ``(..., atoms, actions)`` of every action's return distribution:
    a plain torso, then dueling value and advantage streams of noisy layers, as Rainbow's network after its
    convolutions (``rainbow``'s, trained with torchrl's ``DistributionalDQNLoss``)."""

    def __init__(
        self, group: Group, features: ObservationFeatures, hidden_sizes: tuple[int, ...], atoms: int, noise_std: float
    ) -> None:
        super().__init__()
        *torso, stream = hidden_sizes
        self.atoms, self.n_actions = atoms, group.n_actions
        self.observation_features = features
        self.torso = mlp(features.out_features, torso[-1], torso[:-1], activation=nn.ReLU) if torso else None
        width = torso[-1] if torso else features.out_features

        def noisy_stream(out_features: int) -> nn.Sequential:
            return nn.Sequential(
                NoisyLinear(width, stream, std_init=noise_std),
                nn.ReLU(),
                NoisyLinear(stream, out_features, std_init=noise_std),
            )

        self.value = noisy_stream(atoms)
        self.advantage = noisy_stream(atoms * group.n_actions)

    def forward(self, observation: torch.Tensor, step_count: torch.Tensor | None = None) -> torch.Tensor:
        hidden = self.observation_features(observation, step_count=step_count)
        if self.torso is not None:
            hidden = torch.relu(self.torso(hidden))
        value = self.value(hidden).unflatten(-1, (self.atoms, 1))
        advantage = self.advantage(hidden).unflatten(-1, (self.atoms, self.n_actions))
        return value + advantage - advantage.mean(-1, keepdim=True)


MEMORY = "memory"
"""The key under each group of its ``RecurrentMemory`` output, which a Q-head on memories reads."""


def recurrent_memory(
    group: Group, *, features: ObservationFeatures, width: int, recurrent_size: int
) -> tuple[Any, dict[str, Any]]:
    """A ``RecurrentMemory`` of ``group`` as a ``TensorDictModule`` writing ``(group, MEMORY)`` and the state
    entering the next step, and its in_keys by argument name (``recurrent_in_keys``, what ``replayed_memories``
    calls it with)."""
    from tensordict.nn import TensorDictModule

    inputs = recurrent_in_keys(group, features)
    module = TensorDictModule(
        RecurrentMemory(features, width, recurrent_size),
        in_keys=inputs,
        out_keys=[(group.name, MEMORY), ("next", recurrent_state_key(group))],
    )
    return module, inputs


def replayed_memories(
    sample: Any, groups: Sequence[Group], *, memories: Sequence[Any], inputs: Sequence[dict[str, Any]]
) -> None:
    """Write each group's memories into a batch of replayed sequences ``(B, L)`` (R2D2's stored state, without its
    burn-in): ``(group, MEMORY)`` unrolled with gradients from the stored state at each sequence's start, and the
    memory of every n-step transition's next observation, one GRU step from the memory of the transition's last step
    (without gradients: the target's input), so that an episode's end, a truncation and a sequence's end are all
    handled alike. ``memories``: each group's ``TensorDictModule`` of a ``RecurrentMemory``; ``inputs``: its in_keys
    by argument name (``recurrent_in_keys``)."""
    for group, memory, named in zip(groups, memories, inputs):
        hidden, _ = memory.module(**{name: sample.get(key) for name, key in named.items()})
        steps = sample.get((group.name, "steps_to_next_obs"))[..., 0, 0]  # (B, L): m of each n-step transition
        last = torch.arange(sample.shape[1]).expand_as(steps) + steps - 1
        index = last.clamp(max=sample.shape[1] - 1).view(*last.shape, 1, 1).expand_as(hidden)
        next_inputs = {  # the features' inputs at the next observation (not its state or is_init)
            name: sample.get(("next", *key) if isinstance(key, tuple) else ("next", key))
            for name, key in named.items()
            if name not in ("state", "is_init")
        }
        with torch.no_grad():
            following = memory.module.advance(**next_inputs, state=hidden.gather(1, index))
        sample.set((group.name, MEMORY), hidden)
        sample.set(("next", group.name, MEMORY), following)
